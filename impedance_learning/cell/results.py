"""The results table: the paper's claims, each with what a run measured and the target, computed from run
directories alone (their run.json), so that the README, docs/method.md and the reproduction tests cannot
disagree. ``impedance_cell results RUN_DIR [--sweep SWEEP_DIR] [--update FILE]``.

Every force figure is the RMS over all steps in contact (run.json's ``rms_force_error``), except the
contact claim's, which leaves out the model switch and the lift-off as the paper's words for Fig. 10 do
(``rms_force_error_outside_switch_liftoff``), printed below the all-contact figure; the masked one is shown
beside them, labelled, not a target.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from impedance_learning.core.errors import ConfigError
from impedance_learning.core.metrics import drift


@dataclass(frozen=True)
class Claim:
    """One row: what the paper claims, how it is measured, the target and whether a run meets it."""

    key: str
    label: str
    target: str
    unit: str
    scale: float
    spec: str


CLAIMS = (
    Claim("free_trial2", "free motion: RMS tracking error, trial 2", "<= 2 mm and <= 1/5 of no learning", "mm",
          1e3, ".2f"),
    Claim("pcn_off_diagonal", "free motion: PCN off-diagonal / smaller diagonal, last trial", "< 10 %", "%", 100,
          ".0f"),
    Claim("pcn_off_diagonal_larger", "free motion: the same, over the larger diagonal", "(not a target)", "%", 100,
          ".0f"),
    Claim("vcn_off_diagonal", "free motion: VCN off-diagonal / smaller diagonal, last trial", "< 10 %", "%", 100,
          ".0f"),
    Claim("contact_force_first", "contact: force error over all contact, trial 1", "", "N", 1, ".2f"),
    Claim("contact_force_last", "contact: force error over all contact, trial 10", "(beside the next)", "N", 1,
          ".2f"),
    Claim("contact_force_claimed", "contact: force error over all contact but the model switch (+-5 mm) and "
          "the lift-off, onset included, trial 10", "<= 0.5 N (Fig. 10)", "N", 1, ".2f"),
    Claim("contact_switch_last", "contact: the same at the model switch (+-5 mm), trial 10", "(not a target)", "N",
          1, ".2f"),
    Claim("contact_liftoff_last", "contact: the same in the lift-off, trial 10", "(not a target)", "N", 1, ".2f"),
    Claim("contact_masked_last", "contact: the same, masked (onset, switch, force loop released left out), "
          "trial 10",
          "(not a target)", "N", 1, ".2f"),
    Claim("contact_E_e_ratio", "contact: mean E_e learned / with the EIN at its initial weights, trial 10",
          "<= 1/10", "", 1, ".3g"),
    Claim("contact_Minv22", "contact: M^-1 (2,2) over the largest other element, trial 10", "> 10 (Fig. 11)", "",
          1, ".0f"),
    Claim("crank_estimate", "crank: centre / radius error after 5 estimates", "< 1 mm", "mm", 1e3, ".2f"),
    Claim("crank_force_first", "crank: radial force error, trial 1", "", "N", 1, ".2f"),
    Claim("crank_force_last", "crank: radial force error, trial 10", "<= 0.5 N and <= 1/3 of trial 1", "N", 1,
          ".2f"),
    Claim("crank_drift", "crank: largest rise of the radial force error after trial 3 over the best trial "
          "before it", "<= 0.1 N (Fig. 17)", "N", 1, ".2f"),
    Claim("crank_E_e_ratio", "crank: mean E_e learned / with the EIN at its initial weights, trial 10", "<= 1/10",
          "", 1, ".3g"),
    Claim("crank_E_e_tangential", "crank: the tangential part of the learned mean E_e, trial 10",
          "(not a target)", "%", 100, ".0f"),
    Claim("crank_Minv22", "crank: M^-1 (2,2) over the largest other element, trial 10", "> 10 (Fig. 18)", "", 1,
          ".0f"),
)


def _trials(run: dict, phase: str) -> list[dict]:
    return [t for t in run["trials"] if t["phase"] == phase]


def _off_diagonal(imp, block: int, larger: bool = False) -> float:
    M = np.asarray(imp[4 * block:4 * block + 4]).reshape(2, 2)
    return max(abs(M[0, 1]), abs(M[1, 0])) / (max if larger else min)(M[0, 0], M[1, 1])


def _minv22(imp) -> float:
    """|M^-1 (2,2)| over the largest of the other three elements (Figs. 11, 18)."""
    m_inv = np.abs(np.asarray(imp[8:12]))
    return float(m_inv[3] / max(m_inv[0], m_inv[1], m_inv[2], 1e-12))


def measure(run: dict) -> dict[str, tuple[float | None, bool | None]]:
    """{claim key: (value, met)} of one run; a claim the run has no trials for is absent."""
    out: dict[str, tuple[float | None, bool | None]] = {}
    base = _trials(run, "before_learning")
    free = _trials(run, "free_motion")
    if len(free) >= 2:
        e2 = free[1]["rms_tracking_error"]
        limit = min(2e-3, base[0]["rms_tracking_error"] / 5) if base else 2e-3
        out["free_trial2"] = (e2, e2 <= limit)
        for key, block in (("pcn_off_diagonal", 0), ("vcn_off_diagonal", 1)):
            share = _off_diagonal(free[-1]["impedance"], block)
            out[key] = (share, share < 0.1)
        out["pcn_off_diagonal_larger"] = (_off_diagonal(free[-1]["impedance"], 0, larger=True), None)
    for phase, prefix in (("contact", "contact"), ("crank", "crank")):
        ts = _trials(run, phase)
        if not ts:
            continue
        first, last = ts[0], ts[-1]
        out[f"{prefix}_force_first"] = (first.get("rms_force_error"), None)
        f_last = last.get("rms_force_error")
        ok = None  # contact: beside the claim, not a target
        if phase == "crank":
            ok = f_last is not None and f_last <= 0.5
            if f_last is not None and first.get("rms_force_error"):
                ok = ok and f_last <= first["rms_force_error"] / 3
        out[f"{prefix}_force_last"] = (f_last, ok)
        if phase == "contact":
            claimed = last.get("rms_force_error_outside_switch_liftoff")
            out["contact_force_claimed"] = (claimed, None if claimed is None else claimed <= 0.5)
            out["contact_switch_last"] = (last.get("rms_force_error_switch"), None)
            out["contact_liftoff_last"] = (last.get("rms_force_error_liftoff"), None)
            out["contact_masked_last"] = (last.get("rms_force_error_masked"), None)
        ratio = _minv22(last["impedance"])
        out[f"{prefix}_Minv22"] = (ratio, bool(ratio > 10))
        if phase == "crank":
            errors = [t.get("rms_force_error") for t in ts]
            if None not in errors and (d := drift(errors)) is not None:
                out["crank_drift"] = (d, d <= 0.1)
        if last.get("mean_E_e") is not None and last.get("mean_E_e_initial"):
            r = last["mean_E_e"] / last["mean_E_e_initial"]
            out[f"{prefix}_E_e_ratio"] = (r, r <= 0.1)
        if phase == "crank" and last.get("mean_E_e") and last.get("mean_E_e_tangential") is not None:
            out["crank_E_e_tangential"] = (last["mean_E_e_tangential"] / last["mean_E_e"], None)
    est = _trials(run, "crank_estimation")[:5]
    if est:
        worst = max(est[-1]["center_error"], est[-1]["radius_error"])
        out["crank_estimate"] = (worst, worst < 1e-3)
    return out


def _fmt(claim: Claim, value: float | None) -> str:
    if value is None:
        return "-"
    return f"{claim.scale * value:{claim.spec}}" + (f" {claim.unit}" if claim.unit and claim.unit != "%" else
                                                    (" %" if claim.unit == "%" else ""))


def _met(met: bool | None) -> str:
    return "" if met is None else ("met" if met else "**not met**")


def table(run: dict, sweep_runs: list[dict] | None = None, seeds: str = "") -> str:
    """The markdown table of one scenario: seed 1 (``run``), and over the sweep's runs the median [min, max]
    and how many meet the target."""
    mine = measure(run)
    sweep_values = [measure(r) for r in sweep_runs or []]
    head = "| claim | seed %s | target | |" % run.get("seed")
    sep = "|---|---|---|---|"
    if sweep_runs:
        head = f"| claim | seed {run.get('seed')} | seeds {seeds}: median [min, max] | met in | target | |"
        sep = "|---|---|---|---|---|---|"
    lines = [head, sep]
    for c in CLAIMS:
        if c.key not in mine:
            continue
        value, met = mine[c.key]
        row = f"| {c.label} | {_fmt(c, value)} |"
        if sweep_runs:
            vals = [v[c.key] for v in sweep_values if c.key in v and v[c.key][0] is not None]
            if vals:
                xs = sorted(x for x, _ in vals)
                median = float(np.median(xs))
                row += f" {_fmt(c, median)} [{_fmt(c, xs[0])}, {_fmt(c, xs[-1])}] |"
                known = [m for _, m in vals if m is not None]
                row += f" {sum(known)}/{len(known)} |" if known else " |"
            else:
                row += " - | |"
        row += f" {c.target} | {_met(met)} |"
        lines.append(row)
    return "\n".join(lines) + "\n"


def load_run(directory: Path) -> dict:
    path = Path(directory) / "run.json"
    if not path.is_file():
        raise ConfigError("results", f"{directory}: no run.json")
    return json.loads(path.read_text())


def load_sweep(directory: Path) -> tuple[list[dict], str, str]:
    """The run.json of every completed run of a sweep directory (cell/sweep.py), its seeds as text, and a
    line per seed that did not complete (diverged at step N, failed): those are not counted."""
    from .sweep import completed, outcome

    info = json.loads((Path(directory) / "sweep.json").read_text())
    runs = [json.loads(p.read_text()) for p in sorted(Path(directory).glob("*/run.json"))]
    seeds = info["seeds"]
    text = f"{seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    notes = "".join(f"\nSeed {r.get('seed')}: {outcome(r)}, not counted.\n" for r in runs if not completed(r))
    return [r for r in runs if completed(r)], text, notes


def results_markdown(runs: list[Path], sweeps: list[Path | None]) -> str:
    """One section per run directory: its scenario's table (with the sweep's columns where given)."""
    parts = []
    for run_dir, sweep_dir in zip(runs, sweeps + [None] * (len(runs) - len(sweeps))):
        run = load_run(run_dir)
        sweep_runs, seeds, notes = load_sweep(sweep_dir) if sweep_dir else (None, "", "")
        parts.append(f"`{run['scenario']}` ({run.get('mode', 'in-process')}, schedule "
                     f"{'/'.join(str(run['schedule'][k]) for k in ('batch', 'delay', 'env_batch', 'env_delay'))}):"
                     f"\n\n" + table(run, sweep_runs, seeds) + notes)
    return "\n".join(parts)


REGION_COLUMNS = (("rms_force_error", "force error, all contact [N]", ".2f"),
                  ("rms_force_error_outside_switch_liftoff", "but switch, lift-off [N]", ".2f"),
                  ("rms_force_error_onset", "onset [N]", ".2f"), ("rms_force_error_switch", "switch [N]", ".2f"),
                  ("rms_force_error_liftoff", "lift-off [N]", ".2f"), ("rms_force_error_masked", "the rest [N]", ".2f"),
                  ("mean_E_e", "mean E_e [N^2]", ".3g"), ("mean_E_e_onset", "onset", ".3g"),
                  ("mean_E_e_switch", "switch", ".3g"), ("mean_E_e_liftoff", "lift-off", ".3g"),
                  ("mean_E_e_masked", "the rest", ".3g"), ("mean_E_e_tangential", "tangential part", ".3g"),
                  ("mean_E_e_initial", "E_e, initial EIN [N^2]", ".3g"), ("contact_time", "contact [s]", ".2f"))


def regions_markdown(run: dict) -> str:
    """Per contact and crank trial of one run: the force error and the mean E_e over all contact and in each
    region (the 0.1 s after each onset, +-5 mm about the model switch, the lift-off, the rest)."""
    lines = [f"`{run['scenario']}`, seed {run.get('seed')}:", "",
             "| phase | trial | " + " | ".join(label for _, label, _ in REGION_COLUMNS) + " |",
             "|---|---|" + "---|" * len(REGION_COLUMNS)]
    for t in run["trials"]:
        if t["phase"] not in ("contact", "crank"):
            continue
        cells = ["-" if t.get(k) is None else f"{t[k]:{spec}}" for k, _, spec in REGION_COLUMNS]
        lines.append(f"| {t['phase']} | {t['trial']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def update_regions(path: Path, runs: list[Path]) -> None:
    """Where ``path`` has a <!-- BEGIN regions-<scenario> --> part, the regions table of that run."""
    for run_dir in runs:
        run = load_run(run_dir)
        if f"<!-- BEGIN regions-{run['scenario']} -->" in Path(path).read_text():
            update(path, regions_markdown(run), f"regions-{run['scenario']}")


def update(path: Path, text: str, name: str = "results") -> None:
    """Replace the part of ``path`` between <!-- BEGIN name --> and <!-- END name --> by ``text``."""
    source = Path(path).read_text()
    pattern = re.compile(rf"(<!-- BEGIN {name} -->\n).*?(<!-- END {name} -->)", re.S)
    if not pattern.search(source):
        raise ConfigError("results", f"{path} has no <!-- BEGIN {name} --> ... <!-- END {name} --> part")
    Path(path).write_text(pattern.sub(lambda m: m.group(1) + text + m.group(2), source))
