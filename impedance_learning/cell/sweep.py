"""Many runs side by side: ``impedance_cell sweep`` (one scenario over seeds) and ``impedance_cell ablate``
(the scenario with each learned part switched off in turn, over seeds).

Every run is ``impedance_cell run`` in a process of its own (in-process by default; ``--graph``: on the node
graph, each run in a domain of its own), as many at a time as there are CPUs; each writes its run directory
under the output directory, and the tables are computed from their run.json files alone.
"""

from __future__ import annotations

import ctypes
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import yaml

from impedance_learning.core.errors import ConfigError
from impedance_learning.core.metrics import drift
from impedance_learning.experiment import scenario as scenarios

# The variants of an ablation: what each switches off, as learning rates set to zero (docs/method.md);
# each variant is {scenario section: {key: value}} over the scenario.
ABLATIONS = {
    "everything learning": {},
    "FCN frozen at its initial weights": {"rates": {"eta_f_max": 0.0, "eta_f_max_crank": 0.0}},
    "EIN frozen at its initial weights": {"rates": {"eta_e": 0.0, "eta_e_crank": 0.0}},
    "no trajectory modification (eqs. 31-32)": {"rates": {"eta_d_max": 0.0, "eta_d_max_crank": 0.0}},
    "PCN/VCN at their initial weights": {"rates": {"eta_p": 0.0, "eta_v": 0.0}},
    "crank geometry given (no estimation error; a probe)": {"estimation": {"given": True}},
}
# The deviations from the paper (docs/method.md, "Deviations"), each switched back to the paper as printed,
# and the options that are off by default, switched on.
DEVIATIONS = {
    "as built (defaults)": {},
    "no force-loop gate (paper)": {"controller": {"force_loop_gate": False}},
    "no onset hold (paper)": {"controller": {"onset_hold": 0.0}},
    "X_d modified along both axes (paper)": {"controller": {"modify_stiff_axes_only": False}},
    "dF-hat/dX without the EIN term": {"controller": {"sensitivity_with_ein": False}},
    "X_d carried from trial to trial (option)": {"controller": {"carry_virtual_trajectory": True}},
    "the graph's schedule (10, 20; 1, 2)": {"schedule": {"batch": 10, "delay": 20, "env_batch": 1, "env_delay": 2}},
    "FCN carried over into the crank (option)": {"learner": {"fresh_fcn_for_crank": False}},
    "eq. 46 integrated (paper)": {"crank_model": {"one_step": False}},
    "K_c, B_c full, every entry adapted (paper)": {"crank_model": {"diagonal": False, "adapt_all": True}},
    "the crank model as printed (both)": {"crank_model": {"one_step": False, "diagonal": False, "adapt_all": True}},
    "no null-space stiffness on the crank": {"controller": {"crank_null_stiffness": 0.0}},
    "geometry estimated once, not refitted (paper)": {"estimation": {"refine": False}},
    "eq. 22 not clamped at >= 0 (paper)": {"surface_model": {"clamp": False}},
    "the arm led 1 mm off the handle": {"program": {"handle_error": 0.001}},
}
# The numbers the paper does not print (docs/method.md, "Numbers the paper does not give") that are scenario
# keys: each at a third and at three times its default (a tuple: each element), one at a time.
UNPRINTED_NUMBERS = (("networks", "f_output_gain"), ("networks", "ein_output_gain"),
                     ("networks", "ein_crank_output_gain"), ("networks", "hidden_gain"),
                     ("networks", "pv_input_scale"), ("networks", "f_input_scale"), ("networks", "ein_input_scale"),
                     ("crank_model", "bound"), ("estimation", "v0"), ("estimation", "v1"), ("estimation", "gamma"),
                     ("controller", "push_filter"),
                     ("controller", "contact_threshold"), ("controller", "onset_hold"),
                     ("controller", "null_stiffness"), ("controller", "crank_null_stiffness"),
                     ("crank", "K_grasp"), ("crank", "B_grasp"))
# (the numbers that act on a crank phase only)
UNPRINTED_CRANK_ONLY = {("networks", "ein_crank_output_gain"), ("controller", "crank_null_stiffness"),
                        ("crank", "K_grasp"), ("crank", "B_grasp"), ("crank_model", "bound"), ("estimation", "v0"),
                        ("estimation", "v1"), ("estimation", "gamma"), ("controller", "push_filter")}


