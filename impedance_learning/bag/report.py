"""``impedance_cell report BAG [--out DIR]``: the paper's figures and the per-trial metrics, from a bag alone.

Everything is read from the bag (run.json is not opened):

- the arm's URDF from ``/robot_description``, from which the end point X of every step is computed
  (forward kinematics of ``/joint_states``), and the end-point force F_c of every step from
  ``/ft_sensor/wrench``;
- the planned X_d, the virtual X_d and the impedance (M^-1 K, M^-1 B, M^-1) every ``publish_period``
  steps from ``/controller/reference``, ``/controller/virtual_reference``, ``/controller/impedance``;
- each trial's phase, number and time window from ``/controller/trials``; E_e(t) from
  ``/env_id/identification_error``.

A bag without one of the topics a figure is drawn from (:data:`DRAWN_FROM`; a lean bag has them all) gets
the other figures, and a line for that one saying which topic it lacks (on stderr and in report.md).

The metrics recomputed from those signals (:func:`signal_metrics`): RMS and max tracking error (at the
reference's steps, every 10th step), peak force, contact time, the RMS normal-force error over every step
in contact (in the crank task the radial component, in the task frame of the centre the trial ran on: its
``center_estimate``, refitted after each trial, deviation 10), and,
labelled, the masked one of run.json (the force loop on, leaving out 0.1 s after each onset and +-5 mm
around the model switch). The force loop's gate is rebuilt as the controller decides it (eq. 22's model
about the onset point predicts contact at X_d). The values only the
controller knows are taken from ``/controller/trials`` as published: mean E_e, the crank estimates and
their errors (the true crank is not in the bag), K_c, B_c. ``metrics.json`` says which is which.
"""

from __future__ import annotations

import json
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .reader import BagReadError, read_bag
from impedance_learning.core.metrics import ONSET_EXCLUSION, SWITCH_EXCLUSION

F_D = np.array([0.0, 5.0])  # the paper's desired force, task frame [N]
CONTACT_THRESHOLD = 0.05  # [N] the scenarios' contact_threshold default
X_SWITCH = -0.1  # [m] the surface's model switch (scenario default)
RECOMPUTED = ("rms_tracking_error", "max_tracking_error", "peak_force", "contact_time", "rms_force_error",
              "rms_force_error_masked")
COPIED = ("mean_E_e", "mean_E_e_initial", "center_estimate", "radius_estimate", "center_error", "radius_error", "K_c", "B_c",
          "impedance")
NEEDED = ("/robot_description", "/joint_states", "/ft_sensor/wrench", "/controller/trials")
OPTIONAL = ("/controller/reference", "/controller/virtual_reference", "/controller/impedance",
            "/env_id/identification_error", "/controller/phase")


@dataclass
class Signals:
    """Per-step signals indexed by step k (t = k dt), and the every-10-steps controller signals."""

    dt: float
    k: np.ndarray  # steps with a state
    X: np.ndarray  # (n, 2) end point from forward kinematics
    F: np.ndarray  # (n, 2) end-point force
    ref_k: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    Xd: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    Xv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    imp_k: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    impedance: np.ndarray = field(default_factory=lambda: np.zeros((0, 12)))
    E_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # log times [s] of E_e
    E_e: np.ndarray = field(default_factory=lambda: np.zeros(0))
    trials: list = field(default_factory=list)
    phases: list = field(default_factory=list)
    topics: frozenset = frozenset()  # every topic of the bag

    def rows(self, t0: float, t1: float) -> np.ndarray:
        """Indices into k of the steps in [t0, t1)."""
        a, b = int(round(t0 / self.dt)), int(round(t1 / self.dt))
        return np.flatnonzero((self.k >= a) & (self.k < b))


