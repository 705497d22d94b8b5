"""Tests of impedance_cell report on the committed reference bag (test/data/reference/)."""

import json
import math
from pathlib import Path

import pytest
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

import support
from impedance_learning.bag.writer import BagWriter, qos_dict
from impedance_learning.bag.report import report
from support import REPORT_FIGURES as FIGURES
from support import assert_report_matches, run_trials

REFERENCE = Path(__file__).parent / "data" / "reference"


def report_cli(*args):
    return support.cli("report", *args)


@pytest.fixture(scope="module")
def reference_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    proc = report_cli(REFERENCE, "--out", out)
    assert proc.returncode == 0, proc.stderr
    return out, json.loads((out / "metrics.json").read_text())


def test_the_reference_bag_is_small_and_readable_by_rosbags():
    """Under 5 MB, and rosbags opens the directory and the bare .mcap and decodes every message of every
    topic, the same number each way."""
    assert sum(f.stat().st_size for f in REFERENCE.iterdir()) < 5_000_000
    counts = [len(support.bag_log(path)) for path in (REFERENCE, REFERENCE / "reference_0.mcap")]
    assert counts[0] == counts[1] > 20_000 * 4


def test_recomputed_metrics_match_run_json(reference_report):
    """Each trial's tracking errors, peak force, contact time and force error, recomputed from the bag's
    signals, match run.json within REL_TOL."""
    assert assert_report_matches(reference_report[1], run_trials(REFERENCE)) >= 25


def test_controller_only_values_are_copied_from_the_trials_topic(reference_report):
    """mean E_e and the crank estimates' errors equal run.json exactly (they come from /controller/trials)."""
    _, metrics = reference_report
    expected = run_trials(REFERENCE)
    for t in metrics["trials"]:
        want = expected[(t["phase"], t["trial"])]
        for key in ("mean_E_e", "center_error", "radius_error"):
            if key in want:
                assert t[key] == want[key]


def test_report_writes_every_figure_and_the_table(reference_report):
    """Every paper figure is a PNG, report.md shows each with its caption and has one row per trial."""
    out, metrics = reference_report
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    text = (out / "report.md").read_text()
    assert {line.split("(")[-1].rstrip(")") for line in text.splitlines() if line.startswith("![")} == FIGURES
    rows = [line for line in text.splitlines() if line.startswith("| ") and not line.startswith("| phase")]
    assert len(rows) == len(metrics["trials"])


def test_force_errors_are_reported_for_every_contact_trial(reference_report):
    """Exactly the contact and crank trials that run.json gives a force error (those with steps in
    contact) have one in the report, each finite and positive."""
    _, metrics = reference_report
    expected = {k for k, t in run_trials(REFERENCE).items() if k[0] in ("contact", "crank")
                and t.get("rms_force_error") is not None}
    got = {(t["phase"], t["trial"]): t["rms_force_error"] for t in metrics["trials"]
           if t["phase"] in ("contact", "crank") and t["rms_force_error"] is not None}
    assert expected and set(got) == expected
    assert all(math.isfinite(v) and v > 0 for v in got.values()), got


def clock_only_bag(directory: Path) -> Path:
    with BagWriter(directory) as w:
        w.add_topic("/clock", "rosgraph_msgs/msg/Clock", [qos_dict("best_effort", "volatile", 1)])
        w.write("/clock", serialize_message(Clock()), 0)
    return directory


@pytest.mark.parametrize("case", ["missing", "truncated", "junk", "no_signals"])
def test_a_bad_bag_is_refused_in_one_line(tmp_path, case):
    """Exit code 2, one line naming the problem, no traceback, no report directory."""
    if case == "missing":
        bag = tmp_path / "nothing"
    elif case == "truncated":
        bag = tmp_path / "cut.mcap"
        data = (REFERENCE / "reference_0.mcap").read_bytes()
        bag.write_bytes(data[: len(data) // 2])
    elif case == "junk":
        bag = tmp_path / "junk.mcap"
        bag.write_bytes(b"not an mcap file at all" * 100)
    else:
        bag = clock_only_bag(tmp_path / "clock_only")
    out = tmp_path / "out"
    proc = report_cli(bag, "--out", out)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert proc.stderr.startswith("impedance_cell report: ")
    assert not out.exists()
    if case == "no_signals":
        assert "/robot_description" in proc.stderr


def test_report_writes_into_the_bag_directory_by_default(tmp_path):
    """Without --out, report() writes BAG/report."""
    import shutil

    bag = tmp_path / "reference"
    shutil.copytree(REFERENCE, bag)
    out = report(bag)
    assert out == bag / "report" and FIGURES <= {p.name for p in out.iterdir()}


def test_a_figure_whose_topic_the_bag_lacks_is_named_in_one_line_and_the_others_are_drawn(tmp_path):
    """The reference bag without /controller/impedance: exit code 0, a line on stderr (and in report.md)
    for each figure drawn from it (Figs. 8, 11 and 18), every other figure written."""
    import yaml

    from impedance_learning.bag.reader import read_bag

    info, messages = read_bag(REFERENCE)
    bag = tmp_path / "without_impedance"
    with BagWriter(bag) as w:
        for topic, (type_name, qos) in info.items():
            if topic != "/controller/impedance":
                w.add_topic(topic, type_name, yaml.safe_load(qos))
        for t, topic, data in messages:
            if topic != "/controller/impedance":
                w.write(topic, data, t)
    out = tmp_path / "report"
    proc = report_cli(bag, "--out", out)
    assert proc.returncode == 0, proc.stderr
    lines = ["Fig. 8 (impedance, free motion) not drawn: the bag has no /controller/impedance",
             "Figs. 11 and 18 (M^-1 over time) not drawn: the bag has no /controller/impedance"]
    assert [f"impedance_cell report: {line}" for line in lines] == proc.stderr.splitlines()[:-1]
    assert {p.name for p in out.glob("*.png")} == FIGURES - {"fig08_impedance_free_motion.png",
                                                             "fig11_inertia_contact.png", "fig18_inertia_crank.png"}
    assert all(f"- {line}" in (out / "report.md").read_text().splitlines() for line in lines)