def _scaled(value, factor: float):
    return tuple(factor * v for v in value) if isinstance(value, tuple) else factor * value


def unprinted_variants() -> dict[str, dict]:
    """{label: variant} of UNPRINTED_NUMBERS, the defaults read from the scenario's sections; a value beyond
    the setting's upper bound is the bound (gamma of eqs. 42-43: 1, no filtering)."""
    out: dict[str, dict] = {"as built (defaults)": {}}
    for section, key in UNPRINTED_NUMBERS:
        cls = scenarios.SECTIONS[section]
        default = getattr(cls(), key)
        high = next(f.metadata.get("high") for f in dataclasses.fields(cls) if f.name == key)
        for name, factor in (("a third", 1.0 / 3.0), ("three times", 3.0)):
            value = _scaled(default, factor)
            if high is not None and not isinstance(value, tuple) and value > high:
                value, name = float(high), "its upper bound"
            shown = (", ".join(f"{v:.3g}" for v in value) if isinstance(value, tuple) else f"{value:.3g}")
            out[f"{section}.{key} = {shown} ({name})"] = {section: {key: value}}
    return out


UNPRINTED = unprinted_variants()
VARIANTS = {"ablations": ABLATIONS, "deviations": DEVIATIONS, "unprinted": UNPRINTED}
# variants that only act on a crank phase: left out of a scenario without one
CRANK_ONLY = ("crank geometry given (no estimation error; a probe)", "FCN carried over into the crank (option)",
              "eq. 46 integrated (paper)", "K_c, B_c full, every entry adapted (paper)",
              "the crank model as printed (both)", "no null-space stiffness on the crank",
              "geometry estimated once, not refitted (paper)", "the arm led 1 mm off the handle") + tuple(
    label for label, v in UNPRINTED.items()
    if v and all((section, key) in UNPRINTED_CRANK_ONLY for section, keys in v.items() for key in keys))
# The metrics of the ablation table, per task phase: (run.json key, label, unit scale, format, columns shown)
SUMMARY = (("rms_force_error", "force error, all contact [N]", 1.0, ".2f", ("first", "last")),
           ("rms_force_error_outside_switch_liftoff", "claimed region [N]", 1.0, ".2f", ("last",)),
           ("rms_force_error_masked", "masked [N]", 1.0, ".2f", ("last",)),
           ("mean_E_e", "mean E_e [N^2]", 1.0, ".3g", ("last",)),
           ("mean_E_e_initial", "E_e, initial EIN [N^2]", 1.0, ".3g", ("last",)),
           ("mean_E_e_tangential", "E_e, tangential part [N^2]", 1.0, ".3g", ("last",)),
           ("rms_tracking_error", "tracking error [mm]", 1e3, ".2f", ("first", "last")),
           ("contact_time", "contact [s]", 1.0, ".2f", ("last",)))
# over a task's trials of each run: (label, unit scale, format) of the drift of its all-contact force error
DRIFT = ("drift [N]", 1.0, ".2f")
_PRCTL, _PR_SET_PDEATHSIG = ctypes.CDLL(None, use_errno=True).prctl, 1  # (looked up here, not after fork)
STOP_GRACE_S = 20.0  # a run told to stop (SIGTERM) has this long to finish its bag before SIGKILL [s]


