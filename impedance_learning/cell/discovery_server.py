"""``python -m impedance_learning.cell.discovery_server``: the secure cell's discovery server, Fast DDS's
``fast-discovery-server`` (shipped in the venv's bin/) on the cell's TLS-only TCPv4 transport with the
``discovery`` identity of the key directory (ros/secure.py), started and stopped by the orchestrator.

It runs the server as its child and stops it on SIGINT or SIGTERM; it stops with the orchestrator however
that dies (ros/process.py ``stop_with_parent``), and the Supervisor's group signals reach both.
"""

from __future__ import annotations

import glob
import os
import signal
import subprocess
import sys
from pathlib import Path

from impedance_learning.core.errors import ConfigError
from impedance_learning.ros.entry import HELD_SIGNALS
from impedance_learning.ros.process import stop_with_parent
from impedance_learning.ros.secure import DISCOVERY_SERVER, configure


def server_command(env: dict) -> tuple[list[str], dict]:
    """(argv, environment) of fast-discovery-server for the profile ``configure`` wrote into ``env``: the
    venv's libraries on its library path (the wheel's Fast DDS is not on the system's)."""
    exe = Path(sys.prefix) / "bin" / "fast-discovery-server"
    if not os.access(exe, os.X_OK):
        raise ConfigError("discovery", f"{exe}: the Fast DDS discovery server is not installed")
    libs = [str(Path(sys.prefix) / "lib"), *glob.glob(str(Path(sys.prefix) / "lib" / "python3*" / "site-packages"
                                                       / "ros_fastrtps.libs"))]
    env = dict(env, LD_LIBRARY_PATH=":".join(libs + [p for p in [env.get("LD_LIBRARY_PATH", "")] if p]))
    return [str(exe), "-x", env["FASTRTPS_DEFAULT_PROFILES_FILE"]], env


def main() -> int:
    signal.pthread_sigmask(signal.SIG_BLOCK, HELD_SIGNALS)
    stop_with_parent()
    env = dict(os.environ)
    try:
        done = configure(env, DISCOVERY_SERVER, role="SERVER")
        if done is None:
            raise ConfigError("IMPEDANCE_CELL_KEYS", "not set: the discovery server runs in secure mode only")
        argv, env = server_command(env)
    except ConfigError as exc:
        print(f"discovery_server: {exc}", file=sys.stderr)
        return 2
    print(f"discovery_server: serving {done['discovery']} as {done['identity']}", file=sys.stderr, flush=True)
    proc = subprocess.Popen(argv, env=env)
    signal.sigwait(HELD_SIGNALS)
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    print("discovery_server: stopped", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
