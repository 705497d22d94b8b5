"""One line on how fast this machine is right now: the rclpy round trip between two processes (median of
1000) and the fixed Python and numpy workloads (impedance_learning/bench/workloads.py), in its own ROS
domain. scripts/test.sh prints it before and after the suite, the same-run reference of its time."""

from __future__ import annotations

import os
import sys

import impedance_learning  # noqa: F401  (first: the package's numeric kernels, portable.py)
from impedance_learning.bench import pingpong, workloads
from impedance_learning.ros.domains import pick_domain_id, release_domain


def main() -> int:
    domain, lock = pick_domain_id()
    try:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        trip = pingpong.measure(n=1000, warmup=100)["median_us"]
    finally:
        release_domain(lock)
    ref = workloads.measure()
    print(f"machine reference ({sys.argv[1] if len(sys.argv) > 1 else 'now'}): rclpy round trip median "
          f"{trip:.0f} us, Python workload {ref['python_us']:.0f} us, numpy workload {ref['numpy_us']:.0f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
