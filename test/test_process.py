"""impedance_learning/ros/process.py and entry.py: what run_node sets up in a node process before the node is
built, and how a stop during start-up ends it."""

import os
import signal
import subprocess
import sys
import textwrap

import pytest

import support

from impedance_learning.ros import dds

# A factory that reports the process settings and stops as Ctrl-C would, inside run_node.
CHILD = textwrap.dedent("""
    import os, sys
    from impedance_learning.ros.process import run_node

    def factory():
        print(os.environ.get("RMW_FASTRTPS_PUBLICATION_MODE"), os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE"),
              flush=True)
        raise KeyboardInterrupt

    sys.exit(run_node(factory, "params_probe", args=[]))
""")


def test_run_node_sets_the_dds_settings_before_the_node_is_built(tmp_path):
    """Before the node is built (and before rclpy.init, which reads them): the publication mode is
    synchronous and the cell's profile file is set; Ctrl-C then gives exit code 0."""
    env = {k: v for k, v in os.environ.items()
           if k not in (dds.PUBLICATION_MODE_VAR, dds.PROFILES_VAR, "FASTDDS_DEFAULT_PROFILES_FILE")}
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, cwd=tmp_path, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    mode, profiles = out.stdout.split()
    assert mode == "SYNCHRONOUS"
    assert profiles.endswith(os.path.join("config", "fastdds_profiles.xml")) and os.path.isfile(profiles)


# entry.py's wrapper around a module that reports, while it imports and when its main runs, which of
# SIGINT and SIGTERM are blocked
PROBE_MODULE = textwrap.dedent("""
    import signal
    AT_IMPORT = signal.pthread_sigmask(signal.SIG_BLOCK, [])

    def main():
        held = lambda mask: sorted(s.name for s in mask & {signal.SIGINT, signal.SIGTERM})
        print(held(AT_IMPORT), held(signal.pthread_sigmask(signal.SIG_BLOCK, [])), flush=True)
        return 0
""")