def parse_seeds(text: str) -> list[int]:
    """'1-10', '1,3,5' or '4' as a list of seeds; ConfigError naming --seeds if malformed."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            a, _, b = part.strip().partition("-")
            seeds += list(range(int(a), int(b) + 1)) if b else [int(a)]
    except ValueError as exc:
        raise ConfigError("--seeds", f"give seeds as 1-10, 1,3,5 or 4, got {text!r}") from exc
    if not seeds or min(seeds) < 0:
        raise ConfigError("--seeds", f"need at least one seed >= 0, got {text!r}")
    return seeds


def write_scenario(sc: scenarios.Scenario, path: Path) -> Path:
    """The scenario, every value of it, as a scenario file."""
    path.write_text(yaml.safe_dump(sc.values, sort_keys=False))
    return path


def run_env(graph: bool) -> dict:
    """The environment of a run's process: on the graph each run picks a free domain of its own
    (cell/supervisor.py), and its DDS stays on its host (discovery on this machine only)."""
    env = dict(os.environ)
    if graph:
        env.pop("ROS_DOMAIN_ID", None)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def _die_with_parent() -> None:
    """In the run's process before it starts: a session of its own (a stop signals its whole group), and
    SIGTERM when the thread that started it dies (prctl PR_SET_PDEATHSIG: a sweep or a Dask worker killed by
    SIGKILL leaves no run behind; SIGTERM stops a run as Ctrl-C does)."""
    os.setsid()
    _PRCTL(_PR_SET_PDEATHSIG, signal.SIGTERM)


def run_one(scenario: Path, seed: int, run_dir: Path, graph: bool = False, record: str = "lean",
            stop=lambda: False, poll_s: float = 0.2) -> dict:
    """``impedance_cell run`` of one scenario file and seed into ``run_dir``, as a process of its own (its
    stderr in run_dir/run.log); its run.json, or {"status": "failed", "seed", "error": one line} if it wrote
    none. ``stop()`` is asked every ``poll_s``: when it says so, the run is stopped (SIGTERM to its group,
    SIGKILL after STOP_GRACE_S) and the result is {"status": "cancelled", ...}."""
    run_dir.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "impedance_learning.cell.cli", "run", "--scenario", str(scenario), "--seed",
            str(seed), "--out", str(run_dir), "--quiet", "--record", record] + ([] if graph else ["--in-process"])
    with open(run_dir / "run.log", "wb") as log:
        proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                env=run_env(graph), preexec_fn=_die_with_parent)
    cancelled = False
    try:
        while proc.poll() is None:
            if not cancelled and stop():
                cancelled = True
                os.killpg(proc.pid, signal.SIGTERM)
                try:
                    proc.wait(STOP_GRACE_S)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
            time.sleep(poll_s)
    finally:  # (the caller interrupted or failed: the run with it)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    if cancelled:
        return {"status": "cancelled", "seed": seed, "error": "cancelled"}
    path = run_dir / "run.json"
    if proc.returncode in (0, 1) and path.is_file():  # completed, or stopped where run.json says
        return json.loads(path.read_text())
    lines = [line for line in (run_dir / "run.log").read_text(errors="replace").splitlines() if line.strip()]
    return {"status": "failed", "seed": seed, "error": f"exit {proc.returncode}: " + (lines[-1][-300:] if lines else "")}


class Progress:
    """How a study stands: runs done, running, failed and queued, and an estimate of the time left (the
    mean wall time per finished run so far, times the runs not finished); on a terminal a bar redrawn in
    place, else a plain line per change. ``line`` (what became of one run) is printed above the bar."""

    def __init__(self, total: int, stream=None, tty: bool | None = None, clock=time.monotonic):
        self.total, self.stream, self.clock = total, stream or sys.stderr, clock
        self.tty = self.stream.isatty() if tty is None else tty
        self.start = clock()
        self.counts = (0, 0, 0)

    def text(self, done: int, running: int, failed: int) -> str:
        finished = done + failed
        queued = self.total - finished - running
        left = ""
        if 0 < finished < self.total:
            left = f", about {_duration((self.clock() - self.start) / finished * (self.total - finished))} left"
        return f"{done}/{self.total} done, {running} running, {failed} failed, {queued} queued{left}"

    def update(self, done: int, running: int, failed: int, line: str | None = None) -> None:
        if line is None and (done, running, failed) == self.counts:
            return
        self.counts = (done, running, failed)
        text = self.text(done, running, failed)
        if self.tty:
            width = 20
            filled = round(width * (done + failed) / max(1, self.total))
            self.stream.write("\r\x1b[K" + (f"{line}\n" if line else "") + f"[{'#' * filled}{'.' * (width - filled)}] {text}")
            if done + failed == self.total:
                self.stream.write("\n")
        else:
            self.stream.write((f"{line} ({text})" if line else text) + "\n")
        self.stream.flush()


def _duration(seconds: float) -> str:
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


def run_line(label: str, seed: int, run: dict) -> str:
    """One line of what became of a run: 'paper, seed 3: completed' or its outcome."""
    return f"{label}, seed {seed}: " + ("completed" if completed(run) else outcome(run))


def run_many(jobs: list[tuple[str, Path, int]], out: Path, graph: bool = False, processes: int | None = None,
             progress: Progress | None = None, record: str = "lean", scheduler: str | None = None,
             keys: str | None = None) -> dict[tuple[str, int], dict]:
    """Run each (label, scenario file, seed) with ``impedance_cell run`` into out/<label>-seed<seed>:
    ``processes`` at a time on this machine (default: the CPUs), or, given ``scheduler``, as tasks of the Dask
    cluster there (cell/cluster.py, TLS with the certificates of ``keys``). {(label, seed): run.json} of every
    job; each run's out/<...>/location.json says where its bag and logs are. A run that diverged has its
    run.json (status ``diverged``, where, the trials up to there); one that wrote none is {"status":
    "failed", "error": ...}. Ctrl-C stops every run and raises KeyboardInterrupt."""
    progress = progress or Progress(len(jobs))
    if scheduler is not None:
        from .cluster import run_jobs

        return run_jobs(jobs, out, graph, record, scheduler, keys, progress)
    processes = processes or len(os.sched_getaffinity(0))
    lock, stopping = threading.Lock(), threading.Event()
    state = {"done": 0, "running": 0, "failed": 0}
    host = socket.gethostname()

    def one(job):
        label, scenario, seed = job
        run_dir = out / run_name(label, seed)
        with lock:
            state["running"] += 1
            progress.update(**state)
        result = run_one(scenario, seed, run_dir, graph, record, stop=stopping.is_set)
        write_location(run_dir, host, host, run_dir.resolve())
        with lock:
            state["running"] -= 1
            state["done" if completed(result) else "failed"] += 1
            progress.update(**state, line=run_line(label, seed, result))
        return (label, seed), result

    pool = ThreadPoolExecutor(max_workers=processes)
    try:
        return dict(pool.map(one, jobs))
    except KeyboardInterrupt:
        stopping.set()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def write_location(run_dir: Path, host: str, worker: str, path: Path) -> None:
    """run_dir/location.json: on which host (and Dask worker) the run's bag and logs are, and where."""
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "location.json").write_text(json.dumps({"host": host, "worker": worker, "path": str(path)}) + "\n")


