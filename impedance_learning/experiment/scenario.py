"""Scenarios: a YAML file in config/scenarios/ (or any path) over the defaults, validated into frozen
dataclasses. Unknown or ill-typed keys are refused with a :class:`ConfigError` naming the field.

Each section of a scenario file is one configuration dataclass of the core, the simulator or the
experiment (:data:`SECTIONS`), declared field by field with its default, unit, meaning and bounds
(core/settings.py): those declarations are the scenario's defaults and its validation, and
docs/interfaces.md lists them. The top level holds :class:`CellConfig` and the list of ``phases``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from impedance_learning.core.arm_model import ModelErrorConfig
from impedance_learning.core.controller import ControllerConfig
from impedance_learning.core.crank import CrankModelConfig, EstimatorConfig
from impedance_learning.core.environment_model import LinearModelConfig
from impedance_learning.core.errors import ConfigError
from impedance_learning.core.learner import LearnerConfig
from impedance_learning.core.learning import LearningRates
from impedance_learning.core.schedule import ScheduleConfig
from impedance_learning.core.settings import plain, setting, settings_of
from impedance_learning.core.trajectory import CircleTrajectory
from impedance_learning.share import config_dir
from sim_node.environments import CrankConfig, CrankVariedConfig, SurfaceConfig

from .networks import NetworkGains
from .program import ProgramConfig, VariedStartConfig


@dataclass(frozen=True)
class CellConfig:
    """The top level of a scenario file (besides ``phases``)."""

    name: str = setting("unnamed", "the scenario's name (run directories and run.json)")
    seed: int = setting(1, "seed of the networks' initial weights", low=0)
    dt: float = setting(0.001, "sampling interval Delta t_s of the simulation and the controller (section 5)",
                        "s", above=0.0, high=0.01)
    urdf: str = setting("arm.urdf", "the arm's URDF: a path, or a file of the package's config/")
    q_guess: tuple[float, float, float, float] = setting((1.2, 0.6, 0.6, 0.6), "joint angles from which inverse "
                                                         "kinematics finds the start posture", "rad")


# section name -> its dataclass, in the order docs/interfaces.md lists them
SECTIONS: dict[str, type] = {
    "model_error": ModelErrorConfig,
    "circle": CircleTrajectory,
    "surface": SurfaceConfig,
    "surface_model": LinearModelConfig,
    "crank": CrankConfig,
    "crank_varied": CrankVariedConfig,
    "crank_model": CrankModelConfig,
    "estimation": EstimatorConfig,
    "controller": ControllerConfig,
    "rates": LearningRates,
    "learner": LearnerConfig,
    "networks": NetworkGains,
    "schedule": ScheduleConfig,
    "program": ProgramConfig,
    "varied_start": VariedStartConfig,
}

PHASE_KINDS = ("free_motion", "contact", "crank")


@dataclass(frozen=True)
class Phase:
    """One entry of ``phases``: what the controller's program runs, in order."""

    kind: str = setting("free_motion", "free_motion, contact or crank")
    trials: int = setting(1, "trials of the phase (free motion: at most this many)", low=1)
    min_trials: int = setting(1, "free motion: at least this many trials", low=1)
    converge_ratio: float = setting(0.9, "free motion stops when a trial's RMS error exceeds this times the "
                                    "previous one's", above=0.0)
    estimation_trials: int = setting(5, "crank: centre and radius estimates (eqs. 36-43) before the trials",
                                     low=1)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: the top level, one dataclass per section, the phases, and the file it came from."""

    cell: CellConfig
    sections: dict  # section name -> dataclass instance (read-only by convention)
    phases: tuple[Phase, ...]
    source: str

    @property
    def name(self) -> str:
        return self.cell.name

    @property
    def seed(self) -> int:
        return self.cell.seed

    @property
    def dt(self) -> float:
        return self.cell.dt

    @property
    def urdf(self) -> Path:
        """The URDF's path (a relative one is a file of the package's config/)."""
        path = Path(self.cell.urdf)
        return path if path.is_absolute() else config_dir() / path

    # one property per section of SECTIONS (test_scenario.py holds the two together), spelled out so that an
    # editor goes to each section's class
    @property
    def model_error(self) -> ModelErrorConfig:
        return self.sections["model_error"]

    @property
    def circle(self) -> CircleTrajectory:
        return self.sections["circle"]

    @property
    def surface(self) -> SurfaceConfig:
        return self.sections["surface"]

    @property
    def surface_model(self) -> LinearModelConfig:
        return self.sections["surface_model"]

    @property
    def crank(self) -> CrankConfig:
        return self.sections["crank"]

    @property
    def crank_varied(self) -> CrankVariedConfig:
        return self.sections["crank_varied"]

    @property
    def true_crank(self) -> CrankConfig:
        """The crank this run's simulator has: section ``crank``, or with ``crank_varied`` active its draw
        for this scenario's seed (the same in every process that loads the scenario)."""
        varied = self.crank_varied
        if not varied.active:
            return self.crank
        return varied.draw(self.crank, np.random.default_rng((self.seed, varied.seed, 5_2)))

    @property
    def crank_model(self) -> CrankModelConfig:
        return self.sections["crank_model"]

    @property
    def estimation(self) -> EstimatorConfig:
        return self.sections["estimation"]

    @property
    def controller(self) -> ControllerConfig:
        return self.sections["controller"]

    @property
    def rates(self) -> LearningRates:
        return self.sections["rates"]

    @property
    def learner(self) -> LearnerConfig:
        return self.sections["learner"]

    @property
    def networks(self) -> NetworkGains:
        return self.sections["networks"]

    @property
    def schedule(self) -> ScheduleConfig:
        return self.sections["schedule"]

    @property
    def program(self) -> ProgramConfig:
        return self.sections["program"]

    @property
    def varied_start(self) -> VariedStartConfig:
        return self.sections["varied_start"]

    def replace(self, section: str | None = None, **changes) -> "Scenario":
        """A copy with ``changes`` to one section (``section``) or to the top level."""
        if section is None:
            return dataclasses.replace(self, cell=dataclasses.replace(self.cell, **changes))
        new = dict(self.sections)
        new[section] = dataclasses.replace(self.sections[section], **changes)
        return dataclasses.replace(self, sections=new)

    @property
    def values(self) -> dict:
        """Every value of the scenario as a plain mapping, as the file would hold it (run.json)."""
        out = {s.name: plain(getattr(self.cell, s.name)) for s in settings_of(CellConfig)}
        for name, obj in self.sections.items():
            out[name] = {s.name: plain(getattr(obj, s.name)) for s in settings_of(type(obj))}
        out["phases"] = [{s.name: getattr(p, s.name) for s in settings_of(Phase)} for p in self.phases]
        return out