def _stamp(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def load(bag: Path) -> Signals:
    """Decode the bag's signals; BagReadError when a topic the report needs is missing."""
    from rclpy.serialization import deserialize_message

    from impedance_learning.ros import interfaces, wire
    from impedance_learning.core.arm_model import ArmModel
    from impedance_learning.core.errors import InputError, ModelError

    every, _ = read_bag(bag, topics=[], where="report")
    missing = [t for t in NEEDED if t not in every]
    if missing:
        raise BagReadError(f"{bag}: the report needs {', '.join(missing)}, not in the bag", "report")
    info, msgs = read_bag(bag, [t for t in every if t in NEEDED + OPTIONAL], ordered=False, where="report")
    by_topic: dict[str, list] = {}
    for t, topic, data in msgs:
        by_topic.setdefault(topic, []).append((t, data))
    for v in by_topic.values():
        v.sort(key=lambda m: m[0])  # stable: equal log times keep their order in the file

    def decoded(topic):
        if topic not in info:  # an OPTIONAL topic the bag lacks
            return []
        cls = interfaces.message_class(info[topic][0])
        return [(t, deserialize_message(d, cls)) for t, d in by_topic.get(topic, [])]

    urdf = decoded("/robot_description")[-1][1].data
    with tempfile.NamedTemporaryFile("w", suffix=".urdf") as f:
        f.write(urdf)
        f.flush()
        try:
            arm = ArmModel(f.name)
        except ModelError as exc:
            raise BagReadError(f"{bag}: /robot_description is not a usable URDF ({exc})", "report") from exc
    raw = by_topic.get("/joint_states", [])
    if len(raw) < 2:
        raise BagReadError(f"{bag}: fewer than two /joint_states messages", "report")
    js_wire = wire.JointStateWire(list(deserialize_message(raw[0][1], interfaces.message_class(
        info["/joint_states"][0])).name))
    try:
        states = [wire.joint_state_from_wire(js_wire, d) for _, d in raw]
        forces = dict(wire.wrench_from_wire(d) for _, d in by_topic.get("/ft_sensor/wrench", []))
    except InputError as exc:
        raise BagReadError(f"{bag}: a bad /joint_states or /ft_sensor/wrench message ({exc})", "report") from exc
    ns = np.array([st[0] for st in states], dtype=np.int64)
    dt_ns = int(np.median(np.diff(ns)))
    dt = dt_ns * 1e-9
    k = np.rint(ns / dt_ns).astype(int)
    X = np.array([arm.position(st[1]) for st in states])
    zero = np.zeros(2)
    F = np.array([forces.get(int(n), zero) for n in ns], dtype=float)
    s = Signals(dt, k, X, F, topics=frozenset(every))
    refs = decoded("/controller/reference")
    vrefs = {_stamp(m.header): m for _, m in decoded("/controller/virtual_reference")}
    if refs:
        s.ref_k = np.array([int(round(_stamp(m.header) / dt_ns)) for _, m in refs])
        s.Xd = np.array([(m.pose.position.x, m.pose.position.y) for _, m in refs])
        s.Xv = np.array([(vrefs[_stamp(m.header)].pose.position.x, vrefs[_stamp(m.header)].pose.position.y)
                         if _stamp(m.header) in vrefs else (np.nan, np.nan) for _, m in refs])
    imp = decoded("/controller/impedance")
    if imp:
        # the impedance message has no stamp: it is published with the reference of the same step, whose
        # stamp is exact (a graph bag's log times may lag a step); without that pairing, the log time
        paired = bool(refs) and len(refs) == len(imp)
        s.imp_k = s.ref_k.copy() if paired else np.array([int(round(t / dt_ns)) for t, _ in imp])
        s.impedance = np.array([list(m.data) for _, m in imp], dtype=float)
    ee = decoded("/env_id/identification_error")
    s.E_t = np.array([t * 1e-9 for t, _ in ee])
    s.E_e = np.array([m.data for _, m in ee], dtype=float)
    for _, m in decoded("/controller/trials"):
        try:
            trial = json.loads(m.data)
        except ValueError as exc:
            raise BagReadError(f"{bag}: a /controller/trials message is not JSON ({exc})", "report") from exc
        if isinstance(trial, dict) and "phase" in trial:
            s.trials.append(trial)
    s.phases = [(t * 1e-9, m.data) for t, m in decoded("/controller/phase")] if "/controller/phase" in info else []
    return s


def _force_gate(s: Signals, rows: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """The surface force loop's gate per step: in contact and the linear model about the onset point
    predicts contact at X_d (controller.py, expects_contact; the surface is stiff along y)."""
    k = s.k[rows]
    if s.ref_k.size:
        Xd_y = np.interp(k, s.ref_k, s.Xd[:, 1])
    else:
        Xd_y = np.full(k.size, np.nan)
    gate = np.zeros(rows.size, bool)
    y_onset = None
    for i in range(rows.size):
        if contact[i] and (i == 0 or not contact[i - 1]):
            y_onset = s.X[rows[i], 1]
        gate[i] = contact[i] and y_onset is not None and (y_onset - Xd_y[i]) > 0.0
    return gate


def signal_metrics(s: Signals, trial: dict, crank_center=None) -> dict:
    """The metrics of one trial recomputed from the bag's signals (see the module docstring)."""
    rows = s.rows(trial["t_start"], trial["t_end"])
    out = {k: None for k in RECOMPUTED}
    if rows.size == 0:
        return out
    k0, k1 = s.k[rows[0]], s.k[rows[-1]] + 1
    sel = (s.ref_k >= k0) & (s.ref_k < k1)
    if sel.any() and trial["phase"] != "crank_estimation":
        X_at = s.X[np.searchsorted(s.k, s.ref_k[sel])]
        err = np.linalg.norm(s.Xd[sel] - X_at, axis=1)
        out["rms_tracking_error"] = float(np.sqrt(np.mean(err ** 2)))
        out["max_tracking_error"] = float(err.max())
    F = s.F[rows]
    out["peak_force"] = float(np.linalg.norm(F, axis=1).max())
    contact = np.hypot(F[:, 0], F[:, 1]) > CONTACT_THRESHOLD
    if trial["phase"] == "crank":
        contact = np.ones(rows.size, bool)
    elif trial["phase"] != "contact":
        contact[:] = False
    out["contact_time"] = float(contact.sum() * s.dt)
    if not contact.any():
        return out
    onsets = np.flatnonzero(contact & ~np.concatenate(([False], contact[:-1])))
    if trial["phase"] == "contact":
        gate = _force_gate(s, rows, contact)
        gate &= np.abs(s.X[rows, 0] - X_SWITCH) >= SWITCH_EXCLUSION
        normal = F[:, 1]
    else:  # crank: the radial component, task y = unit vector from X to the estimated centre
        gate = contact.copy()
        u = np.asarray(crank_center, float) - s.X[rows]
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        normal = np.einsum("ij,ij->i", F, u)
    for i in onsets:
        gate[i:i + int(round(ONSET_EXCLUSION / s.dt))] = False
    out["rms_force_error"] = float(np.sqrt(np.mean((F_D[1] - normal[contact]) ** 2)))
    if gate.any():
        out["rms_force_error_masked"] = float(np.sqrt(np.mean((F_D[1] - normal[gate]) ** 2)))
    return out


def trial_table(s: Signals) -> list[dict]:
    """Per trial: phase, trial, t_start, t_end, the recomputed metrics, the copied ones."""
    rows, center = [], None
    for trial in s.trials:
        if trial["phase"] in ("crank_estimation", "crank") and trial.get("center_estimate") is not None:
            center = trial["center_estimate"]  # (a crank trial's: the geometry it ran on, refitted or not)
        row = {k: trial[k] for k in ("phase", "trial", "t_start", "t_end")}
        row.update(signal_metrics(s, trial, center))
        row.update({k: trial[k] for k in COPIED if k in trial})
        rows.append(row)
    return rows


def _phase_trials(table, phase):
    return [r for r in table if r["phase"] == phase]


def _window(s: Signals, r: dict, which: str = "ref"):
    a, b = int(round(r["t_start"] / s.dt)), int(round(r["t_end"] / s.dt))
    kk = s.ref_k if which == "ref" else s.imp_k
    return np.flatnonzero((kk >= a) & (kk < b))


def _fig_07(plt, save, s: Signals, free: list, contact: list, crank: list, est: list) -> None:
    """Fig. 7: the free-motion trajectories."""
    from matplotlib.ticker import MaxNLocator

    if free:  # Fig. 7
        fig, ax = plt.subplots(figsize=(5.5, 5.5))
        ax.xaxis.set_major_locator(MaxNLocator(5))
        r0 = _window(s, free[0])
        ax.plot(*s.Xd[r0].T, "k--", lw=1.5, label="desired X_d")
        for r in free:
            rows = s.rows(r["t_start"], r["t_end"])
            ax.plot(*s.X[rows].T, lw=1, label=f"trial {r['trial']}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(fontsize=7)
        save(fig, "fig07_free_motion_trajectories.png", "Fig. 7: end-point trajectories, free motion",
             "End-point path of each free-motion trial (forward kinematics of /joint_states) against the "
             "desired circle.")


def _fig_08(plt, save, s: Signals, free: list, contact: list, crank: list, est: list) -> None:
    """Fig. 8: the impedance before and after free-motion learning."""
    if free and s.imp_k.size:  # Fig. 8
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), squeeze=False)
        first, last = _window(s, free[0], "imp"), _window(s, free[-1], "imp")
        names = ["(1,1)", "(1,2)", "(2,1)", "(2,2)"]
        for ax, base, label in ((axes[0][0], 0, "M^-1 K"), (axes[0][1], 4, "M^-1 B")):
            before = s.impedance[first[0], base:base + 4] if first.size else np.zeros(4)
            after = s.impedance[last[-1], base:base + 4] if last.size else np.zeros(4)
            x = np.arange(4)
            ax.bar(x - 0.2, before, 0.4, label="before learning (first step)")
            ax.bar(x + 0.2, after, 0.4, label=f"after trial {free[-1]['trial']}")
            ax.set_xticks(x, names)
            ax.set_title(label)
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=7)
        save(fig, "fig08_impedance_free_motion.png", "Fig. 8: impedance before and after free-motion learning",
             "PCN and VCN outputs (M^-1 K, M^-1 B elements) at the first step of the first free-motion trial "
             "and the last step of the last one (/controller/impedance).")


