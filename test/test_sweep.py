"""cell/sweep.py and cell/results.py: many runs side by side (seeds, ablations) and the results table, on
scenarios small enough for CI; each asserts the direction of an effect, with fixed seeds."""

import json

import pytest

import support

from impedance_learning.cell import results, sweep
from impedance_learning.core.errors import ConfigError

# smoke-sized: a 4 s circle, two free-motion trials, four contact trials
SMALL_CONTACT = """name: small_contact
seed: 1
circle: {period: 4.0}
phases:
  - {kind: free_motion, trials: 2, min_trials: 2}
  - {kind: contact, trials: 4}
"""
SMALL_VARIED = SMALL_CONTACT.replace("name: small_contact", "name: small_varied") + \
    "surface: {y_surface: -0.075}\nvaried_start: {start_angle: 0.3, posture: 0.3, surface_height: 0.02}\n"


cli = support.cli


@pytest.mark.parametrize("text, seeds", [("1-4", [1, 2, 3, 4]), ("1,3,5", [1, 3, 5]), ("7", [7]),
                                         ("1-2,5", [1, 2, 5])])
def test_seeds_are_parsed_as_ranges_and_lists(text, seeds):
    assert sweep.parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["", "a-b", "-1", "3-x"])
def test_bad_seeds_are_refused_naming_the_option(text):
    with pytest.raises(ConfigError, match="--seeds"):
        sweep.parse_seeds(text)


def test_trial_statistics_are_the_median_min_and_max_over_runs():
    """Per (phase, trial), every numeric metric's median, min and max over the runs; None and text skipped."""
    runs = [{"trials": [{"phase": "contact", "trial": 1, "rms_force_error": v, "note": "x", "peak": None}]}
            for v in (3.0, 1.0, 2.0, 10.0)]
    (row,) = sweep.trial_statistics(runs)
    assert row["runs"] == 4 and row["rms_force_error"] == {"median": 2.5, "min": 1.0, "max": 10.0}
    assert "note" not in row and "peak" not in row


@pytest.fixture(scope="module")
def ablation(tmp_path_factory):
    out = tmp_path_factory.mktemp("ablation")
    scenario = out / "small_contact.yaml"
    scenario.write_text(SMALL_CONTACT)
    doc = out / "doc.md"
    doc.write_text("a\n<!-- BEGIN ablations-small_contact -->\n<!-- END ablations-small_contact -->\nb\n")
    proc = cli("ablate", "--scenario", scenario, "--seeds", "1", "--out", out / "runs", "--update", doc)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((out / "runs" / "ablation.json").read_text())["tables"]["contact"], proc.stdout, doc


def _last(table, variant, key):
    return table[variant][f"{key}_last"]["median"]


def _first(table, variant, key):
    return table[variant][f"{key}_first"]["median"]


def test_ablation_runs_every_variant_and_prints_the_table(ablation):
    """ablate runs every variant that acts on a contact scenario and prints one row each: completed, or marked
    with what became of it (a marginally stable variant may diverge on another CPU; its row stays)."""
    table, stdout, _ = ablation
    assert set(table) == set(sweep.ABLATIONS) - set(sweep.CRANK_ONLY) and len(table) == 5
    for label, row in table.items():
        assert row["runs"] + len(row["not_completed"]) == 1, (label, row)
        assert f"| {sweep._row_label(label, row)} |" in stdout, label


def test_ablate_writes_its_tables_into_the_documents_it_is_given(ablation):
    """--update FILE: the tables between <!-- BEGIN ablations-small_contact --> and its END, the rest kept."""
    _, stdout, doc = ablation
    text = doc.read_text()
    body = text.split("<!-- BEGIN ablations-small_contact -->\n", 1)[1].split("<!-- END ablations-small_contact -->")[0]
    assert text.startswith("a\n") and text.endswith("-->\nb\n")
    assert body.strip() and body in stdout
    assert all(f"| {label} |" in body for label in set(sweep.ABLATIONS) - set(sweep.CRANK_ONLY))


def test_learning_the_fcn_lowers_the_force_error(ablation):
    """With the FCN frozen at its initial weights the last contact trial's force error (over all contact) is
    higher than with everything learning."""
    table, _, _ = ablation
    assert _last(table, "FCN frozen at its initial weights", "rms_force_error") > \
        _last(table, "everything learning", "rms_force_error")


