"""Fast DDS settings of the cell's processes: synchronous publication and the writer timings of
config/fastdds_profiles.xml.

rmw_fastrtps publishes asynchronously by default (``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS``): a
``publish`` hands the sample to a flow-controller thread that sends it, one more thread hand-over per
message. The lockstep loop sends three messages a step and waits for one; on this 2-core machine the
hand-overs cost more than the step itself (docs/method.md, "Speed of the node graph": 0.40-0.42x real time
asynchronous, 0.97-0.98x synchronous, the same VM minutes apart). Every process of the cell therefore
defaults to ``SYNCHRONOUS``, which sends from the publishing thread.

Fast DDS's default writer timings wake the writer's event thread once per sample and per reliable reader
(a nack-suppression timer of duration 0) and, once a keep-last history is full, make every reader
acknowledge every sample (piggybacked heartbeats). The cell's profile file (config/fastdds_profiles.xml,
loaded through ``FASTRTPS_DEFAULT_PROFILES_FILE``) changes only those writer-side timings; no QoS policy that
matching depends on, so tools started without it still match every topic.

rmw_fastrtps reads both variables when rclpy initialises, so they are set before ``rclpy.init``. A value
the user set is kept, and so is a ``DEFAULT_FASTRTPS_PROFILES.xml`` in the working directory (which Fast
DDS loads only when the variable is unset).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import MutableMapping

PUBLICATION_MODE_VAR = "RMW_FASTRTPS_PUBLICATION_MODE"
DEFAULT_PUBLICATION_MODE = "SYNCHRONOUS"
PROFILES_VAR = "FASTRTPS_DEFAULT_PROFILES_FILE"  # Fast DDS 2.x (Jazzy); 3.x also reads FASTDDS_...
PROFILES_FILE = "fastdds_profiles.xml"
CWD_PROFILES_FILE = "DEFAULT_FASTRTPS_PROFILES.xml"


def prefer_synchronous_publication(env: MutableMapping[str, str] | None = None) -> str:
    """Set the publication mode in ``env`` (default: this process's) unless already set; returns it."""
    env = os.environ if env is None else env
    return env.setdefault(PUBLICATION_MODE_VAR, DEFAULT_PUBLICATION_MODE)


def cell_profiles_file() -> Path | None:
    """config/fastdds_profiles.xml of the package (source tree or install space), None if not found."""
    from impedance_learning.core.errors import ConfigError
    from impedance_learning.share import config_dir

    try:
        path = config_dir() / PROFILES_FILE
    except ConfigError:
        return None
    return path if path.is_file() else None


def prefer_cell_profiles(env: MutableMapping[str, str] | None = None) -> str | None:
    """Point ``FASTRTPS_DEFAULT_PROFILES_FILE`` in ``env`` at the cell's profile file, unless the user set it
    (or ``FASTDDS_DEFAULT_PROFILES_FILE``) or has a DEFAULT_FASTRTPS_PROFILES.xml in the working directory.
    Returns the file Fast DDS will load (None: its own defaults)."""
    env = os.environ if env is None else env
    for var in (PROFILES_VAR, "FASTDDS_DEFAULT_PROFILES_FILE"):
        if env.get(var):
            return env[var]
    if Path(CWD_PROFILES_FILE).is_file():
        return str(Path(CWD_PROFILES_FILE).resolve())
    path = cell_profiles_file()
    if path is not None:
        env[PROFILES_VAR] = str(path)
    return None if path is None else str(path)


def prefer_cell_dds_settings(env: MutableMapping[str, str] | None = None) -> None:
    """Both settings above, in ``env`` (default: this process's environment)."""
    env = os.environ if env is None else env
    prefer_synchronous_publication(env)
    prefer_cell_profiles(env)


def prefer_secure_settings(identity: str, role: str | None = None, env: MutableMapping[str, str] | None = None):
    """Secure mode (ros/secure.py) when ``env`` (default: this process's) names a key directory: the profile
    generated from the cell's, for ``identity`` as a discovery ``role``. Returns what was set up, None when
    not in secure mode; ConfigError names a bad key file or variable. After :func:`prefer_cell_dds_settings`,
    before rclpy.init."""
    from impedance_learning.ros.secure import configure

    return configure(os.environ if env is None else env, identity, role, base=cell_profiles_file())
