"""Scenarios: a YAML file in config/scenarios/ (or any path) merged over the defaults below, validated into
frozen dataclasses. Unknown or ill-typed keys are refused with a :class:`ConfigError` naming the field."""

from __future__ import annotations

import copy
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from impedance_learning.core.errors import ConfigError

PACKAGE_ROOT = Path(__file__).resolve().parents[2]

DEFAULTS: dict[str, Any] = {
    "name": "unnamed",
    "seed": 1,
    "dt": 0.001,
    "urdf": "arm.urdf",
    "model_error": {"mass_scale": 1.2, "friction_known": False},
    "circle": {"center": [-0.1, 0.0], "radius": 0.1, "start_angle": 0.0, "period": 8.0},
    "q_guess": [1.2, 0.6, 0.6, 0.6],
    "surface": {"y_surface": -0.09, "x_switch": -0.1},
    "crank": {"center": [0.2, 0.0], "radius": 0.2, "inertia": 0.133, "damping": 0.5, "phi0_deg": 225.0,
              "K_grasp": 10000.0, "B_grasp": 20.0, "inertia_model": 0.066, "damping_model": 0.0,
              "period": 8.0},
    "rates": {"eta_p": 13000.0, "eta_v": 15.0, "eta_f_max": 1e-4, "eta_d_max": 0.01, "eta_e": 1e-3, "p": 10.0,
              "eta_f_max_crank": 5e-3, "eta_d_max_crank": 0.01, "eta_e_crank": 1e-4, "eta_kc": 100.0,
              "eta_bc": 50.0},
    "networks": {"pv_output_gain": 100.0, "f_output_gain": 1.0, "ein_output_gain": 20.0,
                 "ein_crank_output_gain": 0.005, "hidden_gain": 1.0, "init_range": 0.01},
    "estimation": {"v0": 0.45, "v1": 0.15, "gamma": 0.7, "min_angle": 0.8, "max_push_time": 5.0},
    "schedule": {"batch": 10, "delay": 20, "env_batch": 1, "env_delay": 2},
    "onset_hold": 0.1,
    "contact_threshold": 0.05,
    "phases": [],
}

PHASE_KINDS = {"free_motion", "contact", "crank"}
# (dotted key, lower bound, strict): learning rates cannot be negative, sizes and periods must be positive
RANGES = ([(f"rates.{k}", 0.0, False) for k in DEFAULTS["rates"]]
          + [(f"networks.{k}", 0.0, True) for k in DEFAULTS["networks"]]
          + [("circle.radius", 0.0, True), ("circle.period", 0.0, True), ("crank.radius", 0.0, True),
             ("crank.period", 0.0, True), ("crank.inertia", 0.0, True), ("crank.damping", 0.0, False),
             ("onset_hold", 0.0, False), ("contact_threshold", 0.0, False)])


@dataclass(frozen=True)
class Phase:
    kind: str
    trials: int  # for free_motion: the maximum number of trials
    min_trials: int = 1
    converge_ratio: float = 0.9  # free motion stops when RMS error(k) > converge_ratio * RMS error(k-1)
    estimation_trials: int = 5  # crank only


@dataclass(frozen=True)
class Scenario:
    name: str
    seed: int
    values: dict  # the merged configuration (read-only by convention)
    phases: tuple[Phase, ...]
    source: str

    def get(self, dotted: str):
        node = self.values
        for part in dotted.split("."):
            node = node[part]
        return node


def _merge(base: dict, override: dict, path: str = "") -> dict:
    out = copy.deepcopy(base)
    for key, value in override.items():
        where = f"{path}{key}"
        if key not in base:
            raise ConfigError(where, "unknown key")
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise ConfigError(where, "must be a mapping")
            out[key] = _merge(base[key], value, where + ".")
        else:
            if isinstance(base[key], (int, float)) and not isinstance(base[key], bool):
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ConfigError(where, f"must be a number, got {value!r}")
            out[key] = value
    return out


def _phase(i: int, raw: Any) -> Phase:
    where = f"phases[{i}]"
    if not isinstance(raw, dict) or "kind" not in raw:
        raise ConfigError(where, "must be a mapping with a 'kind'")
    if raw["kind"] not in PHASE_KINDS:
        raise ConfigError(where + ".kind", f"must be one of {sorted(PHASE_KINDS)}, got {raw['kind']!r}")
    allowed = {"kind", "trials", "min_trials", "converge_ratio", "estimation_trials"}
    for key in raw:
        if key not in allowed:
            raise ConfigError(f"{where}.{key}", "unknown key")
    trials = raw.get("trials")
    if not isinstance(trials, int) or trials < 1:
        raise ConfigError(where + ".trials", "must be an integer >= 1")
    phase = Phase(raw["kind"], trials, int(raw.get("min_trials", 1)), float(raw.get("converge_ratio", 0.9)),
                  int(raw.get("estimation_trials", 5)))
    if not 1 <= phase.min_trials <= phase.trials:
        raise ConfigError(where + ".min_trials", "must be between 1 and trials")
    if phase.estimation_trials < 1:
        raise ConfigError(where + ".estimation_trials", "must be >= 1")
    return phase


def config_dir() -> Path:
    """The package's config/: the source tree's when run from it, else the installed share directory
    (<prefix>/share/impedance_learning/config, found through the ament index or sys.prefix)."""
    source = PACKAGE_ROOT / "config"
    if (source / "arm.urdf").is_file():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory("impedance_learning")) / "config"
        if (share / "arm.urdf").is_file():
            return share
    except Exception:  # AMENT_PREFIX_PATH unset or the package not in it
        pass
    share = Path(sys.prefix) / "share" / "impedance_learning" / "config"
    if (share / "arm.urdf").is_file():
        return share
    raise ConfigError("config", f"cannot find the package's config directory (looked in {source} and {share})")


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
    path = resolve(name_or_path)
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:  # one line: where and what, not PyYAML's multi-line report
        mark, problem = getattr(exc, "problem_mark", None), getattr(exc, "problem", None) or type(exc).__name__
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise ConfigError("scenario", f"{path} is not valid YAML{where}: {problem}") from exc
    if not isinstance(raw, dict):
        raise ConfigError("scenario", f"{path} must hold a mapping")
    values = _merge(DEFAULTS, raw)
    if not isinstance(values["phases"], list) or not values["phases"]:
        raise ConfigError("phases", "must be a non-empty list")
    phases = tuple(_phase(i, p) for i, p in enumerate(values["phases"]))
    kinds = [p.kind for p in phases]
    if kinds[0] != "free_motion":
        raise ConfigError("phases[0].kind", "the first phase must be free_motion (PCN/VCN must be trained first)")
    if values["dt"] <= 0 or values["dt"] > 0.01:
        raise ConfigError("dt", "must be in (0, 0.01] s")
    for key, low, strict in RANGES:
        v = values
        for part in key.split("."):
            v = v[part]
        if v < low or (strict and v == low):
            raise ConfigError(key, f"must be {'>' if strict else '>='} {low:g}, got {v!r}")
    urdf = Path(values["urdf"]) if Path(values["urdf"]).is_absolute() else config_dir() / values["urdf"]
    if not urdf.is_file():
        raise ConfigError("urdf", f"no such file: {urdf}")
    from impedance_learning.core.arm_model import ArmModel, check_planar_arm
    from impedance_learning.core.errors import ModelError

    try:
        check_planar_arm(ArmModel(urdf))
    except ModelError as exc:
        raise ConfigError("urdf", str(exc)) from exc
    if seed is not None:
        values["seed"] = int(seed)
    return Scenario(str(values["name"]), int(values["seed"]), values, phases, str(path))