def test_learning_the_ein_lowers_the_identification_error(ablation):
    """With the EIN frozen at its initial weights the last contact trial's E_e is higher (twice, at least)
    than with the EIN learning."""
    table, _, _ = ablation
    frozen = _last(table, "EIN frozen at its initial weights", "mean_E_e")
    assert frozen > 2 * _last(table, "everything learning", "mean_E_e")


def test_learning_pcn_and_vcn_lowers_the_tracking_error(ablation):
    """With PCN and VCN at their initial weights the arm tracks far worse (5x) than with them learned, in the
    first contact trial (223 mm against 4.5 mm here). (Its later trials are chaotic: with another CPU's BLAS
    kernels they differ by tens of percent, and on an AVX-512 Xeon the run diverged in trial 3.)"""
    table, _, _ = ablation
    assert _first(table, "PCN/VCN at their initial weights", "rms_tracking_error") > \
        5 * _first(table, "everything learning", "rms_tracking_error")


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    scenario = out / "small_varied.yaml"
    scenario.write_text(SMALL_VARIED)
    proc = cli("sweep", "--scenario", scenario, "--seeds", "1-2", "--out", out / "runs")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out / "runs", json.loads((out / "runs" / "sweep.json").read_text())


def test_a_sweep_runs_every_seed_and_tabulates_them(small_sweep):
    """Both seeds complete; every row's statistics are ordered (min <= median <= max); sweep.md is written."""
    out, data = small_sweep
    assert sorted(data["completed"]) == [1, 2]
    for row in data["trials"]:
        for key, stat in row.items():
            if isinstance(stat, dict):
                assert stat["min"] <= stat["median"] <= stat["max"], (row["phase"], key)
    assert "| contact | 4 |" in (out / "sweep.md").read_text()


def test_varied_starts_differ_by_seed_and_contact_learning_still_lowers_the_errors(small_sweep):
    """Smoke-sized varied_start: the two seeds draw other starts; in each, the force error over all contact
    falls from the first contact trial to the last and the EIN learns (E_e at most a tenth of the initial
    EIN's in the last trial)."""
    out, _ = small_sweep
    runs = [json.loads(p.read_text()) for p in sorted(out.glob("*/run.json"))]
    contact = [[t for t in r["trials"] if t["phase"] == "contact"] for r in runs]
    assert contact[0][0]["start_angle_offset"] != contact[1][0]["start_angle_offset"]
    for c in contact:
        assert c[-1]["rms_force_error"] < c[0]["rms_force_error"]
        assert c[-1]["mean_E_e"] <= 0.1 * c[-1]["mean_E_e_initial"]


def test_the_results_table_is_written_from_run_directories(small_sweep, tmp_path):
    """impedance_cell results RUN --sweep SWEEP --update FILE: the table (a row per claim the run has, seed
    1's figure, the sweep's median [min, max]) between the markers of FILE, the run's regions table
    between its own, and nothing else changed."""
    out, _ = small_sweep
    run_dir = next(p.parent for p in sorted(out.glob("*seed1/run.json")))
    doc = tmp_path / "doc.md"
    doc.write_text("before\n<!-- BEGIN results -->\nold\n<!-- END results -->\nafter\n"
                   "<!-- BEGIN regions-small_varied -->\n<!-- END regions-small_varied -->\n")
    proc = cli("results", run_dir, "--sweep", out, "--update", doc)
    assert proc.returncode == 0, proc.stderr
    text = doc.read_text()
    assert text.startswith("before\n<!-- BEGIN results -->\n`small_varied`")
    assert "<!-- END results -->\nafter\n" in text
    regions = text.split("<!-- BEGIN regions-small_varied -->\n")[1]
    assert all(f"| contact | {k} |" in regions for k in (1, 2, 3, 4))
    run = results.load_run(run_dir)
    value, _ = results.measure(run)["contact_force_last"]
    claim = next(c for c in results.CLAIMS if c.key == "contact_force_last")
    row = next(line for line in text.splitlines() if line.startswith(f"| {claim.label} |"))
    assert row.split("|")[2].strip() == results._fmt(claim, value) and "seeds 1-2" in text