def completed(run: dict) -> bool:
    """Whether a run of :func:`run_many` ran its whole scenario."""
    return run.get("status", "completed") == "completed"


def outcome(run: dict) -> str:
    """What became of a run that did not complete: "diverged at step N", "no crank estimate at step N",
    "cancelled" or "failed: <its one-line reason>"."""
    if run.get("status") == "diverged":
        return f"diverged at step {run['where']['step']}"
    if run.get("status") == "no_estimate":
        return f"no crank estimate at step {run['where']['step']}"
    if run.get("status") == "cancelled":
        return "cancelled"
    return "failed" + (f": {run['error']}" if run.get("error") else "")


def _slug(label: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in label).strip("_").lower()[:40]


def run_name(label: str, seed: int) -> str:
    """The directory name of a study's run: ``<label>-seed<seed>`` (local and cluster alike)."""
    return f"{_slug(label)}-seed{seed}"


def _stats(values: list[float]) -> tuple[float, float, float]:
    xs = sorted(values)
    n = len(xs)
    median = xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])
    return median, xs[0], xs[-1]


def trial_statistics(runs: list[dict]) -> list[dict]:
    """Per (phase, trial) of the runs' trials: median, min and max of every numeric metric over the runs."""
    groups: dict[tuple[str, int], list[dict]] = {}
    for run in runs:
        for t in run["trials"]:
            groups.setdefault((t["phase"], t["trial"]), []).append(t)
    rows = []
    for (phase, trial), ts in groups.items():
        row = {"phase": phase, "trial": trial, "runs": len(ts)}
        keys = sorted({k for t in ts for k, v in t.items() if isinstance(v, (int, float)) and not isinstance(v, bool)})
        for k in keys:
            vals = [t[k] for t in ts if isinstance(t.get(k), (int, float)) and not isinstance(t.get(k), bool)]
            if vals and k not in ("trial",):
                row[k] = dict(zip(("median", "min", "max"), _stats(vals)))
        rows.append(row)
    return rows


def _cell(stat: dict | None, scale: float, spec: str) -> str:
    if not stat:
        return "-"
    m, lo, hi = (scale * stat[k] for k in ("median", "min", "max"))
    return f"{m:{spec}} [{lo:{spec}}, {hi:{spec}}]"


