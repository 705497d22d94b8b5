"""Tests of impedance_learning.bag.blocks: messages written a block at a time give the file that writing
them one at a time gives."""

import random
import struct

import numpy as np
import pytest

from impedance_learning.bag.blocks import FixedKind, LayoutError, MessageBlock
from impedance_learning.bag.writer import BagWriter, qos_dict
from impedance_learning.ros import wire

RELIABLE = [qos_dict("reliable", "volatile", 10)]
NAMES = ["joint1", "joint2", "joint3", "joint4"]
JS = wire.JointStateWire(NAMES)
KINDS = [("/clock", "rosgraph_msgs/msg/Clock", 0, lambda ns, v: wire.clock_wire(ns)),
         ("/ft_sensor/wrench", "geometry_msgs/msg/WrenchStamped", 2, wire.wrench_wire),
         ("/joint_states", "sensor_msgs/msg/JointState", 12, lambda ns, v: JS.encode(ns, v[:4], v[4:8], v[8:]))]


def messages(n=10_000, seed=0):
    """n messages: the three fixed kinds with random values and a String topic of random bytes (200-1599,
    incompressible: a few chunks), log times out of order at the start."""
    rng, out = random.Random(seed), []
    for k in range(n):
        ns = (k if k > 5 else 10 - k) * 1_000_000
        if k % 4 == 3:
            out.append(("/text", ns, None, rng.randbytes(200 + (k * 7) % 1400)))
        else:
            topic, _, n_values, _ = KINDS[k % 4]
            out.append((topic, ns, [rng.uniform(-1e3, 1e3) for _ in range(n_values)], None))
    return out


def open_bag(directory, fast):
    w = BagWriter(directory, fast_messages=fast)
    for topic, type_name, _, _ in KINDS:
        w.add_topic(topic, type_name, RELIABLE)
    w.add_topic("/text", "std_msgs/msg/String", RELIABLE)
    return w


def one_by_one(directory, msgs, fast=True) -> bytes:
    encode = {topic: enc for topic, _, _, enc in KINDS}
    with open_bag(directory, fast) as w:
        for topic, ns, values, data in msgs:
            w.write(topic, data if data is not None else encode[topic](ns, values), ns)
    return (directory / f"{directory.name}_0.mcap").read_bytes()


def in_blocks(directory, msgs, capacity, fast=True) -> bytes:
    w = open_bag(directory, fast)
    kinds = [FixedKind(topic, n_values, enc) for topic, _, n_values, enc in KINDS]
    block = MessageBlock(w, kinds, capacity=capacity)
    code = {k.topic: i for i, k in enumerate(kinds)}
    text = block.bytes_code("/text")
    for topic, ns, values, data in msgs:
        if data is None:
            block.add(code[topic], ns, values)
        else:
            block.add_bytes(text, ns, data)
    block.flush()
    w.close()
    return (directory / f"{directory.name}_0.mcap").read_bytes()


@pytest.mark.parametrize("capacity", [1, 97, 100_000])
def test_blocks_write_the_file_one_message_at_a_time_writes(tmp_path, capacity):
    """The same .mcap byte for byte (records, chunks split after the same message, message indexes,
    statistics, summary) and the same metadata.yaml, with blocks of one message, of 97 and of everything."""
    from mcap.reader import make_reader

    msgs = messages()
    expected = one_by_one(tmp_path / "bag", msgs)
    with open(tmp_path / "bag" / "bag_0.mcap", "rb") as f:
        assert make_reader(f).get_summary().statistics.chunk_count >= 3
    meta = (tmp_path / "bag" / "metadata.yaml").read_text()
    (tmp_path / "b").mkdir()
    assert in_blocks(tmp_path / "b" / "bag", msgs, capacity) == expected
    assert (tmp_path / "b" / "bag" / "metadata.yaml").read_text() == meta


def test_blocks_through_mcaps_own_writer_give_the_same_file(tmp_path):
    """Where the fast path is not used (fast_messages=False: mcap's Writer.add_message per message), a
    block is written message by message: the same file as the fast path's."""
    msgs = messages(900)
    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    assert in_blocks(tmp_path / "a" / "bag", msgs, 300, fast=False) == in_blocks(tmp_path / "b" / "bag", msgs, 300)


def test_a_fixed_kind_encodes_as_its_encoder_does():
    """FixedKind of /joint_states: 200 random stamps and values give the encoder's bytes exactly (also -0.0,
    inf and a subnormal, which the layout copies as bits)."""
    kind = FixedKind("/joint_states", 12, KINDS[2][3])
    rng = np.random.default_rng(1)
    ns = rng.integers(0, 2**50, size=200)
    values = rng.normal(size=(200, 12)) * 10.0 ** rng.integers(-300, 300, size=(200, 12))
    values[0, :3] = [-0.0, np.inf, 5e-324]
    got = kind.payloads(ns, values)
    for i in range(200):
        assert got[i].tobytes() == KINDS[2][3](int(ns[i]), values[i].tolist())


def test_an_encoder_without_a_fixed_layout_is_refused():
    """An encoder whose length depends on the values (a string of the number) cannot be a FixedKind."""
    with pytest.raises(LayoutError):
        FixedKind("/x", 1, lambda ns, v: struct.pack("<I", ns % 2**32) + repr(v[0]).encode())
