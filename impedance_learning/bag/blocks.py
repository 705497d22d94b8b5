"""Messages written a block at a time: the in-process recorder's per-step messages encoded with numpy.

Writing a message one at a time costs the in-process recorder about 10 us of Python each (its CDR
encoding, then the MCAP record, the chunk's message index and the statistics), four to five messages per
step. A :class:`MessageBlock` collects a few thousand messages instead (a kind code and the values for the
fixed-layout ones, the bytes of the others) and writes them all with a few numpy operations per kind:
the same file, byte for byte, as writing each in turn (``test_blocks.py``).

A :class:`FixedKind` is a message whose CDR bytes depend only on a stamp and some float64 values at fixed
places (a /joint_states with its four names, a wrench, a clock). Its layout is not written down twice: it
is found by encoding once with marker values through the encoder the nodes use (ros/wire.py) and looking
where the markers landed, then checked against that encoder with random values.
"""

from __future__ import annotations

import array
import struct
from typing import Callable

import numba
import numpy as np

from .writer import _MESSAGE_FIXED, _MESSAGE_OPCODE, MESSAGE_HEADER, BagWriter

_NS = 1_000_000_000
_STAMP = struct.Struct("<iI")
_MARK_SEC, _MARK_NSEC = 0x01020304, 0x05060708  # a stamp whose 8 bytes occur nowhere else
# an MCAP Message record's header, as writer.py packs it: opcode, length, channel, sequence, log and publish time
_HEADER = np.dtype([("op", "u1"), ("len", "<u8"), ("channel", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")])
assert _HEADER.itemsize == MESSAGE_HEADER


def _marker(j: int) -> float:
    """The j-th marker value: 8 distinct bytes, none of them zero, unlike the stamp's."""
    return struct.unpack("<d", bytes([0x11 + j, 0x9a, 0x8b, 0x7c, 0x6d, 0x5e, 0x4f, 0x3e]))[0]


class LayoutError(ValueError):
    """An encoder whose bytes do not have the fixed layout a FixedKind needs."""


class FixedKind:
    """Messages of one topic whose CDR bytes are ``encode(ns, values)`` with ``n_values`` float64 values at
    fixed offsets (and the stamp at a fixed offset, where ``stamped``)."""

    def __init__(self, topic: str, n_values: int, encode: Callable[[int, list], bytes], stamped: bool = True,
                 extract: Callable[[list], np.ndarray] | None = None):
        """``extract``: where the messages' values come as objects (:meth:`MessageBlock.objects`), what makes
        them an (n, n_values) array at a flush; else they come as floats (:meth:`MessageBlock.values`)."""
        self.topic, self.n_values, self.encode, self.stamped = topic, n_values, encode, stamped
        self.extract = extract
        mark_ns = _MARK_SEC * _NS + _MARK_NSEC
        marks = [_marker(j) for j in range(n_values)]
        template = bytearray(encode(mark_ns, marks))
        self.size = len(template)
        self.stamp_at = self._find(template, _STAMP.pack(_MARK_SEC, _MARK_NSEC)) if stamped else -1
        self.value_at = [self._find(template, struct.pack("<d", m)) for m in marks]
        for at, width in [(self.stamp_at, 8)] * stamped + [(a, 8) for a in self.value_at]:
            template[at:at + width] = bytes(width)
        self.template = np.frombuffer(bytes(template), dtype=np.uint8)
        rng = np.random.default_rng(0)
        for _ in range(3):  # the layout found must be the encoder's for any values
            ns = int(rng.integers(0, 2**40))
            values = rng.normal(size=n_values) * 10.0 ** rng.integers(-3, 4, size=n_values)
            got = self.payloads(np.array([ns]), values.reshape(1, -1)).tobytes()
            if got != encode(ns, values.tolist()):
                raise LayoutError(f"{topic}: the encoder's bytes do not have a fixed layout")

    @staticmethod
    def _find(template: bytearray, pattern: bytes) -> int:
        at = template.find(pattern)
        if at < 0 or template.find(pattern, at + 1) >= 0:
            raise LayoutError("a marker value is not found exactly once in the encoder's bytes")
        return at

    def payloads(self, ns: np.ndarray, values: np.ndarray) -> np.ndarray:
        """The CDR bytes of len(ns) messages, (n, size) uint8."""
        n = len(ns)
        out = np.tile(self.template, (n, 1))
        if self.stamped:
            stamp = np.empty(n, dtype=[("sec", "<i4"), ("nsec", "<u4")])
            stamp["sec"], stamp["nsec"] = ns // _NS, ns % _NS
            out[:, self.stamp_at:self.stamp_at + 8] = stamp.view(np.uint8).reshape(n, 8)
        if self.n_values:
            v = np.ascontiguousarray(values, dtype="<f8").view(np.uint8).reshape(n, self.n_values, 8)
            for j, at in enumerate(self.value_at):
                out[:, at:at + 8] = v[:, j]
        return out


class MessageBlock:
    """Messages for one bag, collected in order and written by :meth:`flush` (when ``capacity`` messages
    are held, and always before the bag is closed). ``kinds``: the fixed-layout topics; any topic of the bag
    can also be given as bytes (:meth:`add_bytes`)."""

    def __init__(self, bag: BagWriter, kinds: list[FixedKind], capacity: int = 4096):
        """``capacity``: the entries (messages, or groups of them, :meth:`group`) held before a flush."""
        self.bag = bag
        self.kinds = kinds
        self.capacity = capacity
        self.topics = [k.topic for k in kinds]  # per code its topic: the fixed kinds first (code = index)
        self._topic_index: dict[str, int] = {}  # topic -> its code for add_bytes (after the fixed kinds')
        # entries: a code (one message) or a group (several at one time); entry id = code, or a group's id
        self._group_codes: dict[int, tuple[int, ...]] = {}
        self._table: np.ndarray | None = None  # per entry id its messages' codes (-1: none), from the groups
        # (array.array: appending is as quick as to a list, and numpy copies it in one go; cleared in place,
        # so that the arrays and lists values() and objects() hand out stay the block's)
        self._entries = array.array("q")  # per entry its id
        self._ns = array.array("q")  # per entry: log time = stamp [ns]
        self._values = [array.array("d") for _ in kinds]  # per fixed kind: its messages' values, flat
        self._bytes: list[bytes] = []  # the messages given as CDR bytes, in order
        self._objects: list[list] = [[] for _ in kinds]  # per fixed kind with ``extract``: its values' objects

    def bytes_code(self, topic: str) -> int:
        """The code of a topic for :meth:`add_bytes` (any topic of the bag, a fixed kind's too); a fixed
        kind's code for :meth:`add` is its index in ``kinds``."""
        i = self._topic_index.get(topic)
        if i is None:
            if self._group_codes:
                raise ValueError("topics are added before groups")
            i = self._topic_index[topic] = len(self.topics)
            self.topics.append(topic)
        return i

    def group(self, codes: tuple[int, ...]) -> int:
        """The id of a group of fixed kinds' messages written together (in this order, at one time) by
        :meth:`mark`."""
        if any(not 0 <= c < len(self.kinds) for c in codes):
            raise ValueError(f"a group holds fixed kinds only: {codes}")
        gid = len(self.topics) + len(self._group_codes)
        self._group_codes[gid] = tuple(codes)
        width = max(len(c) for c in self._group_codes.values())
        self._table = np.full((gid + 1, width), -1, dtype=np.int64)
        self._table[:len(self.topics), 0] = np.arange(len(self.topics))
        for i, group_codes in self._group_codes.items():
            self._table[i, :len(group_codes)] = group_codes
        return gid

    def values(self, code: int) -> array.array:
        """The flat array of fixed kind ``code``'s values, to extend directly before :meth:`mark`."""
        return self._values[code]

    def objects(self, code: int) -> list:
        """The list of fixed kind ``code``'s value objects (one per message, turned into values by its
        ``extract`` at a flush), to append to directly before :meth:`mark`."""
        return self._objects[code]

    def mark(self, entry: int, ns: int) -> None:
        """The messages of ``entry`` (a fixed kind's code, or a :meth:`group`) at ``ns``, whose values were
        appended to :meth:`values` (n_values each) or :meth:`objects` (one each): the quick path."""
        self._entries.append(entry)
        self._ns.append(ns)
        if len(self._entries) >= self.capacity:
            self.flush()

    def add(self, code: int, ns: int, values) -> None:
        """One message of fixed kind ``code`` at ``ns`` with its values (a list of n_values floats)."""
        self._values[code].extend(values)
        self.mark(code, ns)

    def add_bytes(self, code: int, ns: int, data: bytes) -> None:
        """One message given as CDR bytes."""
        self._bytes.append(data)
        self.mark(code, ns)

    def __len__(self) -> int:
        return len(self._entries)

    def _messages(self) -> tuple[np.ndarray, np.ndarray]:
        """The held messages' codes and log times, groups expanded."""
        entries = np.array(self._entries, dtype=np.int64)
        ns = np.array(self._ns, dtype=np.int64)
        table = self._table
        if table is None:
            return entries, ns
        lengths = (table >= 0).sum(axis=1)[entries]
        which = np.repeat(np.arange(len(entries)), lengths)
        within = np.arange(len(which)) - np.repeat(np.cumsum(lengths) - lengths, lengths)
        return table[entries[which], within], ns[which]

    def flush(self) -> None:
        """Write what is held to the bag, in the order it came."""
        if not self._entries:
            return
        codes, ns = self._messages()
        n, n_fixed = len(codes), len(self.kinds)
        sizes = np.empty(n, dtype=np.int64)  # each message's CDR bytes
        source = np.empty(n, dtype=np.int64)  # where they are in ``payloads``
        pieces, base = [], 0
        for code, kind in enumerate(self.kinds):
            where = np.flatnonzero(codes == code)
            if len(where):
                if kind.extract is not None:
                    values = np.asarray(kind.extract(self._objects[code]), dtype=float)
                else:
                    values = np.array(self._values[code], dtype=float)
                if values.size != len(where) * kind.n_values:
                    raise LayoutError(f"{kind.topic}: {values.size} values for {len(where)} messages of "
                                      f"{kind.n_values}")
                values = values.reshape(len(where), kind.n_values)
                pieces.append(kind.payloads(ns[where], values).ravel())
                sizes[where] = kind.size
                source[where] = base + kind.size * np.arange(len(where))
                base += kind.size * len(where)
        others = np.flatnonzero(codes >= n_fixed)
        if len(others):
            lengths = np.array([len(b) for b in self._bytes], dtype=np.int64)
            pieces.append(np.frombuffer(b"".join(self._bytes), dtype=np.uint8))
            sizes[others] = lengths
            source[others] = base + np.cumsum(lengths) - lengths
        payloads = np.concatenate(pieces) if len(pieces) > 1 else pieces[0]
        starts = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(sizes + MESSAGE_HEADER, out=starts[1:])
        channels = np.array([self.bag.topics[t].channel for t in self.topics], dtype=np.int64)
        header = np.empty(n, dtype=_HEADER)
        header["op"], header["len"], header["channel"], header["seq"] = (_MESSAGE_OPCODE, sizes + _MESSAGE_FIXED,
                                                                          channels[codes], 0)
        header["log"] = header["pub"] = ns
        data = np.empty(int(starts[-1]), dtype=np.uint8)
        _records(data, starts, header.view(np.uint8), MESSAGE_HEADER, payloads, source, sizes)
        self.bag.write_block(self.topics, codes, ns, starts, data)
        del self._entries[:], self._ns[:], self._bytes[:]
        for v, o in zip(self._values, self._objects):
            del v[:], o[:]


_BYTES = numba.types.Array(numba.uint8, 1, "C", readonly=True)  # (writable arrays convert)


@numba.njit(numba.void(numba.uint8[::1], numba.int64[::1], _BYTES, numba.int64, _BYTES, numba.int64[::1],
                       numba.int64[::1]), cache=True, nogil=True)
def _records(data, starts, headers, width, payloads, source, sizes):
    """Record i into ``data`` at starts[i]: its ``width`` header bytes, then sizes[i] payload bytes from
    source[i]."""
    for i in range(sizes.shape[0]):
        at = starts[i]
        h = i * width
        for b in range(width):
            data[at + b] = headers[h + b]
        at += width
        src = source[i]
        for b in range(sizes[i]):
            data[at + b] = payloads[src + b]