def sweep_markdown(rows: list[dict], seeds: list[int]) -> str:
    """The sweep's table: every trial, the median [min, max] over the seeds of its main metrics."""
    lines = [f"Median [min, max] over seeds {_seed_text(seeds)}.", "",
             "| phase | trial | tracking error [mm] | force error, all contact [N] | masked [N] | mean E_e [N^2] | "
             "E_e, initial EIN [N^2] | centre error [mm] |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['phase']} | {r['trial']} | {_cell(r.get('rms_tracking_error'), 1e3, '.2f')} | "
                     f"{_cell(r.get('rms_force_error'), 1, '.2f')} | {_cell(r.get('rms_force_error_masked'), 1, '.2f')} | "
                     f"{_cell(r.get('mean_E_e'), 1, '.3g')} | {_cell(r.get('mean_E_e_initial'), 1, '.3g')} | "
                     f"{_cell(r.get('center_error'), 1e3, '.2f')} |")
    return "\n".join(lines) + "\n"


def _seed_text(seeds: list[int]) -> str:
    return f"{seeds[0]}-{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 1 else \
        ", ".join(map(str, seeds))


def locations(out: Path, jobs: list[tuple[str, Path, int]]) -> dict[str, dict]:
    """{run directory name: its location.json} of the jobs' runs under ``out``."""
    names = [run_name(label, seed) for label, _, seed in jobs]
    return {n: json.loads((out / n / "location.json").read_text()) for n in names if (out / n / "location.json").is_file()}


def locations_markdown(where: dict[str, dict]) -> str:
    """One line: on which hosts the runs' bags and logs are (each run's location.json says where)."""
    hosts: dict[str, int] = {}
    for loc in where.values():
        hosts[loc["host"]] = hosts.get(loc["host"], 0) + 1
    return ("\nBags and logs: " + ", ".join(f"{n} run{'s' * (n > 1)} on {h}" for h, n in hosts.items()) +
            " (each run directory's location.json gives the host and path; `impedance_cell fetch` brings them).\n")


def sweep(scenario_name: str, seeds: list[int], out: Path, graph: bool = False, processes: int | None = None,
          record: str = "lean", scheduler: str | None = None, keys: str | None = None) -> Path:
    """Run the scenario for every seed (run_many); write sweep.json and sweep.md into ``out``; returns sweep.md.
    A seed that diverged counts with the trials it completed, and is named (``not_completed``)."""
    sc = scenarios.load(scenario_name)
    out.mkdir(parents=True, exist_ok=True)
    path = write_scenario(sc, out / "scenario.yaml")
    jobs = [(sc.name, path, s) for s in seeds]
    results = run_many(jobs, out, graph, processes, record=record, scheduler=scheduler, keys=keys)
    runs = [results[(sc.name, s)] for s in seeds]
    with_trials = [r for r in runs if r.get("trials")]
    if not with_trials:
        raise ConfigError("sweep", "no run completed: " + "; ".join(run_line(sc.name, s, r) for s, r in zip(seeds, runs)))
    rows = trial_statistics(with_trials)
    others = {s: outcome(r) for s, r in zip(seeds, runs) if not completed(r)}
    where = locations(out, jobs)
    (out / "sweep.json").write_text(json.dumps({"scenario": sc.name, "seeds": seeds, "graph": graph,
                                                "record": record, "scheduler": scheduler,
                                                "completed": [s for s, r in zip(seeds, runs) if completed(r)],
                                                "not_completed": others, "trials": rows, "locations": where},
                                               indent=1))
    md = out / "sweep.md"
    notes = "".join(f"\nSeed {s}: {what}; its trials up to there are counted.\n" for s, what in others.items())
    md.write_text(f"# Sweep of `{sc.name}`\n\n" + sweep_markdown(rows, seeds) + notes + locations_markdown(where))
    return md


def apply_variant(sc: scenarios.Scenario, variant: dict) -> scenarios.Scenario:
    """The scenario with a variant's {section: {key: value}} changes."""
    for section, changes in variant.items():
        sc = sc.replace(section, **changes)
    return sc


