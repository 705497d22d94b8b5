"""The ROS-free core of the method: numpy + Pinocchio only, no rclpy, no messages, no clock.

State, reference and dt go in as arguments; numpy arrays come out.
"""

from .arm_model import ArmModel, Dynamics, Kinematics, ModelErrorConfig
from .controller import ControllerConfig, ImpedanceController, Mode, Sample
from .crank import CrankCenterEstimator, CrankEnvironmentModel, intersect_normals, task_rotation_angle
from .environment_model import LinearEnvironment, SurfaceEnvironmentModel, identification_energy, linear_model_force
from .errors import CheckpointError, ConfigError, ImpedanceError, InputError, ModelError, SingularityError
from .impedance_law import impedance_force, null_space_posture, null_space_projection, operational_space_torque, rotation
from .learner import Learner, LearningRates
from .learning import (force_energy, force_output_gradient, force_sensitivity, scheduled_rate, tracking_energy,
                       tracking_output_gradients, trajectory_modification)
from .metrics import TrialLog, trial_metrics
from .networks import MLP, NetworkConfig
from .trajectory import CircleTrajectory, LineTrajectory, Reference, quintic

__all__ = [
    "ArmModel", "Dynamics", "Kinematics", "ModelErrorConfig",
    "ControllerConfig", "ImpedanceController", "Mode", "Sample",
    "CrankCenterEstimator", "CrankEnvironmentModel", "intersect_normals", "task_rotation_angle",
    "LinearEnvironment", "SurfaceEnvironmentModel", "identification_energy", "linear_model_force",
    "CheckpointError", "ConfigError", "ImpedanceError", "InputError", "ModelError", "SingularityError",
    "impedance_force", "null_space_posture", "null_space_projection", "operational_space_torque", "rotation",
    "Learner", "LearningRates",
    "force_energy", "force_output_gradient", "force_sensitivity", "scheduled_rate", "tracking_energy",
    "tracking_output_gradients", "trajectory_modification",
    "TrialLog", "trial_metrics",
    "MLP", "NetworkConfig",
    "CircleTrajectory", "LineTrajectory", "Reference", "quintic",
]
