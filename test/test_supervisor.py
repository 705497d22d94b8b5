"""The launch-free Supervisor: exits are reported, stop() escalates SIGINT -> SIGTERM -> SIGKILL
per process group, and domain ids are reserved with flock.

Children are small `sys.executable -c` programs. Each one that is to be signalled installs its
handlers first and then prints "ready"; the tests wait for that line in its log before stopping it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from impedance_learning.share import config_dir
from impedance_learning.cell.supervisor import (
    ProcessSpec, Supervisor, describe_exit, pick_domain_id, release_domain, ros_env)

# Each child takes Python's SIGINT handler first: a child inherits an ignored SIGINT, and Python keeps it.
# Twice the xdist worker running this module had SIGINT ignored (every child here then died of the SIGTERM,
# -15; the cause was not found: conftest.py fails a test or fixture that leaves it so, and names a worker
# that starts so), which is not what these tests are about.
PRELUDE = "import os, signal, subprocess, sys, time\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
WAIT_FOREVER = "\nwhile True:\n    time.sleep(0.05)\n"
IGNORE_INT = "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
IGNORE_TERM = "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
READY = "print('ready', flush=True)\n"


def child(name: str, *parts: str) -> ProcessSpec:
    """A ProcessSpec running PRELUDE and the (dedented) parts in an unbuffered Python."""
    return ProcessSpec(name, [sys.executable, "-u", "-c", PRELUDE + "".join(textwrap.dedent(p) for p in parts)])


def wait_for_log(sup: Supervisor, name: str, text: str, timeout: float = 10.0) -> str:
    """Wait until text appears in the log of process name; return the log, fail on timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        log = sup.log_path(name).read_text() if sup.log_path(name).exists() else ""
        if text in log:
            return log
        if not sup.alive(name):
            pytest.fail(f"{name} {describe_exit(sup.returncode(name))} before printing {text!r}:\n{log}")
        time.sleep(0.01)
    pytest.fail(f"{name} did not print {text!r} within {timeout} s")


def gone(pid: int, timeout: float = 5.0) -> bool:
    """Whether pid no longer runs within timeout: no such process, or a zombie nobody reaps yet."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        try:  # an orphan killed in a container whose init does not reap stays a zombie
            if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z":
                return True
        except (FileNotFoundError, IndexError):
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)


@pytest.fixture
def sup(tmp_path):
    with Supervisor(tmp_path / "logs") as s:
        yield s


def test_clean_exit_is_reported_with_its_output(sup):
    """A child that prints a line and exits 0 is reported as (name, 0) with its line in its log."""
    sup.start(child("hello", "print('hello there')"))
    assert sup.wait_any(timeout=10) == ("hello", 0)
    assert describe_exit(0) == "exited cleanly"
    assert "hello there" in sup.log_path("hello").read_text()


def test_exit_code_is_reported_once_by_poll(sup):
    """A child exiting 3 is reported by poll() as (name, 3), and not again."""
    sup.start(child("three", "sys.exit(3)"))
    deadline = time.monotonic() + 10
    exited = []
    while not exited and time.monotonic() < deadline:
        exited = sup.poll()
        time.sleep(0.01)
    assert exited == [("three", 3)]
    assert sup.poll() == [] and sup.returncode("three") == 3 and not sup.alive("three")
    assert describe_exit(3) == "exited with code 3"


def test_wait_any_times_out_while_processes_run(sup):
    """wait_any returns None after its timeout while nothing exits."""
    sup.start(child("sleeper", READY, WAIT_FOREVER))
    start = time.monotonic()
    assert sup.wait_any(timeout=0.3) is None
    assert time.monotonic() - start >= 0.3  # it waited the timeout (the process kept running)
    assert sup.alive("sleeper")


def test_sigint_handler_gets_a_clean_exit(sup):
    """stop() sends SIGINT first: a child handling it exits 0 quickly and logs its shutdown."""
    sup.start(child("polite", """
        def on_int(signum, frame):
            print('clean exit', flush=True)
            sys.exit(0)
        signal.signal(signal.SIGINT, on_int)
        """, READY, WAIT_FOREVER))
    wait_for_log(sup, "polite", "ready")
    assert sup.stop() == {"polite": 0}  # (0: SIGINT ended it; SIGTERM would have given -15)
    assert "clean exit" in sup.log_path("polite").read_text()


def test_sigterm_follows_when_sigint_is_ignored(sup):
    """A child ignoring SIGINT is killed by SIGTERM after grace_int."""
    sup.start(child("deaf", IGNORE_INT + READY + WAIT_FOREVER))
    wait_for_log(sup, "deaf", "ready")
    start = time.monotonic()
    codes = sup.stop(grace_int=0.5, grace_term=30)
    elapsed = time.monotonic() - start
    assert codes == {"deaf": -15} and describe_exit(codes["deaf"]) == "killed by SIGTERM"
    assert elapsed >= 0.5  # SIGTERM came after grace_int (and before grace_term ran out: not -9)


def test_sigkill_ends_a_child_ignoring_sigint_and_sigterm(sup):
    """A child ignoring SIGINT and SIGTERM is killed by SIGKILL after both grace periods."""
    sup.start(child("stubborn", IGNORE_INT + IGNORE_TERM + READY + WAIT_FOREVER))
    wait_for_log(sup, "stubborn", "ready")
    codes = sup.stop(grace_int=0.3, grace_term=0.3)
    assert codes == {"stubborn": -9}
    assert describe_exit(codes["stubborn"]) == "killed by SIGKILL"


# a child that notes when each stop signal arrives (CLOCK_MONOTONIC is the machine's) and stays
NOTE_SIGNALS = """
def note(signum, frame):
    print(signal.Signals(signum).name, time.clock_gettime_ns(time.CLOCK_MONOTONIC), flush=True)