def _build(cls, raw: Any, where: str):
    """An instance of ``cls`` from a mapping of some of its declared fields (the rest: defaults)."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(where.rstrip("."), "must be a mapping")
    declared = {s.name: s for s in settings_of(cls)}
    values = {}
    for key, value in raw.items():
        if key not in declared:
            raise ConfigError(f"{where}{key}", "unknown key")
        problem = declared[key].check(value)
        if problem:
            raise ConfigError(f"{where}{key}", problem)
        values[key] = tuple(float(v) for v in value) if isinstance(declared[key].default, tuple) else (
            float(value) if isinstance(declared[key].default, float) else value)
    return cls(**values)


def _phase(i: int, raw: Any) -> Phase:
    where = f"phases[{i}]"
    if not isinstance(raw, dict) or "kind" not in raw:
        raise ConfigError(where, "must be a mapping with a 'kind'")
    if raw["kind"] not in PHASE_KINDS:
        raise ConfigError(where + ".kind", f"must be one of {sorted(PHASE_KINDS)}, got {raw['kind']!r}")
    if "trials" not in raw:
        raise ConfigError(where + ".trials", "must be an integer >= 1")
    phase = _build(Phase, raw, where + ".")
    if phase.min_trials > phase.trials:
        raise ConfigError(where + ".min_trials", "must be between 1 and trials")
    return phase


def resolve(name_or_path: str) -> Path:
    """A scenario name (config/scenarios/NAME.yaml) or a path to a YAML file."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        if path.is_file():
            return path
        raise ConfigError("scenario", f"no such file: {name_or_path}")
    candidate = config_dir() / "scenarios" / f"{name_or_path}.yaml"
    if candidate.is_file():
        return candidate
    raise ConfigError("scenario", f"no scenario named {name_or_path!r} in {candidate.parent}")


def load(name_or_path: str, seed: int | None = None) -> Scenario:
    """The scenario named (or at a path), validated; ``seed`` replaces its seed."""
    path = resolve(name_or_path)
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:  # one line: where and what, not PyYAML's multi-line report
        mark, problem = getattr(exc, "problem_mark", None), getattr(exc, "problem", None) or type(exc).__name__
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise ConfigError("scenario", f"{path} is not valid YAML{where}: {problem}") from exc
    if not isinstance(raw, dict):
        raise ConfigError("scenario", f"{path} must hold a mapping")
    top = {k: v for k, v in raw.items() if k not in SECTIONS and k != "phases"}
    cell = _build(CellConfig, top, "")
    sections = {name: _build(cls, raw.get(name), f"{name}.") for name, cls in SECTIONS.items()}
    phases_raw = raw.get("phases")
    if not isinstance(phases_raw, list) or not phases_raw:
        raise ConfigError("phases", "must be a non-empty list")
    phases = tuple(_phase(i, p) for i, p in enumerate(phases_raw))
    if phases[0].kind != "free_motion":
        raise ConfigError("phases[0].kind", "the first phase must be free_motion (PCN/VCN must be trained first)")
    sc = Scenario(cell, sections, phases, str(path))
    if seed is not None:
        sc = sc.replace(seed=int(seed))
    _check_arm(sc.urdf)
    return sc


def _check_arm(urdf: Path) -> None:
    """ConfigError naming ``urdf`` unless it is the paper's 4-joint planar arm."""
    if not urdf.is_file():
        raise ConfigError("urdf", f"no such file: {urdf}")
    from impedance_learning.core.arm_model import ArmModel, check_planar_arm
    from impedance_learning.core.errors import ModelError

    try:
        check_planar_arm(ArmModel(urdf))
    except ModelError as exc:
        raise ConfigError("urdf", str(exc)) from exc
