"""The figure tables of README.md and docs/method.md, held against the runs that made them and against
fresh runs.

scripts/results.sh makes every table from fresh runs and keeps what the tables are computed from in
docs/data/: the sweeps' run.json (`paper`, `varied_start` and `crank_grasp`, seeds 1-10) and sweep.json, the ablations'
ablation.json (the statistics of their runs). Here: each table is what `impedance_cell results` computes
from those files; the sweeps' seed-1 runs are the fresh seed-1 runs of this test run (at the tables'
printed digits: the same on every CPU, where the last bits of a long run may not be); seed 1 lies within
each sweep's range; the deviations tables' "as built" rows are the sweep's seeds 1-3.
"""

from __future__ import annotations

import json
import re

import pytest

import support
from impedance_learning.cell import results, sweep

DATA = support.REPO / "docs" / "data"
SCENARIOS = ("paper", "varied_start", "crank_grasp")  # the sweeps of the results table
FRESH = ("paper", "varied_start")  # the suite's fresh runs (conftest.py paper_and_varied_start)
ABLATIONS = ("ablations-contact", "ablations-crank", "deviations-paper", "deviations-varied_start",
             "unprinted-paper")


def block(path, name: str) -> str:
    """The part of a document between <!-- BEGIN name --> and <!-- END name -->."""
    match = re.search(rf"<!-- BEGIN {name} -->\n(.*?)<!-- END {name} -->", path.read_text(), re.S)
    assert match, f"{path.name} has no {name} part"
    return match.group(1)


def seed_1(scenario: str) -> dict:
    return results.load_run(DATA / f"sweep-{scenario}" / f"{scenario}-seed1")


@pytest.mark.parametrize("document", ["README.md", "docs/method.md"])
def test_the_results_table_is_what_results_computes_from_the_committed_sweeps(document):
    """The results table (seed 1, the sweep's median [min, max], met in) of README.md and of
    docs/method.md is `impedance_cell results` of docs/data's sweeps, to the character."""
    text = results.results_markdown([DATA / f"sweep-{s}" / f"{s}-seed1" for s in SCENARIOS],
                                    [DATA / f"sweep-{s}" for s in SCENARIOS])
    assert block(support.REPO / document, "results") == text


@pytest.mark.parametrize("name", ABLATIONS)
def test_each_ablation_table_is_what_its_ablation_json_holds(name):
    """The ablations and deviations tables of docs/method.md are the markdown of docs/data's ablation.json."""
    marker, table = sweep.ablation_tables(DATA / name)
    assert marker == name and block(support.REPO / "docs" / "method.md", name) == table


def test_the_regions_table_is_the_committed_seed_1_run():
    """docs/method.md's regions table is the regions of the `paper` sweep's seed-1 run."""
    assert block(support.REPO / "docs" / "method.md", "regions-paper") == results.regions_markdown(seed_1("paper"))


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_seed_1_lies_within_the_sweeps_range(scenario):
    """For every claim, the seed-1 figure lies within the sweep's min and max (the sweep has seed 1), and
    the sweep has every seed it names, completed."""
    runs, _, notes = results.load_sweep(DATA / f"sweep-{scenario}")
    assert sorted(r["seed"] for r in runs) == list(range(1, 11)) and notes == ""
    mine = results.measure(seed_1(scenario))
    for key, (value, _) in mine.items():
        values = [results.measure(r)[key][0] for r in runs]
        if value is not None:
            assert min(values) <= value <= max(values), (scenario, key)


@pytest.mark.parametrize("scenario", FRESH)
def test_the_committed_seed_1_run_is_the_fresh_one(paper_and_varied_start, scenario):
    """Every claim of the sweep's seed-1 run, as the tables print it, equals the fresh seed-1 run's (the
    run of this test run), and both ran every trial of the scenario."""
    fresh, committed = paper_and_varied_start[scenario], seed_1(scenario)
    assert [(t["phase"], t["trial"]) for t in fresh["trials"]] == [(t["phase"], t["trial"]) for t in committed["trials"]]
    got, want = results.measure(fresh), results.measure(committed)
    assert set(got) == set(want)
    for claim in results.CLAIMS:
        if claim.key in want:
            assert results._fmt(claim, got[claim.key][0]) == results._fmt(claim, want[claim.key][0]), claim.label
    difference = support.max_difference([_numbers(t) for t in fresh["trials"]],
                                        [_numbers(t) for t in committed["trials"]])
    print(f"{scenario}: the fresh seed-1 run and docs/data's differ by at most {difference:.3g} in any figure "
          f"(BLAS kernels: fresh {fresh['versions'].get('blas_core')}, committed "
          f"{committed['versions'].get('blas_core')})")


