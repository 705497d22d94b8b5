"""The simulator's workspace and divergence check (ROS-free): a state outside the workspace box, or a
joint moving faster than the limit, trips a latched safe stop (zero torque plus joint damping), which only
``~/reset`` clears. The defaults leave a margin of 0.15 m around every end point of the paper's tasks
(x in [-0.2, 0.4], y in [-0.2, 0.2] m) and four times their fastest joint (2.25 rad/s)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SafetyLimits:
    workspace: tuple[float, float, float, float] = (-0.35, 0.55, -0.35, 0.35)  # x_min, x_max, y_min, y_max [m]
    max_joint_velocity: float = 10.0  # [rad/s]


def violation(limits: SafetyLimits, X: np.ndarray, qdot: np.ndarray) -> str:
    """Why the state must trip the safe stop; empty if it is safe."""
    x_min, x_max, y_min, y_max = limits.workspace
    if not (x_min <= X[0] <= x_max and y_min <= X[1] <= y_max):
        return f"end point ({X[0]:.3f}, {X[1]:.3f}) m outside the workspace {list(limits.workspace)}"
    fastest = max(abs(v) for v in qdot.tolist())  # (Python floats: a numpy reduction costs ~10 us in the node)
    if fastest > limits.max_joint_velocity:
        return f"joint velocity {fastest:.2f} rad/s beyond max_joint_velocity {limits.max_joint_velocity:g} (diverging)"
    return ""


def safe_stop_torque(damping: float, qdot: np.ndarray) -> np.ndarray:
    """Zero torque plus joint damping: tau = -d theta-dot."""
    return -damping * np.asarray(qdot, dtype=float)