def _fig_09_16(plt, save, s: Signals, free: list, contact: list, crank: list, est: list) -> None:
    """Figs. 9 and 16: the identification error."""
    from matplotlib.ticker import MaxNLocator

    for fig_no, trials, phase in (("09", contact, "contact"), ("16", crank, "crank")):  # Figs. 9, 16
        if not trials or not s.E_e.size:
            continue
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
        t0 = trials[0]["t_start"]  # the start of learning in this task
        for r in trials:
            sel = (s.E_t >= r["t_start"]) & (s.E_t < r["t_end"])
            a1.plot(s.E_t[sel] - t0, s.E_e[sel], lw=0.6, label=f"trial {r['trial']}")
        a1.set_xlabel("time from the start of learning [s]")
        a1.set_ylabel("E_e [N^2]")
        a1.set_yscale("symlog", linthresh=1e-3)
        a1.legend(fontsize=6, ncol=2)
        k = [r["trial"] for r in trials]
        a2.plot(k, [r.get("mean_E_e") or 0.0 for r in trials], "o-", label="learned EIN")
        if any(r.get("mean_E_e_initial") is not None for r in trials):
            a2.plot(k, [r.get("mean_E_e_initial") or 0.0 for r in trials], "s--", label="EIN at its initial weights")
        a2.set_yscale("log")
        a2.set_xlabel("trial")
        a2.xaxis.set_major_locator(MaxNLocator(integer=True))
        a2.set_ylabel("mean E_e in contact [N^2]")
        a2.legend(fontsize=7)
        for a in (a1, a2):
            a.grid(alpha=0.3)
        save(fig, f"fig{fig_no}_identification_error_{phase}.png",
             f"Fig. {int(fig_no)}: identification error E_e, {phase}",
             f"E_e(t) of eq. {'24' if phase == 'contact' else '49'} over the {phase} trials, from the start of "
             "learning (/env_id/identification_error), and its mean per trial in contact, with the learned EIN and "
             "with the EIN at its initial weights on the same steps (/controller/trials).")