def ablate(scenario_name: str, seeds: list[int], out: Path, processes: int | None = None,
           variants: str = "ablations", record: str = "lean", scheduler: str | None = None,
           keys: str | None = None) -> Path:
    """The scenario in each variant of VARIANTS[variants] (ABLATIONS: each learned part switched off;
    DEVIATIONS: each deviation from the paper undone), over the seeds, in-process; writes ablation.json and
    ablation.md into ``out`` (a table per task phase: contact, crank); returns ablation.md."""
    if variants not in VARIANTS:
        raise ConfigError("--variants", f"one of {', '.join(VARIANTS)}, got {variants!r}")
    sc = scenarios.load(scenario_name)
    tasks = [k for k in ("contact", "crank") if any(p.kind == k for p in sc.phases)]
    if not tasks:
        raise ConfigError("--scenario", f"{sc.name} has no contact or crank phase")
    chosen = {label: v for label, v in VARIANTS[variants].items() if "crank" in tasks or label not in CRANK_ONLY}
    out.mkdir(parents=True, exist_ok=True)
    jobs = []
    for label, variant in chosen.items():
        path = write_scenario(apply_variant(sc, variant), out / f"{_slug(label)}.yaml")
        jobs += [(label, path, s) for s in seeds]
    results = run_many(jobs, out, False, processes, record=record, scheduler=scheduler, keys=keys)
    tables: dict[str, dict] = {}
    for task in tasks:
        table = tables[task] = {}
        for label in chosen:
            runs = [results[(label, s)] for s in seeds]
            trials = [[t for t in r.get("trials", []) if t["phase"] == task] for r in runs]
            # the first trial counts where the run completed it; the last only where it completed the task
            whole = [ts for r, ts in zip(runs, trials) if completed(r)]
            row = {"runs": len(whole), "not_completed": {s: outcome(r) for s, r in zip(seeds, runs) if not completed(r)}}
            for key, *_ in SUMMARY:
                for which, pick, pool in (("first", 0, trials), ("last", -1, whole)):
                    vals = [ts[pick].get(key) for ts in pool if ts and ts[pick].get(key) is not None]
                    row[f"{key}_{which}"] = dict(zip(("median", "min", "max"), _stats(vals))) if vals else None
            drifts = [d for d in (drift([t.get("rms_force_error") for t in ts]) for ts in whole
                                  if all(t.get("rms_force_error") is not None for t in ts)) if d is not None]
            row["drift"] = dict(zip(("median", "min", "max"), _stats(drifts))) if drifts else None
            table[label] = row
    data = {"scenario": sc.name, "variants": variants, "seeds": seeds, "changes": chosen, "tables": tables,
            "record": record, "scheduler": scheduler, "locations": locations(out, jobs)}
    (out / "ablation.json").write_text(json.dumps(data, indent=1))
    md = out / "ablation.md"
    md.write_text(f"# {variants.capitalize()} of `{sc.name}`\n\n" + ablation_markdown(data) +
                  locations_markdown(data["locations"]))
    return md


def _row_label(label: str, row: dict) -> str:
    """The variant's label, and what became of each seed that did not complete (its last trial: "-")."""
    others = row.get("not_completed") or {}
    return label + "".join(f", seed {s} {what}" for s, what in others.items())


def ablation_tables(directory: Path) -> tuple[str, str]:
    """(marker, markdown) of an ``ablate`` output directory's ablation.json."""
    data = json.loads((Path(directory) / "ablation.json").read_text())
    return ablation_marker(data), ablation_markdown(data)


def ablation_marker(data: dict) -> str:
    """The name of the part of a document an ablation's table goes in: <!-- BEGIN deviations-paper -->."""
    return f"{data['variants']}-{data['scenario']}"


def ablation_markdown(data: dict) -> str:
    """The tables of an ablation.json (one per task phase)."""
    what = {"ablations": "each learned part switched off in turn (its learning rates set to 0)",
            "deviations": "each deviation from the paper undone in turn, and each option switched on",
            "unprinted": "each number the paper does not print at a third and at three times its value, one at "
                         "a time"}[data["variants"]]
    lines = [f"`{data['scenario']}` with {what}, in-process; median [min, max] over seeds "
             f"{_seed_text(data['seeds'])}; the first and the last trial of each task "
             f"(`impedance_cell ablate --scenario {data['scenario']} --variants {data['variants']} --seeds "
             f"{_seed_text(data['seeds']).replace(', ', ',')}`)."]
    for task, table in data["tables"].items():
        heads = [f"{label}, {'trial 1' if w == 'first' else 'last trial'}" for _, label, _, _, shown in SUMMARY
                 for w in shown] + [DRIFT[0]]
        lines += ["", f"**{task}**", "", "| variant | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
        for label, row in table.items():
            cells = [_cell(row.get(f"{key}_{w}"), scale, spec) for key, _, scale, spec, shown in SUMMARY for w in shown]
            cells.append(_cell(row.get("drift"), *DRIFT[1:]))
            lines.append(f"| {_row_label(label, row)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
