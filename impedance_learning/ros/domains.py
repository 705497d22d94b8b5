"""ROS domains for a run of the cell: a ROS_DOMAIN_ID no other run on this machine holds, and the
environment of the cell's processes (the orchestrator's nodes, and whatever joins them, bench/discovery.py)."""

from __future__ import annotations

import fcntl
import os
import random
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import IO

DEFAULT_LOCK_DIR = Path(tempfile.gettempdir()) / "impedance_cell_domains"


def pick_domain_id(lock_dir: str | os.PathLike = DEFAULT_LOCK_DIR, low: int = 1,
                   high: int = 101) -> tuple[int, IO[bytes]]:
    """Reserve a ROS_DOMAIN_ID in ``[low, high)`` that no other run on this machine holds.

    Tries the ids least recently reserved first (ids never reserved first of all, in random order;
    each reservation touches its lock file), taking an exclusive non-blocking ``flock`` on
    ``<lock_dir>/<id>.lock``: a domain whose processes were just killed, whose Fast DDS shared-memory
    ports may linger (test/test_faults.py), is taken again as late as possible. Returns ``(id,
    handle)``: the reservation lasts as long as the handle stays open (pass it to
    :func:`release_domain`; a crashed run releases it by dying). flock locks belong to open file
    descriptions, so two calls in one process exclude each other too; the handle is not inherited by
    child processes. Raises ``RuntimeError`` if all are taken.
    """
    lock_dir = Path(lock_dir)
    if not lock_dir.is_dir():
        try:
            lock_dir.mkdir(parents=True)
            os.chmod(lock_dir, 0o1777)  # shared by all users of the machine, like /tmp
        except FileExistsError:
            pass
        except PermissionError:
            pass
    ids = list(range(low, high))
    random.shuffle(ids)
    ids.sort(key=lambda d: _last_reserved(lock_dir / f"{d}.lock"))  # (stable: ties stay shuffled)
    for domain in ids:
        try:
            fd = os.open(lock_dir / f"{domain}.lock", os.O_RDONLY | os.O_CREAT | os.O_CLOEXEC, 0o666)
        except OSError:  # e.g. not readable by this user: treat as taken
            continue
        handle = os.fdopen(fd, "rb")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        try:
            os.utime(handle.fileno())
        except OSError:  # (another user's lock file: the order only is lost)
            pass
        return domain, handle
    raise RuntimeError(f"no free ROS domain id in [{low}, {high}): all locked in {lock_dir}")


def _last_reserved(path: Path) -> float:
    """When the lock file was last touched by a reservation (-1 if it does not exist)."""
    try:
        return path.stat().st_mtime
    except OSError:
        return -1.0


def release_domain(handle: IO[bytes] | None) -> None:
    """Give back a domain id reserved by :func:`pick_domain_id` (harmless if already released)."""
    if handle is None or handle.closed:
        return
    try:
        fcntl.flock(handle, fcntl.LOCK_UN)
    finally:
        handle.close()


def ros_env(domain_id: int | None, localhost: bool = True, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """A copy of ``base`` (default ``os.environ``) for ROS processes.

    Sets ``ROS_DOMAIN_ID`` if ``domain_id`` is given, and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
    (discovery on this machine only) if ``localhost`` is true and ``base`` does not set it already, and the
    cell's Fast DDS settings (synchronous publication, config/fastdds_profiles.xml) unless ``base`` sets
    its own (impedance_learning/dds.py).
    """
    from impedance_learning.ros.dds import prefer_cell_dds_settings

    env = dict(os.environ if base is None else base)
    prefer_cell_dds_settings(env)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    if localhost and "ROS_AUTOMATIC_DISCOVERY_RANGE" not in env:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env