def test_an_entry_point_holds_sigint_and_sigterm_back_while_the_node_module_imports(tmp_path):
    (tmp_path / "entry_probe.py").write_text(PROBE_MODULE)
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    out = subprocess.run([sys.executable, "-c", "import sys; from impedance_learning.ros import entry; "
                          "sys.exit(entry.run('entry_probe'))"], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[0] == "['SIGINT', 'SIGTERM'] ['SIGINT', 'SIGTERM']"


# a node built while a stop arrives, in a process that holds the signals back as entry.py does
STOPPED_WHILE_BUILT = textwrap.dedent("""
    import os, signal, sys
    from impedance_learning.ros import entry
    signal.pthread_sigmask(signal.SIG_BLOCK, entry.HELD_SIGNALS)
    from rclpy.node import Node
    from impedance_learning.ros.process import run_node

    def factory():
        node = Node("stop_probe")
        os.kill(os.getpid(), getattr(signal, sys.argv[1]))  # a stop while the node is being built
        print("built", flush=True)
        return node

    sys.exit(run_node(factory, "stop_probe", args=[]))
""")


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_stop_while_the_node_starts_ends_it_cleanly(sig):
    """The signal waits until the node is built and its spin begins, then stops it: exit code 0, the
    clean-shutdown line, no traceback."""
    out = subprocess.run([sys.executable, "-c", STOPPED_WHILE_BUILT, sig], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "built"
    assert "shut down cleanly" in out.stderr and "Traceback" not in out.stderr, out.stderr


# ``python -m impedance_learning.nodes.<node>``: the node module's imports ran before run_node blocked the
# signals, and numpy's OpenBLAS started its threads with them unblocked; a stop sent to such a thread while
# the node is built
STOPPED_IN_AN_EARLY_THREAD = textwrap.dedent("""
    import os, signal, sys, threading
    early = threading.Event()
    threading.Thread(target=early.wait, daemon=True).start()  # started with the signals unblocked
    thread = [t for t in threading.enumerate() if t is not threading.main_thread()][0]
    from rclpy.node import Node
    from impedance_learning.ros.process import run_node

    def factory():
        node = Node("stop_probe")
        signal.pthread_kill(thread.ident, getattr(signal, sys.argv[1]))  # delivered to the early thread
        print("built", flush=True)
        return node

    sys.exit(run_node(factory, "stop_probe", args=[]))
""")


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_stop_to_a_thread_older_than_run_node_while_the_node_starts_ends_it_cleanly(sig):
    """The same stop, taken by a thread that did not hold the signals back: still exit code 0 and the
    clean-shutdown line (once, a SIGTERM killed such a recorder, -15, and a SIGINT left it without a bag)."""
    out = subprocess.run([sys.executable, "-c", STOPPED_IN_AN_EARLY_THREAD, sig], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "built"
    assert "shut down cleanly" in out.stderr and "Traceback" not in out.stderr, out.stderr


def signalled_during_its_imports(proc, sig) -> None:
    """Send ``sig`` to a starting node once it holds the stop signals back (entry.py's first line, seen in
    /proc/PID/status) and before rclpy's library is loaded: during its imports, provably."""
    import time

    end = time.monotonic() + support.CLI_TIMEOUT_S
    while not {signal.SIGINT, signal.SIGTERM} <= support.blocked_signals(proc.pid):
        assert proc.poll() is None and time.monotonic() < end, "the node never held the stop signals"
        time.sleep(0.001)
    assert "_rclpy_pybind11" not in support.maps(proc.pid), "rclpy was loaded before the signal could be sent"
    proc.send_signal(sig)


def sim_node_executable() -> list[str]:
    """sim_node as ros2 run starts it: <prefix>/lib/impedance_learning/sim_node (a launcher that execs the
    console script: the process keeps its pid)."""
    return [os.path.join(sys.prefix, "lib", "impedance_learning", "sim_node")]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_the_simulator_executable_stopped_during_its_imports_exits_cleanly(sig):
    """`sim_node` as ros2 run starts it, stopped while it imports numpy, rclpy and Pinocchio: exit code 0
    and the clean-shutdown line, no traceback."""
    proc = subprocess.Popen(sim_node_executable(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    signalled_during_its_imports(proc, sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "shut down cleanly" in err and "Traceback" not in err, err


def test_the_simulator_executable_with_sigint_ignored_still_stops_on_it():
    """`sim_node` started with SIGINT ignored (as a non-interactive shell starts ``cmd &``) and sent SIGINT
    during its imports: the signal is held, not discarded; exit code 0, the clean-shutdown line."""
    proc = subprocess.Popen(sim_node_executable(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    signalled_during_its_imports(proc, signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert "shut down cleanly" in err, err


ORPHAN = textwrap.dedent("""
    import sys
    import rclpy
    from impedance_learning.ros.process import run_node

    sys.exit(run_node(lambda: rclpy.create_node("orphan_probe"), "orphan_probe", args=[]))
""")


def test_a_node_whose_orchestrator_is_already_gone_stops_at_once():
    """A node told its orchestrator's pid (IMPEDANCE_CELL_PARENT_PID) whose parent is another process (the
    orchestrator died while it started: it was reparented) stops as on SIGTERM: exit code 0, clean line."""
    from impedance_learning.ros.process import PARENT_VAR

    env = dict(os.environ, **{PARENT_VAR: str(os.getpid() + 1_000_000)})  # no such process, not its parent
    out = subprocess.run([sys.executable, "-c", ORPHAN], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "shut down cleanly" in out.stderr, out.stderr


# A node whose first timer reports how many objects the garbage collector has frozen, then stops the spin.
FREEZE_CHILD = textwrap.dedent("""
    import gc, sys
    import rclpy
    from impedance_learning.ros.process import run_node

    def factory():
        node = rclpy.create_node("freeze_probe")
        node.create_timer(0.05, lambda: (print(gc.get_freeze_count(), flush=True), rclpy.shutdown()))
        return node

    sys.exit(run_node(factory, "freeze_probe", args=[]))
""")


def test_the_spin_freezes_what_start_up_built():
    """Before spinning, params.spin moves every object of start-up into the collector's permanent
    generation (gc.freeze), so no full collection traverses them in the loop."""
    out = subprocess.run([sys.executable, "-c", FREEZE_CHILD], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.split()[0]) > 10_000, out.stdout
