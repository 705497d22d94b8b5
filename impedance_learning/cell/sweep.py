"""Many runs side by side: ``impedance_cell sweep`` (one scenario over seeds) and ``impedance_cell ablate``
(the scenario with each learned part switched off in turn, over seeds).

Every run is ``impedance_cell run`` in a process of its own (in-process by default; ``--graph``: on the node
graph, each run in a domain of its own), as many at a time as there are CPUs; each writes its run directory
under the output directory, and the tables are computed from their run.json files alone.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import yaml

from impedance_learning.core.errors import ConfigError
from impedance_learning.experiment import scenario as scenarios

# The variants of an ablation: what each switches off, as learning rates set to zero (docs/method.md).
ABLATIONS = {
    "everything learning": {},
    "FCN frozen at its initial weights": {"eta_f_max": 0.0, "eta_f_max_crank": 0.0},
    "EIN frozen at its initial weights": {"eta_e": 0.0, "eta_e_crank": 0.0},
    "no trajectory modification (eqs. 31-32)": {"eta_d_max": 0.0, "eta_d_max_crank": 0.0},
    "PCN/VCN at their initial weights": {"eta_p": 0.0, "eta_v": 0.0},
}
# The metrics of the ablation table, per task phase: (run.json key, label, unit scale, format)
SUMMARY = (("rms_force_error", "force error, all contact [N]", 1.0, ".2f"),
           ("mean_E_e", "mean E_e [N^2]", 1.0, ".3g"),
           ("mean_E_e_initial", "mean E_e, EIN at its initial weights [N^2]", 1.0, ".3g"),
           ("rms_tracking_error", "tracking error [mm]", 1e3, ".2f"))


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


def run_many(jobs: list[tuple[str, Path, int]], out: Path, graph: bool = False, processes: int | None = None,
             progress=print) -> dict[tuple[str, int], dict]:
    """Run each (label, scenario file, seed) with ``impedance_cell run``, ``processes`` at a time (default:
    the CPUs); {(label, seed): run.json} of those that wrote one."""
    processes = processes or len(os.sched_getaffinity(0))
    env = dict(os.environ)
    if graph:
        env.pop("ROS_DOMAIN_ID", None)  # each run picks a free domain of its own (cell/supervisor.py)

    def one(job):
        label, scenario, seed = job
        run_dir = out / f"{_slug(label)}-seed{seed}"
        argv = [sys.executable, "-m", "impedance_learning.cell.cli", "run", "--scenario", str(scenario),
                "--seed", str(seed), "--out", str(run_dir), "--quiet", "--no-record"]
        proc = subprocess.run(argv + ([] if graph else ["--in-process"]), capture_output=True, text=True, env=env)
        path = run_dir / "run.json"
        result = json.loads(path.read_text()) if path.is_file() else None
        progress(f"{label}, seed {seed}: " + ("done" if proc.returncode == 0 else
                                             f"exit {proc.returncode} {proc.stderr.strip()[-300:]}"))
        return (label, seed), result

    with ThreadPoolExecutor(max_workers=processes) as pool:
        return {key: r for key, r in pool.map(one, jobs) if r is not None}


def _slug(label: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in label).strip("_").lower()[:40]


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


def sweep(scenario_name: str, seeds: list[int], out: Path, graph: bool = False, processes: int | None = None,
          progress=print) -> Path:
    """Run the scenario for every seed; write sweep.json and sweep.md into ``out``; returns sweep.md."""
    sc = scenarios.load(scenario_name)
    out.mkdir(parents=True, exist_ok=True)
    path = write_scenario(sc, out / "scenario.yaml")
    results = run_many([(sc.name, path, s) for s in seeds], out, graph, processes, progress)
    runs = [results[(sc.name, s)] for s in seeds if (sc.name, s) in results]
    if not runs:
        raise ConfigError("sweep", "no run completed")
    rows = trial_statistics(runs)
    (out / "sweep.json").write_text(json.dumps({"scenario": sc.name, "seeds": seeds, "graph": graph,
                                                "completed": [r["seed"] for r in runs], "trials": rows}, indent=1))
    md = out / "sweep.md"
    md.write_text(f"# Sweep of `{sc.name}`\n\n" + sweep_markdown(rows, [r["seed"] for r in runs]))
    return md


def ablate(scenario_name: str, seeds: list[int], out: Path, processes: int | None = None, progress=print) -> Path:
    """The scenario with each learned part switched off (ABLATIONS), over the seeds, in-process; writes
    ablation.json and ablation.md into ``out``; returns ablation.md."""
    sc = scenarios.load(scenario_name)
    task = "crank" if any(p.kind == "crank" for p in sc.phases) else "contact"
    out.mkdir(parents=True, exist_ok=True)
    jobs = []
    for label, rates in ABLATIONS.items():
        path = write_scenario(sc.replace("rates", **rates) if rates else sc, out / f"{_slug(label)}.yaml")
        jobs += [(label, path, s) for s in seeds]
    results = run_many(jobs, out, False, processes, progress)
    table = {}
    for label in ABLATIONS:
        runs = [results[(label, s)] for s in seeds if (label, s) in results]
        trials = [[t for t in r["trials"] if t["phase"] == task] for r in runs]
        row = {"runs": len(runs)}
        for key, *_ in SUMMARY:
            for which, pick in (("first", 0), ("last", -1)):
                vals = [ts[pick].get(key) for ts in trials if ts and ts[pick].get(key) is not None]
                row[f"{key}_{which}"] = dict(zip(("median", "min", "max"), _stats(vals))) if vals else None
        table[label] = row
    (out / "ablation.json").write_text(json.dumps({"scenario": sc.name, "task": task, "seeds": seeds,
                                                   "variants": ABLATIONS, "table": table}, indent=1))
    lines = [f"# Ablation of `{sc.name}` ({task} trials)", "",
             f"Each learned part switched off in turn (its learning rates set to 0), in-process; median [min, max] "
             f"over seeds {_seed_text(seeds)}; first and last {task} trial.", "",
             "| variant | " + " | ".join(f"{label}, first | last" for _, label, _, _ in SUMMARY) + " |",
             "|---|" + "---|---|" * len(SUMMARY)]
    for label, row in table.items():
        cells = []
        for key, _, scale, spec in SUMMARY:
            cells += [_cell(row[f"{key}_first"], scale, spec), _cell(row[f"{key}_last"], scale, spec)]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    md = out / "ablation.md"
    md.write_text("\n".join(lines) + "\n")
    return md
