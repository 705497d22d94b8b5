"""The simulator, ROS-free: its physics, environments, safety and deadlines (its node is
``impedance_learning.nodes.sim``, the executable ``sim_node``)."""

import impedance_learning  # noqa: F401  (first: it pins the numeric kernels before numpy loads, portable.py)
