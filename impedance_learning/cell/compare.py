"""``impedance_cell compare BASE OTHER``: two runs of one scenario side by side, trial by trial.

For each phase: each trial metric of both runs (the trials paired by phase and number) and, per metric,
the worst relative difference |other / base - 1| over the phase's trials; beside them, where a run.json
has the simulator's counters per phase (``sim_by_phase``, the node graph), its held commands and deadline
misses as shares of the phase's steps. What a real-time run is held to against the lockstep run on the
same schedule (docs/performance.md, "Real time that holds the paper").
"""

from __future__ import annotations

import json
from pathlib import Path

from impedance_learning.core.errors import ConfigError

# the metrics compared, in the order printed (those a trial has)
METRICS = ("rms_tracking_error", "max_tracking_error", "rms_force_error", "peak_force")


def load_run(directory: str | Path) -> dict:
    """A run directory's run.json (ConfigError naming it if there is none or it is not a run's)."""
    path = Path(directory) / "run.json"
    try:
        run = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError("run", f"{path}: not a run's run.json ({exc.__class__.__name__})") from None
    if not isinstance(run, dict) or not isinstance(run.get("trials"), list):
        raise ConfigError("run", f"{path}: no trials")
    return run


def paired(base: dict, other: dict):
    """(base trial, other trial) for each trial of ``other`` that ``base`` has too (same phase and number)."""
    by = {(t["phase"], t["trial"]): t for t in base["trials"]}
    for t in other["trials"]:
        b = by.get((t["phase"], t["trial"]))
        if b is not None:
            yield b, t


def worst(base: dict, other: dict) -> dict[str, dict[str, float]]:
    """{phase: {metric: max |other / base - 1|}} over the trials both runs have (paired by phase and
    number; a metric that is zero or missing in the base is left out)."""
    out: dict[str, dict[str, float]] = {}
    for b, t in paired(base, other):
        for m in METRICS:
            x, y = b.get(m), t.get(m)
            if isinstance(x, (int, float)) and isinstance(y, (int, float)) and x:
                row = out.setdefault(t["phase"], {})
                row[m] = max(row.get(m, 0.0), abs(y / x - 1.0))
    return out


def held_shares(run: dict) -> dict[str, tuple[float, float]]:
    """{phase: (held commands, deadline misses) as shares of its steps} from ``sim_by_phase``."""
    return {p: (c["held_commands"] / c["steps"], c["deadline_misses"] / c["steps"])
            for p, c in (run.get("sim_by_phase") or {}).items() if c.get("steps")}


def lines(base_dir, other_dir) -> list[str]:
    """The comparison as text lines."""
    base, other = load_run(base_dir), load_run(other_dir)
    names = [f"{base.get('mode', '?')} {base_dir}", f"{other.get('mode', '?')} {other_dir}"]
    out = [f"base: {names[0]} (schedule {base.get('schedule')})", f"other: {names[1]} (schedule {other.get('schedule')})"]
    out.append(f"{'phase':<18} {'trial':>5}  " + "  ".join(f"{m + ' (base, other)':>34}" for m in METRICS))
    for b, t in paired(base, other):
        out.append(f"{t['phase']:<18} {t['trial']:>5}  " + "  ".join(
            f"{_fmt(b.get(m)):>16} {_fmt(t.get(m)):>17}" for m in METRICS))
    held = [held_shares(base), held_shares(other)]
    for phase, row in worst(base, other).items():
        shares = "; ".join(f"{label} {h[phase][0]:.2%} held, {h[phase][1]:.3%} missed"
                           for label, h in zip(("base", "other"), held) if phase in h)
        out.append(f"{phase}: worst |other/base - 1|: " + ", ".join(f"{m} {v:.1%}" for m, v in row.items())
                   + (f" ({shares})" if shares else ""))
    return out


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, (int, float)) else "-"