def _fig_10_17(plt, save, s: Signals, free: list, contact: list, crank: list, est: list) -> None:
    """Figs. 10 and 17: the end-point force."""
    for fig_no, trials, phase in (("10", contact, "contact"), ("17", crank, "crank")):  # Figs. 10, 17
        if not trials:
            continue
        fig, ax = plt.subplots(figsize=(7, 3.6))
        last = est[-1].get("center_estimate") if est else None
        for r in trials:
            rows = s.rows(r["t_start"], r["t_end"])
            F = s.F[rows]
            center = r.get("center_estimate", last)  # the geometry the crank trial ran on
            if phase == "crank" and center is not None:
                u = np.asarray(center) - s.X[rows]
                F_n = np.einsum("ij,ij->i", F, u / np.linalg.norm(u, axis=1, keepdims=True))
            else:
                F_n = F[:, 1]
            ax.plot((s.k[rows] - s.k[rows[0]]) * s.dt, F_n, lw=0.8, label=f"trial {r['trial']}")
        if phase == "contact":  # zoom on the contact, as the paper's Fig. 10
            touching = np.concatenate([(s.k[rows] - s.k[rows[0]])[np.hypot(*s.F[rows].T) > CONTACT_THRESHOLD]
                                       for rows in (s.rows(r["t_start"], r["t_end"]) for r in trials)]) * s.dt
            if touching.size:
                ax.set_xlim(touching.min() - 0.2, touching.max() + 0.2)
        ax.axhline(F_D[1], color="k", ls="--", lw=1, label="F_d = 5 N")
        ax.set_xlabel("time in trial [s]")
        ax.set_ylabel("normal force F_cy [N]" if phase == "contact" else "radial force [N]")
        ax.set_ylim(-5, 25)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        save(fig, f"fig{fig_no}_force_{phase}.png", f"Fig. {int(fig_no)}: end-point force, {phase}",
             f"End-point force per {phase} trial (/ft_sensor/wrench; "
             f"{'y component' if phase == 'contact' else 'radial component, towards the estimated centre'}) "
             "against the 5 N target; the y axis is cut at 25 N (impact peaks are in the table).")


