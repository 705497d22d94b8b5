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
    """docs/method.md's "Another crank": the seeds without an estimate, the estimate errors and the trial-10
    radial force errors it quotes are those of docs/data/sweep-crank_varied, and the four without an estimate
    are the four whose steady push speed r^2 |F| / B_phi is under v0."""
    from impedance_learning.experiment import scenario as sc

    text = (support.REPO / "docs" / "method.md").read_text()
    part = text[text.index("- **Another crank**"):text.index("- **Crank: E_e a tenth")]
    part = " ".join(part.split())
    runs = {json.loads(p.read_text())["seed"]: json.loads(p.read_text())
            for p in (DATA / "sweep-crank_varied").glob("*/run.json")}
    assert sorted(runs) == list(range(1, 11))
    none = sorted(s for s, r in runs.items() if r["status"] == "no_estimate")
    assert none == [1, 2, 7, 8] and "Seeds 1, 2, 7, 8 make no estimate" in part
    v0 = sc.load("crank_varied").estimation.v0
    speed = {s: (c := sc.load("crank_varied", seed=s).true_crank).radius ** 2 * 5.0 * 2 ** 0.5 / c.damping
             for s in runs}
    slow, fast = sorted(speed[s] for s in none), sorted(v for s, v in speed.items() if s not in none)
    assert slow[-1] < v0 and f"{slow[0]:.2f}-{slow[-1]:.2f} m/s" in part
    assert f"{fast[0]:.2f}-{fast[-1]:.2f} m/s for the six" in part
    done = {s: r for s, r in runs.items() if s not in none}
    est = {s: max((t := [t for t in r["trials"] if t["phase"] == "crank_estimation"][-1])["center_error"],
                  t["radius_error"]) for s, r in done.items()}
    last = {s: [t for t in r["trials"] if t["phase"] == "crank"][-1]["rms_force_error"] for s, r in done.items()}
    assert "10.7 mm off on seed 4" in part and f"{est[4] * 1e3:.1f}" == "10.7"
    assert [s for s, e in est.items() if e >= 1e-3] == [4]
    within = sorted(e * 1e3 for s, e in est.items() if s != 4)
    assert f"({within[0]:.2f}-{within[-1]:.2f} mm)" in part
    others = sorted(v for s, v in last.items() if s != 4)
    assert f"{others[0]:.2f}-{others[-1]:.2f} N" in part and f"stays at {last[4]:.0f} N" in part
