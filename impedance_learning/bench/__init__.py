"""Benchmarks of the cell and of the machine under it: steps per second in one process and on the graph,
the rclpy round trip, the machine's own wake-up lateness, an emulated slow phase."""