signal.signal(signal.SIGINT, note)
signal.signal(signal.SIGTERM, note)
"""


def test_grace_periods_run_concurrently(sup):
    """Three children that outlast SIGINT and SIGTERM: each gets its SIGINT before any gets its SIGTERM,
    and its SIGTERM before any is killed: the grace periods run side by side, not one after the other."""
    names = [f"stubborn{i}" for i in range(3)]
    for name in names:
        sup.start(child(name, NOTE_SIGNALS, READY, WAIT_FOREVER))
    for name in names:
        wait_for_log(sup, name, "ready")
    codes = sup.stop(grace_int=0.5, grace_term=0.5)
    assert codes == {name: -9 for name in names}
    arrived = {}
    for name in names:
        for line in sup.log_path(name).read_text().splitlines():
            if line.startswith("SIG"):
                sig, ns = line.split()
                arrived[(name, sig)] = int(ns)
    assert len(arrived) == 6, arrived
    assert max(arrived[(n, "SIGINT")] for n in names) < min(arrived[(n, "SIGTERM")] for n in names), arrived


def test_stop_signals_the_whole_process_group(sup):
    """stop() reaches the grandchildren too: a `sleep 60` started by the child is gone afterwards."""
    sup.start(child("parent", """
        sleeper = subprocess.Popen(['sleep', '60'])
        print('grandchild', sleeper.pid, flush=True)
        """, READY, WAIT_FOREVER))
    log = wait_for_log(sup, "parent", "ready")
    pid = int(log.split("grandchild", 1)[1].split()[0])
    assert not gone(pid, timeout=0)
    sup.stop(grace_int=2, grace_term=2)
    assert gone(pid)


def test_stop_kills_group_members_that_outlive_their_leader(sup):
    """A grandchild ignoring SIGINT is killed when its parent exits cleanly on SIGINT."""
    sup.start(child("leader", """
        helper = subprocess.Popen([sys.executable, '-c', 'import signal, time\\n'
                                   'signal.signal(signal.SIGINT, signal.SIG_IGN)\\n'
                                   'print("helper ready", flush=True)\\n'
                                   'time.sleep(60)'])
        print('helper-pid', helper.pid, flush=True)
        """, READY, WAIT_FOREVER))
    wait_for_log(sup, "leader", "helper ready")
    log = wait_for_log(sup, "leader", "\nready")
    pid = int(log.split("helper-pid", 1)[1].split()[0])
    # (a generous SIGINT grace: the leader ends in milliseconds, but CI once saw 2 s pass under load)
    codes = sup.stop(grace_int=20, grace_term=2)
    assert codes["leader"] == -2  # the leader itself died of SIGINT (Python's default), without escalation
    assert gone(pid)


def test_stop_twice_is_harmless(sup):
    """A second stop() (and the one from __exit__) returns the same codes without error."""
    sup.start(child("once", READY, WAIT_FOREVER))
    wait_for_log(sup, "once", "ready")
    first = sup.stop(grace_int=20, grace_term=2)  # (generous, as above)
    start = time.monotonic()
    assert sup.stop(grace_int=60, grace_term=60) == first
    assert time.monotonic() - start < 60.0  # no grace period ran again
    assert first["once"] == -2  # (SIGINT, Python's default: the first stop's)


def test_context_manager_stops_processes_on_exception(tmp_path):
    """Leaving the with block by an exception stops the processes it started."""
    with pytest.raises(KeyboardInterrupt), Supervisor(tmp_path) as s:
        s.start(child("running", READY, WAIT_FOREVER))
        wait_for_log(s, "running", "ready")
        raise KeyboardInterrupt
    assert not s.alive("running")


def test_restart_stops_the_process_and_starts_its_spec_again(sup):
    """restart(): the process stops (SIGINT first: a clean exit), the same spec starts again under a new pid,
    its log keeps both lives with the reason between them, and the first exit is not reported."""
    sup.start(child("node", """
        def on_int(signum, frame):
            print('clean exit', flush=True)
            sys.exit(0)
        signal.signal(signal.SIGINT, on_int)
        print('life', os.getpid(), flush=True)
        """, READY, WAIT_FOREVER))
    wait_for_log(sup, "node", "ready")
    first = sup.pid("node")
    sup.restart("node", "not discovered within 20 s")
    log = wait_for_log(sup, "node", f"life {sup.pid('node')}")
    assert sup.pid("node") != first and gone(first) and sup.alive("node")
    assert log.index("clean exit") < log.index("--- restarted by its supervisor: not discovered within 20 s ---")
    assert log.count("life ") == 2 and sup.poll() == []


def test_duplicate_names_are_refused(sup):
    """Starting a second process under a name already used raises ValueError."""
    sup.start(child("twin", "pass"))
    with pytest.raises(ValueError):
        sup.start(child("twin", "pass"))


def test_describe_exit_names_signals():
    """describe_exit turns negative return codes into signal names."""
    assert describe_exit(-2) == "killed by SIGINT"
    assert describe_exit(-9) == "killed by SIGKILL"


def test_domain_ids_held_in_one_process_differ(tmp_path):
    """Two domain ids reserved at the same time in one process differ."""
    first, h1 = pick_domain_id(tmp_path, low=1, high=3)
    second, h2 = pick_domain_id(tmp_path, low=1, high=3)
    try:
        assert {first, second} == {1, 2}
        with pytest.raises(RuntimeError):
            pick_domain_id(tmp_path, low=1, high=3)
    finally:
        release_domain(h1)
        release_domain(h2)


def test_domain_id_held_by_another_process_is_not_picked(tmp_path):
    """An id locked by another process is never picked; releasing it makes it available again."""
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys
            from impedance_learning.cell.supervisor import pick_domain_id
            domain, handle = pick_domain_id({str(tmp_path)!r}, low=1, high=2)
            print(domain, flush=True)
            sys.stdin.read()
            """)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "1"
        with pytest.raises(RuntimeError):
            pick_domain_id(tmp_path, low=1, high=2)
    finally:
        holder.communicate(timeout=10)
    domain, handle = pick_domain_id(tmp_path, low=1, high=2)
    release_domain(handle)
    release_domain(handle)
    assert domain == 1


