"""The simulator: its physics, environments and safety (ROS-free), and its node (sim_node.node)."""

import impedance_learning  # noqa: F401  (first: it pins the numeric kernels before numpy loads, portable.py)