# a surface a million times stiffer than the paper's: the explicit integration blows up at the first contact,
# on any CPU
DIVERGES = """name: diverges
seed: 1
circle: {period: 2.0}
surface: {K_lin: 1000000000000.0, B_lin: 1000000000.0}
phases:
  - {kind: free_motion, trials: 1, min_trials: 1}
  - {kind: contact, trials: 2}
"""


@pytest.fixture(scope="module")
def diverged(tmp_path_factory):
    """A run, an ablation and a sweep of a scenario that diverges in its first contact trial."""
    out = tmp_path_factory.mktemp("diverged")
    scenario = out / "diverges.yaml"
    scenario.write_text(DIVERGES)
    run = cli("run", "--in-process", "--scenario", scenario, "--no-record", "--quiet", "--out", out / "run")
    ablate = cli("ablate", "--scenario", scenario, "--seeds", "1", "--variants", "ablations", "--out", out / "ablate")
    swept = cli("sweep", "--scenario", scenario, "--seeds", "1-2", "--out", out / "sweep")
    return out, run, ablate, swept


def test_a_diverged_run_writes_where_it_stopped_and_exits_1(diverged):
    """run.json says diverged, at which step, in which phase, with the trials done up to there."""
    out, run, _, _ = diverged
    assert run.returncode == 1 and "diverged: step " in run.stderr, run.stderr[-2000:]
    data = json.loads((out / "run" / "run.json").read_text())
    assert data["status"] == "diverged" and data["where"]["phase"] == "contact"
    assert [t["phase"] for t in data["trials"]] == ["before_learning", "free_motion"]
    assert data["where"]["trials_done"] == 1 and 2000 < data["where"]["step"] == round(data["where"]["sim_time_s"] * 1000)
    assert f"step {data['where']['step']}:" in data["error"]


def test_a_diverged_variant_is_a_row_that_says_so(diverged):
    """Every variant diverges: each still has its row, "diverged at step N", and no figure of a trial it
    did not complete; the ablation exits 0."""
    out, _, ablate, _ = diverged
    assert ablate.returncode == 0, ablate.stderr[-2000:]
    table = json.loads((out / "ablate" / "ablation.json").read_text())["tables"]["contact"]
    assert set(table) == set(sweep.ABLATIONS) - set(sweep.CRANK_ONLY)
    for label, row in table.items():
        (what,) = row["not_completed"].values()
        assert row["runs"] == 0 and what.startswith("diverged at step ")
        assert f"| {label}, seed 1 {what} | - |" in ablate.stdout
        assert row["rms_force_error_first"] is None and row["rms_tracking_error_last"] is None


def test_a_sweep_counts_a_diverged_seed_up_to_where_it_stopped(diverged):
    """sweep.json names each diverged seed; the trials they completed are in the statistics."""
    out, _, _, swept = diverged
    assert swept.returncode == 0, swept.stderr[-2000:]
    data = json.loads((out / "sweep" / "sweep.json").read_text())
    assert data["completed"] == [] and sorted(data["not_completed"]) == ["1", "2"]
    assert [(r["phase"], r["runs"]) for r in data["trials"]] == [("before_learning", 2), ("free_motion", 2)]
    assert "Seed 2: diverged at step " in (out / "sweep" / "sweep.md").read_text()


def test_results_refuses_a_directory_without_run_json(tmp_path):
    proc = cli("results", tmp_path)
    assert proc.returncode == 2 and "no run.json" in proc.stderr


def test_every_variant_is_a_valid_change_of_the_paper_scenario(tmp_path):
    """Every ablation and deviation names sections and keys the scenario has, with values its file accepts
    (a typo would otherwise surface only as a failed run)."""
    from impedance_learning.experiment import scenario as sc

    paper = sc.load("paper")
    for variants in sweep.VARIANTS.values():
        for label, variant in variants.items():
            changed = sweep.apply_variant(paper, variant)
            for section, changes in variant.items():
                for key, value in changes.items():
                    got = getattr(changed.sections[section], key)
                    assert (list(got) if isinstance(got, tuple) else got) == \
                        (list(value) if isinstance(value, tuple) else value), label
            assert sc.load(str(sweep.write_scenario(changed, tmp_path / "v.yaml"))).values == changed.values