def _numbers(trial: dict) -> dict:
    """A trial's figures (its floats; the texts and counts compared by the claims)."""
    return {k: v for k, v in trial.items() if isinstance(v, float)}


@pytest.mark.parametrize("scenario", ("paper", "varied_start"))  # (the deviations tables' scenarios)
def test_the_deviations_tables_as_built_row_is_the_sweeps_seeds_1_to_3(scenario):
    """The "as built (defaults)" row of a deviations table (seeds 1-3) holds the statistics of the
    sweep's seeds 1-3 runs of the same scenario: two sets of runs made apart, the same figures."""
    ablation = json.loads((DATA / f"deviations-{scenario}" / "ablation.json").read_text())
    assert ablation["seeds"] == [1, 2, 3]
    runs = [r for r in results.load_sweep(DATA / f"sweep-{scenario}")[0] if r["seed"] in (1, 2, 3)]
    for task, table in ablation["tables"].items():
        row = table["as built (defaults)"]
        for key, *_ in sweep.SUMMARY:
            for which, pick in (("first", 0), ("last", -1)):
                vals = [ts[pick][key] for ts in ([t for t in r["trials"] if t["phase"] == task] for r in runs)
                        if ts and ts[pick].get(key) is not None]
                want = dict(zip(("median", "min", "max"), sweep._stats(vals))) if vals else None
                assert row[f"{key}_{which}"] == want, (task, key, which)


def test_the_another_crank_paragraph_is_the_committed_crank_varied_sweep():
    """docs/method.md's "Another crank": every seed of docs/data/sweep-crank_varied makes its estimates (every
    push speed r^2 |F| / B_phi above v0), and the estimate errors, the geometry after the refit and the crank
    claims it quotes are that sweep's."""
    from impedance_learning.core.metrics import drift
    from impedance_learning.experiment import scenario as sc

    text = (support.REPO / "docs" / "method.md").read_text()
    part = text[text.index("- **Another crank**"):text.index("- **Crank: E_e a tenth")]
    part = " ".join(part.split())
    runs = {json.loads(p.read_text())["seed"]: json.loads(p.read_text())
            for p in (DATA / "sweep-crank_varied").glob("*/run.json")}
    assert sorted(runs) == list(range(1, 11)) and all(r["status"] == "completed" for r in runs.values())
    v0 = sc.load("crank_varied").estimation.v0
    speed = sorted((c := sc.load("crank_varied", seed=s).true_crank).radius ** 2 * 5.0 * 2 ** 0.5 / c.damping
                   for s in runs)
    assert speed[0] > v0 and f"{speed[0]:.2f}-{speed[-1]:.2f} m/s, above v0 = {v0:.2f} m/s" in part
    trials = {s: [t for t in r["trials"] if t["phase"] == "crank"] for s, r in runs.items()}
    est = {s: max((t := [t for t in r["trials"] if t["phase"] == "crank_estimation"][-1])["center_error"],
                  t["radius_error"]) * 1e3 for s, r in runs.items()}
    within = sorted(e for e in est.values() if e < 1.0)
    assert len(within) == 8 and f"within 1 mm on eight seeds ({within[0]:.2f}-{within[-1]:.2f} mm" in part
    assert f"{est[6]:.2f} mm off on seed 6 and {est[4]:.2f} mm off on seed 4" in part
    assert f"first crank trial is {trials[4][0]['rms_force_error']:.1f} N" in part
    refit = {s: max(ts[1]["center_error"], ts[1]["radius_error"]) * 1e3 for s, ts in trials.items()}
    assert f"within {refit[4]:.3f} mm after trial 1 (seed 4; the others within " \
           f"{max(v for s, v in refit.items() if s != 4):.3f} mm)" in part
    last = sorted(ts[-1]["rms_force_error"] for ts in trials.values())
    assert f"trial 10 is {last[0]:.2f}-{last[-1]:.2f} N" in part and last[-1] <= 0.5
    assert all(ts[-1]["rms_force_error"] <= ts[0]["rms_force_error"] / 3 for ts in trials.values())
    rise = max(drift([t["rms_force_error"] for t in ts]) for ts in trials.values())
    assert rise <= 0.1 and f"(the largest rise {rise:.4f} N" in part