def _fig_11_18(plt, save, s: Signals, free: list, contact: list, crank: list, est: list) -> None:
    """Figs. 11 and 18: M^-1 over time."""
    for fig_no, trials, phase in (("11", contact, "contact"), ("18", crank, "crank")):  # Figs. 11, 18
        if not trials or not s.imp_k.size:
            continue
        pick = [trials[0]] + ([trials[-1]] if len(trials) > 1 else [])
        fig, axes = plt.subplots(1, len(pick), figsize=(5 * len(pick), 3.6), squeeze=False)
        for ax, r in zip(axes[0], pick):
            w = _window(s, r, "imp")
            t = (s.imp_k[w] - s.imp_k[w][0]) * s.dt if w.size else np.zeros(0)
            for j, name in enumerate(["(1,1)", "(1,2)", "(2,1)", "(2,2)"]):
                ax.plot(t, s.impedance[w, 8 + j], lw=1, label=name)
            ax.set_title(f"trial {r['trial']}")
            ax.set_xlabel("time in trial [s]")
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel("M^-1 element")
        axes[0][0].legend(fontsize=7)
        save(fig, f"fig{fig_no}_inertia_{phase}.png", f"Fig. {int(fig_no)}: M^-1 over time, {phase}",
             f"FCN output M^-1 (elements (i, j)) in the first and last {phase} trial (/controller/impedance); "
             "zero while the force loop is off.")


def _fig_12(plt, save, s: Signals, free: list, contact: list, crank: list, est: list) -> None:
    """Fig. 12: the virtual trajectories."""
    if contact and s.ref_k.size:  # Fig. 12
        fig, ax = plt.subplots(figsize=(7, 4))
        r0 = _window(s, contact[0])
        ax.plot(*s.Xd[r0].T, "k--", lw=1.2, label="planned X_d")
        for r in contact:
            w = _window(s, r)
            ax.plot(*s.Xv[w].T, lw=0.9, label=f"virtual X_d, trial {r['trial']}")
        ax.axhline(-0.09, color="0.5", lw=2, label="surface y = -0.09 m")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_ylim(-0.13, -0.03)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        save(fig, "fig12_virtual_trajectories.png", "Fig. 12: virtual trajectories, contact",
             "The virtual desired trajectory (eqs. 31-32, /controller/virtual_reference) of each contact trial "
             "near the surface, against the planned circle.")