def test_the_cli_offers_every_set_of_variants():
    """`impedance_cell ablate --variants` accepts exactly the sets of sweep.VARIANTS."""
    from impedance_learning.cell.cli import build_parser

    ablate = next(a for a in build_parser()._subparsers._group_actions[0].choices["ablate"]._actions
                  if a.dest == "variants")
    assert tuple(ablate.choices) == tuple(sweep.VARIANTS)


def test_the_unprinted_variants_scale_each_number_by_a_third_and_three(tmp_path):
    """--variants unprinted: each of UNPRINTED_NUMBERS at a third and at three times its default (a tuple
    elementwise), or at its setting's upper bound where three times is beyond it (gamma: 1), beside the
    defaults, one number at a time; every variant is a valid scenario."""
    from impedance_learning.experiment import scenario as sc

    variants = sweep.UNPRINTED
    assert variants["as built (defaults)"] == {} and len(variants) == 1 + 2 * len(sweep.UNPRINTED_NUMBERS)
    for section, key in sweep.UNPRINTED_NUMBERS:
        default = getattr(sc.SECTIONS[section](), key)
        got = sorted([v[section][key] for v in variants.values() if v and key in v.get(section, {})])
        want = sorted([sweep._scaled(default, 1 / 3), sweep._scaled(default, 3.0)])
        if (section, key) == ("estimation", "gamma"):
            want = sorted([default / 3, 1.0])
        assert got == want, (section, key)
    base = sc.load("paper")
    for i, variant in enumerate(variants.values()):  # loading checks every value against its setting's range
        sc.load(str(sweep.write_scenario(sweep.apply_variant(base, variant), tmp_path / f"v{i}.yaml")))


def test_ablate_refuses_unknown_variants_naming_the_option(tmp_path):
    proc = cli("ablate", "--scenario", "contact", "--variants", "nonsense", "--out", tmp_path)
    assert proc.returncode == 2 and "--variants" in proc.stderr


def test_a_graph_sweep_runs_every_seed_on_the_node_graph_each_in_a_domain_of_its_own(tmp_path):
    """sweep --graph: each seed runs on the node graph (mode graph, the graph's schedule) in a ROS domain of
    its own."""
    scenario = tmp_path / "tiny.yaml"
    scenario.write_text("name: tiny\nseed: 1\ncircle: {period: 1.0}\n"
                        "phases:\n  - {kind: free_motion, trials: 1, min_trials: 1}\n")
    proc = cli("sweep", "--scenario", scenario, "--seeds", "1-2", "--graph", "--out", tmp_path / "runs")
    assert proc.returncode == 0, proc.stderr[-3000:]
    runs = [json.loads(p.read_text()) for p in sorted((tmp_path / "runs").glob("*/run.json"))]
    assert [r["seed"] for r in runs] == [1, 2] and all(r["mode"] == "graph" for r in runs)
    assert runs[0]["ros_domain_id"] != runs[1]["ros_domain_id"]
    assert all(r["schedule"] == {"batch": 10, "delay": 20, "env_batch": 1, "env_delay": 2} for r in runs)


def test_an_ablation_table_has_the_claimed_region_and_the_drift_of_each_variant():
    """ablation_markdown: the claimed region's error (the contact claim) and the drift over the trials (the
    crank claim) are columns beside the others, each median [min, max]; a variant without them shows '-'."""
    stat = {"median": 0.12, "min": 0.1, "max": 0.2}
    row = {"runs": 3, "not_completed": {}, "rms_force_error_outside_switch_liftoff_last": stat, "drift": stat}
    data = {"scenario": "paper", "variants": "deviations", "seeds": [1, 2, 3],
            "tables": {"crank": {"as built (defaults)": row, "other": {"runs": 3, "not_completed": {}}}}}
    md = sweep.ablation_markdown(data)
    head = next(line for line in md.splitlines() if line.startswith("| variant |"))
    cols = [c.strip() for c in head.strip("|").split("|")]
    built = next(line for line in md.splitlines() if line.startswith("| as built"))
    cells = [c.strip() for c in built.strip("|").split("|")]
    other = [c.strip() for c in next(line for line in md.splitlines() if line.startswith("| other")).strip("|").split("|")]
    for label in ("claimed region [N], last trial", "drift [N]"):
        assert cells[cols.index(label)] == "0.12 [0.10, 0.20]" and other[cols.index(label)] == "-"