def test_released_domain_id_can_be_picked_again(tmp_path):
    """release_domain frees the id for the next pick_domain_id."""
    domain, handle = pick_domain_id(tmp_path, low=5, high=6)
    release_domain(handle)
    again, handle = pick_domain_id(tmp_path, low=5, high=6)
    release_domain(handle)
    assert domain == again == 5


def test_ros_env_sets_domain_and_localhost_discovery():
    """ros_env sets ROS_DOMAIN_ID and LOCALHOST discovery on a copy of its base."""
    base = {"PATH": "/bin", "ROS_DOMAIN_ID": "7"}
    env = ros_env(42, base=base)
    assert env == {"PATH": "/bin", "ROS_DOMAIN_ID": "42", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                   "RMW_FASTRTPS_PUBLICATION_MODE": "SYNCHRONOUS",
                   "FASTRTPS_DEFAULT_PROFILES_FILE": str(config_dir() / "fastdds_profiles.xml")}
    assert base == {"PATH": "/bin", "ROS_DOMAIN_ID": "7"}


def test_ros_env_keeps_an_explicit_discovery_range():
    """ros_env keeps a discovery range, a publication mode and a profiles file the base already sets, and a domain id when
    given None."""
    env = ros_env(None, base={"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_DOMAIN_ID": "7",
                              "RMW_FASTRTPS_PUBLICATION_MODE": "ASYNCHRONOUS",
                              "FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"})
    assert env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_DOMAIN_ID": "7",
                   "RMW_FASTRTPS_PUBLICATION_MODE": "ASYNCHRONOUS", "FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"}
    assert "ROS_AUTOMATIC_DISCOVERY_RANGE" not in ros_env(3, localhost=False, base={})
