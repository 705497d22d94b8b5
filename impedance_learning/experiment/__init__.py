"""The experiment, ROS-free: the scenario, the controller's program, a builder per role of the cell, and the
in-process runner that composes them."""
