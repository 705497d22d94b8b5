"""``impedance_cell bench``: steps per second of the full contact-learning loop, in one process; with
``--graph`` also the raw rclpy round trip and the node graph's real-time factor and memory (each graph run
is ``impedance_cell run`` as a user starts it, its figures read from its run.json).

The loop measured is the one of the contact phase: simulator (surface environment), impedance law with
PCN/VCN/FCN forward passes, F_c-hat (linear model + EIN), and learning of FCN and EIN and the virtual
trajectory at every step. A free-motion trial first trains PCN/VCN (not timed).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from impedance_learning.core.controller import Mode
from impedance_learning.core.trajectory import LineTrajectory
from impedance_learning.experiment import scenario as scenarios
from impedance_learning.experiment.runner import InProcessCell
from sim_node.physics import EnvironmentKind

from .machine import cpu_times, steal_fraction


def contact_loop_rate(scenario_name: str = "contact", seconds: float | None = None, repeats: int = 3) -> dict:
    """Best and median steps/s over ``repeats`` contact trials of ``seconds`` simulated seconds."""
    sc = scenarios.load(scenario_name)
    cell = InProcessCell(sc)
    cell.run_motion(Mode.TRACK, sc.circle, sc.circle.period)
    cell.sim.set_environment(EnvironmentKind.SURFACE)
    seconds = seconds or sc.circle.period
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        log = cell.run_motion(Mode.CONTACT, sc.circle, seconds, key="contact")
        rates.append(log.n / (time.perf_counter() - t0))
    rates.sort()
    return {"steps": log.n, "contact_steps": int(log.contact.sum()), "best_steps_per_s": rates[-1],
            "median_steps_per_s": rates[len(rates) // 2], "real_time_factor_at_1kHz": rates[len(rates) // 2] / 1000.0}


def sliding_contact_rate(scenario_name: str = "contact", seconds: float = 4.0, repeats: int = 3) -> dict:
    """Steps/s when every step is in contact with the force loop on (the worst case): the end-point slides
    along the surface, 5 mm below it as planned, across the model switch."""
    sc = scenarios.load(scenario_name)
    cell = InProcessCell(sc)
    cell.run_motion(Mode.TRACK, sc.circle, sc.circle.period)
    y = sc.surface.y_surface
    start = cell.sim.end_point()[0]
    a, b = (-0.14, y + 0.002), (-0.14, y - 0.005)
    cell.run_motion(Mode.TRACK, LineTrajectory(tuple(start), a, 2.0), 2.0, learn=False)
    cell.sim.set_environment(EnvironmentKind.SURFACE)
    cell.run_motion(Mode.CONTACT, LineTrajectory(a, b, 0.5), 0.5, key="descend")
    rates, contact = [], []
    for i in range(repeats):
        c, d = ((-0.14, b[1]), (-0.06, b[1])) if i % 2 == 0 else ((-0.06, b[1]), (-0.14, b[1]))
        t0 = time.perf_counter()
        log = cell.run_motion(Mode.CONTACT, LineTrajectory(c, d, seconds), seconds, key=f"slide{i % 2}")
        rates.append(log.n / (time.perf_counter() - t0))
        contact.append(float(log.force_active.mean()))
    rates.sort()
    return {"steps": log.n, "force_loop_fraction": min(contact), "median_steps_per_s": rates[len(rates) // 2],
            "best_steps_per_s": rates[-1]}


class _TimedRecorder:
    """A recorder's calls, timed: ``seconds`` spent inside them."""

    def __init__(self, recorder):
        self.recorder, self.seconds = recorder, 0.0

    def __getattr__(self, name):  # (once per name: the timed method is kept on the instance)
        method = getattr(self.recorder, name)

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t0

        setattr(self, name, timed)
        return timed


