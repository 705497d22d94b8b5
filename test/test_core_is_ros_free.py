"""The core and the simulator physics import no rclpy and no message packages."""

import subprocess
import sys


def test_core_and_physics_import_without_ros():
    """Importing impedance_learning.core and sim_node.physics loads no rclpy / *_msgs module."""
    code = ("import sys, impedance_learning.core, sim_node.physics; "
            "bad = [m for m in sys.modules if m.split('.')[0] == 'rclpy' or m.split('.')[0].endswith('_msgs')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