def _fig_15(plt, save, s: Signals, free: list, contact: list, crank: list, est: list) -> None:
    """Fig. 15: the crank centre and radius errors."""
    from matplotlib.ticker import MaxNLocator

    if est:  # Fig. 15
        fig, ax = plt.subplots(figsize=(5, 3.6))
        ax.semilogy([r["trial"] for r in est], [r.get("center_error") for r in est], "o-", label="e_oc (centre)")
        ax.semilogy([r["trial"] for r in est], [r.get("radius_error") for r in est], "s-", label="e_r (radius)")
        ax.set_xlabel("estimation trial")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel("error [m]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
        save(fig, "fig15_crank_estimation.png", "Fig. 15: crank centre and radius errors",
             "e_oc = |X_oc-hat - X_oc| and e_r = |r-hat - r| after each estimation push (eqs. 36-43; "
             "/controller/trials).")


# Each figure function, the figures it draws and the topics beside NEEDED (which every bag the report reads
# has) they are drawn from
DRAWN_FROM = (
    (_fig_07, "Fig. 7 (free-motion trajectories)", ("/controller/reference",)),
    (_fig_08, "Fig. 8 (impedance, free motion)", ("/controller/impedance",)),
    (_fig_09_16, "Figs. 9 and 16 (identification error)", ("/env_id/identification_error",)),
    (_fig_10_17, "Figs. 10 and 17 (end-point force)", ()),
    (_fig_11_18, "Figs. 11 and 18 (M^-1 over time)", ("/controller/impedance",)),
    (_fig_12, "Fig. 12 (virtual trajectories)", ("/controller/reference", "/controller/virtual_reference")),
    (_fig_15, "Fig. 15 (crank estimation)", ()),
)


def figures(s: Signals, table: list[dict], out: Path) -> tuple[list[tuple[str, str, str]], list[str]]:
    """Write the PNGs; returns (file, title, what it shows) for each figure written, and a line for each
    figure function not drawn because the bag lacks a topic of DRAWN_FROM."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    made = []

    def save(fig, name, title, caption):
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(out / name, dpi=80)
        plt.close(fig)
        made.append((name, title, caption))

    free, contact, crank = (_phase_trials(table, p) for p in ("free_motion", "contact", "crank"))
    est = _phase_trials(table, "crank_estimation")
    not_drawn = []
    for draw, which, topics in DRAWN_FROM:
        missing = [t for t in topics if t not in s.topics]
        if missing:
            not_drawn.append(f"{which} not drawn: the bag has no {' and no '.join(missing)}")
            continue
        draw(plt, save, s, free, contact, crank, est)
    return made, not_drawn


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def _to_stderr(line: str) -> None:
    print(f"impedance_cell report: {line}", file=sys.stderr)


def report(bag: Path, out: Path | None = None, warn=_to_stderr) -> Path:
    """Write metrics.json, the figures and report.md into ``out`` (default: ``BAG/report``); each figure
    not drawn for a topic the bag lacks is a line to ``warn``."""
    bag = Path(bag)
    s = load(bag)
    if not s.trials:
        raise BagReadError(f"{bag}: no trials on /controller/trials", "report")
    table = trial_table(s)
    out = Path(out) if out is not None else (bag if bag.is_dir() else bag.parent) / "report"
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(
        {"bag": str(bag), "dt": s.dt, "recomputed_from_signals": list(RECOMPUTED),
         "copied_from_controller_trials": list(COPIED), "trials": table}, indent=1))
    made, not_drawn = figures(s, table, out)
    for line in not_drawn:
        warn(line)
    lines = [f"# Report of `{bag.name}`", "",
             f"{len(s.k)} steps of {s.dt * 1e3:g} ms ({len(s.k) * s.dt:.1f} s of sim time), {len(table)} trials. "
             "Computed from the bag alone by `impedance_cell report`; the metrics are in `metrics.json`.", ""]
    lines += [f"- {line}" for line in not_drawn] + ([""] if not_drawn else [])
    for name, title, caption in made:
        lines += [f"## {title}", "", caption, "", f"![{title}]({name})", ""]
    lines += ["## Per-trial metrics", "",
              "Tracking errors, peak force, contact time and RMS force errors are recomputed from the signals; "
              "mean E_e and the crank errors are the controller's, from `/controller/trials`. RMS dF is over every "
              "step in contact; masked leaves out 0.1 s after each onset, +-5 mm around the model switch and the "
              "lift-off.", "",
              "| phase | trial | t_start [s] | t_end [s] | RMS e [m] | max e [m] | RMS dF [N] | RMS dF, masked [N] "
              "| peak F [N] | contact [s] | mean E_e [N^2] | e_oc [m] | e_r [m] |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in table:
        lines.append(f"| {r['phase']} | {r['trial']} | {r['t_start']:.3f} | {r['t_end']:.3f} | "
                     f"{_fmt(r['rms_tracking_error'], '.2e')} | {_fmt(r['max_tracking_error'], '.2e')} | "
                     f"{_fmt(r['rms_force_error'], '.3f')} | {_fmt(r['rms_force_error_masked'], '.3f')} | "
                     f"{_fmt(r['peak_force'], '.1f')} | "
                     f"{_fmt(r['contact_time'], '.3f')} | {_fmt(r.get('mean_E_e'), '.3g')} | "
                     f"{_fmt(r.get('center_error'), '.2e')} | {_fmt(r.get('radius_error'), '.2e')} |")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return out
