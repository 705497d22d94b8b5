"""The Fast DDS publication mode of the cell's processes.

rmw_fastrtps publishes asynchronously by default (``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS``): a
``publish`` hands the sample to a flow-controller thread that sends it, one more thread hand-over per
message. The lockstep loop sends three messages a step and waits for one; on this 2-core machine the
hand-overs cost more than the step itself (docs/method.md, "Speed of the node graph": 0.40-0.42x real time
asynchronous, 0.97-0.98x synchronous, the same VM minutes apart). Every process of the cell therefore
defaults to ``SYNCHRONOUS``, which sends from the publishing thread. rmw_fastrtps reads the variable when
rclpy initialises, so it is set before ``rclpy.init``; a value set by the user is kept.
"""

from __future__ import annotations

import os
from typing import MutableMapping

PUBLICATION_MODE_VAR = "RMW_FASTRTPS_PUBLICATION_MODE"
DEFAULT_PUBLICATION_MODE = "SYNCHRONOUS"


def prefer_synchronous_publication(env: MutableMapping[str, str] | None = None) -> str:
    """Set the publication mode in ``env`` (default: this process's) unless already set; returns it."""
    env = os.environ if env is None else env
    return env.setdefault(PUBLICATION_MODE_VAR, DEFAULT_PUBLICATION_MODE)