def recording_cost(scenario_name: str = "contact", repeats: int = 3) -> dict:
    """What the in-process recorder (bag/inprocess.py, into a temporary bag) costs contact trials: the time
    spent inside its calls (closing the bag included) as a share of the recorded trials' time, and the
    steps/s of recorded and unrecorded trials alternated in one process (both see the same phases of the
    machine; their ratio also counts what the recorder does to the caches, and the machine's noise)."""
    from impedance_learning.bag.inprocess import InProcessRecorder

    sc = scenarios.load(scenario_name)
    cell = InProcessCell(sc)
    cell.run_motion(Mode.TRACK, sc.circle, sc.circle.period)
    cell.sim.set_environment(EnvironmentKind.SURFACE)
    rates: dict[bool, list[float]] = {True: [], False: []}
    recorded_s = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        recorder = _TimedRecorder(InProcessRecorder(Path(tmp) / "bag", cell.sim.arm.joint_names, cell.dt,
                                                    sc.urdf.read_text()))
        try:
            for _ in range(repeats):
                for record in (True, False):
                    t0 = time.perf_counter()
                    log = cell.run_motion(Mode.CONTACT, sc.circle, sc.circle.period, key="contact",
                                          recorder=recorder if record else None)
                    elapsed = time.perf_counter() - t0
                    rates[record].append(log.n / elapsed)
                    recorded_s += elapsed if record else 0.0
            t0 = time.perf_counter()
            recorder.close()  # (the last block, the summary: part of recording's cost)
            recorded_s += time.perf_counter() - t0
        finally:
            recorder.recorder.close()
    med = {k: sorted(v)[len(v) // 2] for k, v in rates.items()}
    return {"recorded_steps_per_s": med[True], "unrecorded_steps_per_s": med[False], "repeats": repeats,
            "recorder_share": recorder.seconds / recorded_s, "rate_ratio": med[True] / med[False]}


class GraphRunFailed(RuntimeError):
    """A graph run that did not complete; ``summary`` is its run.json (status, error, where)."""

    def __init__(self, summary: dict):
        super().__init__(summary.get("error") or summary.get("status"))
        self.summary = summary


def graph_run(scenario_name: str = "bench", mode: str = "lockstep", record: bool = True) -> dict:
    """One ``impedance_cell run`` of the scenario on the node graph; its run.json (GraphRunFailed if it did
    not complete)."""
    with tempfile.TemporaryDirectory() as tmp:
        argv = [sys.executable, "-m", "impedance_learning.cell.cli", "run", "--scenario", scenario_name, "--out",
                tmp, "--quiet"] + (["--realtime"] if mode == "realtime" else []) + ([] if record else ["--no-record"])
        proc = subprocess.run(argv, capture_output=True, text=True)
        path = Path(tmp) / "run.json"
        if not path.is_file():
            raise GraphRunFailed({"status": "failed", "error": proc.stderr.strip()[-500:], "where": {}})
        summary = json.loads(path.read_text())
    if summary.get("status") != "completed":
        raise GraphRunFailed(summary)
    return summary


def graph_rate(scenario_name: str = "bench", runs: int = 1, mode: str = "lockstep", record: bool = True) -> list[dict]:
    """Graph runs of the ``bench`` scenario (a free-motion trial, two contact trials with every node
    learning): per-trial real-time factors, overall factor, each node's peak RSS, the trials' metrics and
    the simulator's last /diagnostics values (deadline misses and held commands in real time)."""
    out = []
    for _ in range(runs):
        before = cpu_times()
        summary = graph_run(scenario_name, mode, record)
        trials = [t for t in summary["trials"] if t["phase"] != "before_learning"]
        rtf = [(t["phase"], (t["t_end"] - t["t_start"]) / w) for t, w in zip(trials, summary["trial_wall_time_s"])]
        steps = max(1, round(summary["sim_time_s"] / summary["scenario_values"]["dt"]))
        out.append({"trial_rtf": rtf, "real_time_factor": summary["real_time_factor"],
                    "steal": steal_fraction(before, cpu_times()),
                    "peak_rss_mib": summary["peak_rss_mib"], "cpus": summary["cpus"], "trials": trials,
                    "cpu_us_per_step": {n: 1e6 * c / steps for n, c in summary.get("stepping_cpu_time_s", {}).items()},
                    "sim": summary["diagnostics"].get("sim: physics", {}).get("values", {}),
                    "controller": summary["diagnostics"].get("controller: impedance law", {}).get("values", {})})
    return out


def _steal(x: float | None) -> str:
    return "CPU steal -" if x is None else f"CPU steal {100 * x:.1f} %"


def _values(xs) -> str:
    return ", ".join("-" if x is None else f"{x:.3f}" for x in xs)


# bench --graph also runs lockstep and real time with this share of each CPU taken (slowdown.py): about
# the slow phases of this VM in which real time used to fail (docs/performance.md)
SLOWDOWN_FRACTION = 0.15


def _realtime_run(label: str, lock_force: list) -> None:
    """One real-time run of the bench scenario with the recorder, the latency probe beside it; printed."""
    from .latency import LatencyProbe, describe

    probe = LatencyProbe().start()  # the machine's own lateness alongside the run (latency.py)
    try:
        realtime = graph_rate(mode="realtime")
    except GraphRunFailed as exc:  # e.g. the simulator's divergence check stopped it
        w = exc.summary.get("where") or {}
        print(f"graph run ({label}): stopped: {exc} (phase {w.get('phase')}, sim time "
              f"{w.get('sim_time_s', 0.0):.1f} s)")
        realtime = []
    finally:
        floor = probe.stop()
    for r in floor:
        print(f"latency probe during the {label} run, {describe(r)}")
    for g in realtime:
        sim, ctrl = g["sim"], g["controller"]
        steps = max(1, int(sim.get("steps", 0)))
        force = [t["rms_force_error"] for t in g["trials"] if t["phase"] == "contact"]
        print(f"graph run ({label}): {g['real_time_factor']:.2f}x; {_steal(g['steal'])}; sim steps {steps}, "
              f"deadline misses "
              f"{sim.get('deadline_misses')} ({100 * int(sim.get('deadline_misses', 0)) / steps:.2f} %), "
              f"held commands {sim.get('held_commands')} ({100 * int(sim.get('held_commands', 0)) / steps:.1f} %), "
              f"safe-stop steps {sim.get('safe_stop_steps')}, controller steps on late weights "
              f"{ctrl.get('late_weight_steps')}; contact RMS force error "
              f"{_values(force)} N (lockstep {_values(lock_force)} N)")


def _reference_pair(first: dict, last: dict) -> dict:
    """The mean of the references measured before and after a set of figures."""
    return {k: 0.5 * (first[k] + last[k]) for k in first}


def _graph_figures(graph_runs: int, round_trip_us: float, ref: dict) -> None:
    """``bench --graph``'s node-graph part: lockstep runs with and without the recorder (alternated), the
    round trip after them, newcomers joining, a real-time run, and both again under an emulated slow phase."""
    from . import workloads
    from .pingpong import measure

    factors = {True: [], False: []}
    for i in range(graph_runs):  # alternated, so both see the same phases of a noisy machine
        for record in (False, True):
            g = graph_rate(record=record)[0]
            factors[record].append(g["real_time_factor"])
            trials = ", ".join(f"{ph} {r:.2f}x" for ph, r in g["trial_rtf"])
            rss = ", ".join(f"{n} {v:.0f}" for n, v in g["peak_rss_mib"].items())
            cpu = ", ".join(f"{n} {v:.0f}" for n, v in g["cpu_us_per_step"].items())
            share = workloads.round_trip_share(g["real_time_factor"], round_trip_us)
            cpu_ref = ", ".join(f"{n} {workloads.cpu_ratio(v, ref['python_us']):.3f}"
                                for n, v in g["cpu_us_per_step"].items())
            print(f"graph run {i + 1} (lockstep, {'with' if record else 'without'} the recorder, CPUs "
                  f"{g['cpus']}): {g['real_time_factor']:.2f}x real time overall ({share:.2f} of the "
                  f"round-trip limit); {_steal(g['steal'])}; "
                  f"per trial: {trials}; "
                  f"CPU per step [us]: {cpu} (in Python workloads: {cpu_ref}); "
                  f"peak RSS [MiB]: {rss} (total {sum(g['peak_rss_mib'].values()):.0f})")
    p = measure(n=2000, publication_mode="SYNCHRONOUS")
    print(f"rclpy ping-pong after the lockstep runs (synchronous publication): median {p['median_us']:.0f} us "
          f"(the shares above are of the {round_trip_us:.0f} us measured before them)")
    cost = 1.0 - sum(factors[True]) / sum(factors[False])
    print(f"recording costs {100 * cost:.0f} % of the real-time factor (mean "
          f"{sum(factors[False]) / graph_runs:.2f}x without, {sum(factors[True]) / graph_runs:.2f}x with)")
    lock_force = [t["rms_force_error"] for t in g["trials"] if t["phase"] == "contact"]
    from . import discovery

    print(f"newcomers joining a lockstep run (discovery.py): {discovery.describe(discovery.probe())}")
    _realtime_run("real time", lock_force)
    # the same under an emulated slow phase of this VM (slowdown.py), lockstep first: the limit on
    # deadline misses applies where the graph keeps up
    from .slowdown import Slowdown, describe as describe_slowdown

    taken = Slowdown(SLOWDOWN_FRACTION).start()
    try:
        g = graph_rate(record=True)[0]
    finally:
        for r in taken.stop():
            print(f"slowdown during the lockstep run, {describe_slowdown(r)}")
    print(f"graph run (lockstep, with the recorder, {100 * SLOWDOWN_FRACTION:g} % of each CPU taken): "
          f"{g['real_time_factor']:.2f}x real time overall; "
          f"per trial: {', '.join(f'{ph} {r:.2f}x' for ph, r in g['trial_rtf'])}")
    taken = Slowdown(SLOWDOWN_FRACTION).start()
    try:
        _realtime_run(f"real time, {100 * SLOWDOWN_FRACTION:g} % of each CPU taken", lock_force)
    finally:
        for r in taken.stop():
            print(f"slowdown during the real-time run, {describe_slowdown(r)}")


def main(repeats: int = 3, graph: bool = False, graph_runs: int = 3) -> int:
    from . import workloads

    round_trip_us = None
    if graph:
        from .pingpong import measure

        for mode in ("ASYNCHRONOUS", "SYNCHRONOUS"):  # rclpy's default, and the cell's (dds.py)
            before = cpu_times()
            p = measure(n=2000, publication_mode=mode)
            print(f"rclpy ping-pong between two processes ({mode.lower()} publication): median "
                  f"{p['median_us']:.0f} us, p99 {p['p99_us']:.0f} us over {p['round_trips']} round trips; "
                  f"{_steal(steal_fraction(before, cpu_times()))}")
        round_trip_us = p["median_us"]  # synchronous: the cell's publication mode
    first = workloads.measure()
    print(f"before the in-process figures, {workloads.describe(first)}")
    before = cpu_times()
    r = contact_loop_rate(repeats=repeats)
    steal = _steal(steal_fraction(before, cpu_times()))
    s = sliding_contact_rate(repeats=repeats)
    rec = recording_cost(repeats=repeats)
    last = workloads.measure()
    print(f"after the in-process figures, {workloads.describe(last)}")
    ref = _reference_pair(first, last)
    print(f"in-process contact trial (circle, surface, all learning on): {r['median_steps_per_s']:.0f} steps/s "
          f"median, {r['best_steps_per_s']:.0f} best, over {r['steps']} steps per run "
          f"({r['contact_steps']} in contact); {r['real_time_factor_at_1kHz']:.2f}x real time at 1 kHz; "
          f"{steal}; {workloads.rate_ratio(r['median_steps_per_s'], ref['python_us']):.2f} steps per Python "
          f"workload, {workloads.rate_ratio(r['median_steps_per_s'], ref['numpy_us']):.2f} per numpy workload")
    print(f"in-process sliding contact (every step in contact, force loop on "
          f"{100 * s['force_loop_fraction']:.0f} %): {s['median_steps_per_s']:.0f} steps/s median, "
          f"{s['best_steps_per_s']:.0f} best, over {s['steps']} steps per run; "
          f"{workloads.rate_ratio(s['median_steps_per_s'], ref['python_us']):.2f} steps per Python workload, "
          f"{workloads.rate_ratio(s['median_steps_per_s'], ref['numpy_us']):.2f} per numpy workload")
    print(f"in-process recording (bag/inprocess.py): {100 * rec['recorder_share']:.1f} % of the recorded contact "
          f"trials' time was spent in the recorder (closing the bag included); recorded and unrecorded trials "
          f"alternated: {rec['recorded_steps_per_s']:.0f} and {rec['unrecorded_steps_per_s']:.0f} steps/s median "
          f"(ratio {rec['rate_ratio']:.2f})")
    if graph:
        _graph_figures(graph_runs, round_trip_us, ref)
    return 0
