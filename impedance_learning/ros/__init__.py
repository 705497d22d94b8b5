"""ROS 2 plumbing of the cell's nodes: the interface table and QoS, parameter declarations, a node
process's life, the step loop's fast path and executor, diagnostics, sim time, the wire format.

This package imports nothing on its own: ``ros.entry`` must block the stop signals before rclpy loads.
"""
