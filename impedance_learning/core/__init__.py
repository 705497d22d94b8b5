"""The ROS-free core of the method: numpy and numba only, no rclpy, no messages, no clock.

State, reference and dt go in as arguments; numpy arrays come out.

The names below are imported from their modules when first used (PEP 562), so a process that needs one
module (a scenario's check: arm_model) does not load the others (kernels.py loads numba and its
compiler, about 110 MiB per process, at the first dynamics or network call).
"""

from __future__ import annotations

import importlib

_MODULES = {
    "arm_model": ("ArmModel", "Dynamics", "Kinematics", "ModelErrorConfig"),
    "controller": ("ControllerConfig", "ImpedanceController", "Mode", "Sample"),
    "crank": ("CrankCenterEstimator", "CrankEnvironmentModel", "CrankModelConfig", "EstimatorConfig", "GraspModel",
              "intersect_normals", "task_rotation_angle"),
    "environment_model": ("LinearEnvironment", "LinearModelConfig", "SurfaceEnvironmentModel",
                          "identification_energy", "linear_model_force"),
    "errors": ("CheckpointError", "ConfigError", "ImpedanceError", "InputError", "ModelError", "SingularityError"),
    "impedance_law": ("impedance_force", "null_space_posture", "null_space_projection", "operational_space_torque",
                      "rotation"),
    "learner": ("EnvironmentLearner", "Learner"),
    "learning": ("LearningRates", "force_energy", "force_output_gradient", "force_sensitivity", "scheduled_rate", "tracking_energy",
                 "tracking_output_gradients", "trajectory_modification"),
    "metrics": ("TrialLog", "trial_metrics"),
    "networks": ("MLP", "NetworkConfig", "initial_parameters"),
    "schedule": ("LearningSchedule", "StreamedWeights", "WeightSync"),
    "settings": ("Setting", "setting", "settings_of"),
    "trajectory": ("CircleTrajectory", "LineTrajectory", "Reference", "quintic"),
}
_WHERE = {name: module for module, names in _MODULES.items() for name in names}

__all__ = list(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
