"""The layout of the samples and weights streams (/controller/samples, /controller/env_samples,
/learner/weights, /env_id/weights): std_msgs/Float64MultiArray with a labelled layout, as CDR bytes.

A samples message holds the controller's samples of consecutive steps, one row of :data:`SAMPLE_SIZE`
floats per step (:func:`sample_row`, layout ``steps@<first step>`` x ``field``); a weights message one
learner's networks after ``version`` batches (layout ``<name>@<version>`` per network, size 0: unchanged).
"""

from __future__ import annotations

import numpy as np

from impedance_learning.core.controller import Mode, Sample
from impedance_learning.core.errors import InputError

from .wire import multiarray_from_wire, multiarray_wire

SAMPLE_SIZE = 56
MODES = (Mode.TRACK, Mode.CONTACT, Mode.PUSH, Mode.BRAKE, Mode.CRANK)  # a row's mode code is the index here
_MODE_CODES = {m: i for i, m in enumerate(MODES)}


def sample_row(s, learn: bool) -> np.ndarray:
    """The row of SAMPLE_SIZE floats of one sample, as a samples message carries it: the controller builds
    each step's row once, for both the learner's and env_id's batches (:func:`sample_rows_wire`).

    Row: step, mode, learn, force_active, in_contact, E_e, dX(2), dX-dot(2), PCN/VCN inputs(8), FCN inputs(10),
    force error(2), S(4), EIN inputs(8), F_c(2), then 12 values: on the crank X_cm(2), X_cm-dot(2), X(2),
    X-dot(2), R(4); otherwise F_cm(2), 0(2), X(2), X-dot(2), 0(4). X, X-dot are at the same place in every mode
    (the crank estimator reads them).
    """
    row = np.zeros(SAMPLE_SIZE)
    _fill_sample_row(row, s, learn)
    return row


def _fill_sample_row(row: np.ndarray, s, learn: bool) -> None:
    row[0:6] = (s.step, _MODE_CODES[s.mode], float(learn), float(s.force_active), float(s.in_contact), s.E_e)
    row[6:8], row[8:10], row[10:18] = s.dX, s.dXdot, s.pv_inputs
    if s.f_inputs is not None:
        row[18:28], row[28:30], row[30:34] = s.f_inputs, s.force_error, np.ravel(s.S)
    if s.env_inputs is not None:
        row[34:42] = s.env_inputs
    row[42:44] = s.F_c
    part = s.env_part
    if isinstance(part, tuple):  # crank: (X_cm, X_cm-dot, X, X-dot, R)
        row[44:56] = np.concatenate([np.ravel(p) for p in part])
    else:
        if part is not None:
            row[44:46] = part
        row[48:50], row[50:52] = s.X, s.Xdot


def _sample_dims(first_step: int, n: int) -> list[tuple[str, int, int]]:
    return [(f"steps@{int(first_step)}", n, n * SAMPLE_SIZE), ("field", SAMPLE_SIZE, SAMPLE_SIZE)]


def sample_rows_wire(first_step: int, rows: list[np.ndarray]) -> bytes:
    """The CDR bytes of a samples message from ``first_step`` on, from rows made by :func:`sample_row`."""
    return multiarray_wire(_sample_dims(first_step, len(rows)), np.array(rows).reshape(len(rows), SAMPLE_SIZE))


def samples_from_wire(data: bytes) -> tuple[int, list]:
    """(first step, [(Sample, learn)]) of a samples message's CDR bytes; InputError if malformed."""
    return _samples_parse(*multiarray_from_wire(data))


def _samples_parse(dims, data: np.ndarray) -> tuple[int, list]:
    if len(dims) != 2 or not dims[0][0].startswith("steps@"):
        raise InputError("samples message needs layout 'steps@<first step>' x 'field'")
    n = int(dims[0][1])
    if data.size != n * SAMPLE_SIZE or not np.isfinite(data).all():
        raise InputError("samples are not finite or do not match the layout")
    try:
        batch = int(dims[0][0].split("@", 1)[1])
    except ValueError as exc:
        raise InputError(f"bad samples label {dims[0][0]!r}") from exc
    modes = MODES
    out = []
    z2 = np.zeros(2)
    for row in data.reshape(n, SAMPLE_SIZE):
        if not 0 <= int(row[1]) < len(modes):
            raise InputError(f"bad mode code {row[1]}")
        mode = modes[int(row[1])]
        force_active, in_contact = bool(row[3]), bool(row[4])
        if mode is Mode.CRANK:
            part = (row[44:46].copy(), row[46:48].copy(), row[48:50].copy(), row[50:52].copy(),
                    row[52:56].reshape(2, 2).copy())
        else:
            part = row[44:46].copy()
        s = Sample(mode, int(row[0]), row[6:8].copy(), row[8:10].copy(), row[10:18].copy(),
                   row[18:28].copy() if force_active else None, row[28:30].copy() if force_active else None,
                   row[30:34].reshape(2, 2).copy() if force_active else None,
                   row[34:42].copy() if in_contact else None, z2, row[42:44].copy(), row[48:50].copy(),
                   row[50:52].copy(), z2, z2, None,
                   np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), in_contact, force_active, part, float(row[5]))
        out.append((s, bool(row[2])))
    return batch, out


def _bundle(version: int, nets: dict) -> tuple[list, np.ndarray]:
    dims = [(f"{name}@{int(version)}", 0 if p is None else int(p.size), 0 if p is None else int(p.size))
            for name, p in nets.items()]
    return dims, np.concatenate([p for p in nets.values() if p is not None] or [np.zeros(0)])


def weights_bundle_wire(version: int, nets: dict) -> bytes:
    """The CDR bytes of one learner's weights after ``version`` batches ({name: params, or None: unchanged})."""
    return multiarray_wire(*_bundle(version, nets))


# the largest version a weights label may carry (a run of 10^18 batches): it bounds a bundle's length
MAX_VERSION = 10**18


def weights_bundle_limit(sizes: dict[str, int]) -> int:
    """The length in bytes of the longest weights message a source of these networks ({name: parameters})
    can send: every network changed, at the longest version label. A longer message is junk: the
    controller drops it before decoding it, so that its cost per message stays bounded."""
    return len(weights_bundle_wire(MAX_VERSION, {name: np.zeros(n) for name, n in sizes.items()}))


def weights_bundle_from_wire(data: bytes) -> tuple[int, dict]:
    """(version, {name: params, or None if unchanged}) of a weights message's CDR bytes."""
    return _bundle_parse(*multiarray_from_wire(data))


def _bundle_parse(dims, data: np.ndarray) -> tuple[int, dict]:
    if not np.isfinite(data).all():
        raise InputError("weights are not finite")
    out, offset, version = {}, 0, None
    for label, n, _ in dims:
        name, _, v = label.rpartition("@")
        if not name or not v.isdigit() or (version is not None and int(v) != version):
            raise InputError(f"bad weights label {label!r}")
        version = int(v)
        out[name] = data[offset:offset + n].copy() if n else None
        offset += n
    if version is None or offset != data.size:
        raise InputError("weights layout does not match the data")
    return version, out
