"""Tests of impedance_learning.experiment.scenario and the CLI's refusal of bad scenarios."""


import pytest

import support

from impedance_learning.experiment import scenario as sc
from impedance_learning.core.errors import ConfigError


@pytest.mark.parametrize("name", ["paper", "smoke", "reference", "free_motion", "contact", "crank"])
def test_shipped_scenarios_load(name):
    """Every scenario in config/scenarios loads and starts with free motion."""
    s = sc.load(name)
    assert s.phases[0].kind == "free_motion"


def test_paper_scenario_has_the_papers_trial_counts():
    """paper: >= 3 free-motion trials, 10 contact trials, crank estimation + 10 crank trials."""
    kinds = {p.kind: p for p in sc.load("paper").phases}
    assert kinds["free_motion"].min_trials >= 3
    assert kinds["contact"].trials == 10 and kinds["crank"].trials == 10


@pytest.mark.parametrize("text, field", [
    ("phases: [{kind: free_motion, trials: 1}]\nrates: {eta_p: fast}\n", "rates.eta_p"),
    ("phases: [{kind: free_motion, trials: 1}]\nbogus: 1\n", "bogus"),
    ("phases: [{kind: dance, trials: 1}]\n", "phases[0].kind"),
    ("phases: [{kind: free_motion, trials: 0}]\n", "phases[0].trials"),
    ("phases: [{kind: contact, trials: 2}]\n", "phases[0].kind"),
    ("phases: []\n", "phases"),
    ("dt: 0.5\nphases: [{kind: free_motion, trials: 1}]\n", "dt"),
    ("phases: [{kind: free_motion, trials: 1}]\nrates: {eta_p: -1.0}\n", "rates.eta_p"),
    ("phases: [{kind: free_motion, trials: 1}]\ncircle: {period: 0.0}\n", "circle.period"),
    ("phases: [{kind: free_motion, trials: 1}]\nnetworks: {init_range: -0.1}\n", "networks.init_range"),
])
def test_bad_scenario_names_the_field(tmp_path, text, field):
    """A bad value (a wrong type, an unknown key or kind, a negative learning rate, a zero period, ...)
    raises ConfigError whose field is the offending key."""
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        sc.load(str(path))
    assert info.value.field == field


def test_cli_refuses_bad_scenario_with_exit_2(tmp_path):
    """impedance_cell run exits 2 naming the field, and writes nothing."""
    path = tmp_path / "bad.yaml"
    path.write_text("phases: [{kind: free_motion, trials: 1}]\nrates: {eta_v: [1, 2]}\n")
    out = tmp_path / "out"
    proc = support.cli("run", "--in-process", "--scenario", path, "--out", out)
    assert proc.returncode == 2
    assert "rates.eta_v" in proc.stderr
    assert not out.exists()


def test_unknown_scenario_name_is_refused():
    """A name with no file is a ConfigError on 'scenario'."""
    with pytest.raises(ConfigError, match="scenario"):
        sc.load("no_such_scenario")


def run_cli_refused(tmp_path, text):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    proc = support.cli("run", "--in-process", "--scenario", path, "--out", out)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not out.exists()
    return proc.stderr


def test_malformed_yaml_is_refused_in_one_line(tmp_path):
    """Malformed YAML: exit 2, one line with the file, line and column, nothing written."""
    err = run_cli_refused(tmp_path, "phases: [{kind: free_motion, trials: 1}\nrates: {eta_p: \n")
    assert "bad.yaml is not valid YAML at line" in err


@pytest.mark.parametrize("edit, text", [
    (lambda u: u.replace('type="revolute"', 'type="prismatic"', 1), "revolute about z"),
    (lambda u: u.replace('<axis xyz="0 0 1"/>', '<axis xyz="1 0 0"/>', 1), "revolute about z"),
])
def test_a_urdf_that_is_not_the_planar_4_joint_arm_is_refused(tmp_path, edit, text):
    """A URDF with a prismatic joint or a joint about x: exit 2, one line naming the urdf and the joint."""
    urdf = sc.config_dir() / "arm.urdf"
    changed = edit(urdf.read_text())
    assert changed != urdf.read_text()
    (tmp_path / "arm.urdf").write_text(changed)
    err = run_cli_refused(tmp_path, f"urdf: {tmp_path / 'arm.urdf'}\nphases: [{{kind: free_motion, trials: 1}}]\n")
    assert "urdf:" in err and text in err and "joint1" in err


def test_every_section_is_a_property_of_its_class():
    """Scenario has one property per section of SECTIONS, no more, annotated with the section's class and
    returning that section."""
    import inspect

    scenario = sc.load("smoke")
    props = {n: p for n, p in vars(sc.Scenario).items() if isinstance(p, property)}
    sections = {n for n in props if n not in ("name", "seed", "dt", "urdf", "values", "true_crank")}
    assert sections == set(sc.SECTIONS)
    for name, cls in sc.SECTIONS.items():
        assert inspect.signature(props[name].fget).return_annotation in (cls, cls.__name__), name
        assert getattr(scenario, name) is scenario.sections[name] and isinstance(getattr(scenario, name), cls)


def test_the_true_crank_is_the_crank_section_unless_crank_varied_draws_one():
    """true_crank: section crank as it is by default; with crank_varied a draw for the seed, within the
    ranges (centre +-3 cm, radius +-5 cm, inertia and friction within half and twice, start +-30 deg), the
    same for the same seed and another for another seed."""
    paper = sc.load("paper")
    assert paper.true_crank is paper.crank
    drawn = [sc.load("crank_varied", seed=seed).true_crank for seed in range(1, 11)]
    base = sc.load("crank_varied").crank
    for c in drawn:
        assert max(abs(c.center[0] - base.center[0]), abs(c.center[1] - base.center[1])) <= 0.03
        assert abs(c.radius - base.radius) <= 0.05 and abs(c.phi0_deg - base.phi0_deg) <= 30.0
        assert 0.5 <= c.inertia / base.inertia <= 2.0 and 0.5 <= c.damping / base.damping <= 2.0
        assert (c.K_grasp, c.B_grasp) == (base.K_grasp, base.B_grasp)
    assert len({c.center for c in drawn}) == 10
    assert sc.load("crank_varied", seed=3).true_crank == drawn[2]
