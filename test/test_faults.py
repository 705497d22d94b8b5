"""Faults of the node graph: the orchestrator interrupted, a node or the recorder killed with SIGKILL.

Each test runs a short contact scenario on the graph with ``impedance_cell run`` (in the test's own ROS
domain, conftest.py: after a SIGKILL, Fast DDS's shared-memory ports of the dead process can stall a new
participant of the same domain for minutes, seen here: a next run stopped at step 29 for 3 minutes), acts
one second into the contact phase, and checks the exit code, run.json, the nodes' exit codes and the bag."""

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import support
from support import bag_joint_states, child_pid, finish, running, wait_for_line

pytestmark = pytest.mark.cell

# a 2 s circle: contact learning starts 2 s of sim time after the start
SCENARIO = """name: faults
seed: 1
circle: {period: 2.0}
phases:
  - {kind: free_motion, trials: 1, min_trials: 1}
  - {kind: contact, trials: 4}
"""


def start_run(tmp_path, *extra):
    scenario = tmp_path / "faults.yaml"
    scenario.write_text(SCENARIO)
    out = tmp_path / "run"
    return support.start_cli("run", "--scenario", scenario, "--out", out, *extra), out


def kill_tree(proc) -> None:
    """SIGKILL the orchestrator and its nodes (each in its own session), so nothing outlives a test."""
    for exe in ("sim_node", "controller_node", "learner_node", "env_id_node", "recorder"):
        try:
            os.kill(child_pid(proc.pid, exe), signal.SIGKILL)
        except (AssertionError, ProcessLookupError):
            pass
    proc.kill()


def without_republished(stamps, q, qdot, most: int = 12):
    """The /joint_states of a bag without the simulator's re-publications: a state left unanswered (its
    answer waits for the killed node) is published again, unchanged, every republish_period (1 s) until
    the run stops. A repeat must carry the stamp and the state of the message before it, and there are
    at most ``most`` of them (the stop takes at most 5 s of SIGINT grace plus 5 s of SIGTERM)."""
    repeat = np.flatnonzero(np.diff(stamps) == 0) + 1
    assert len(repeat) <= most, f"{len(repeat)} repeated states"
    assert np.array_equal(q[repeat], q[repeat - 1]) and np.array_equal(qdot[repeat], qdot[repeat - 1])
    keep = np.ones(len(stamps), dtype=bool)
    keep[repeat] = False
    return stamps[keep], q[keep], qdot[keep]


def sim_final_time(out: Path) -> float:
    """The sim time at which the simulator stopped, from its log."""
    text = (out / "logs" / "sim.log").read_text()
    return float(re.search(r"stopped at step \d+ \(sim time ([0-9.]+) s\)", text)[1])


def check_bag_up_to(out: Path, run: dict, whole: bool = True):
    """A finished bag holding one /joint_states per step up to the fault, a stable arm in it; with
    ``whole``, up to the last state the simulator published, or the one before it: the state published
    as the simulator stops can be lost in flight."""
    stamps, q, qdot = bag_joint_states(out)
    stamps, q, qdot = without_republished(stamps, q, qdot)
    assert len(stamps) > 1000 and np.all(np.diff(stamps) > 0)
    assert np.allclose(np.diff(stamps), 1e-3, atol=1e-9)  # no step missing
    assert stamps[-1] >= run["where"]["sim_time_s"] - 1.0
    assert np.all(np.isfinite(q)) and np.abs(qdot).max() < 20.0
    if whole:
        assert sim_final_time(out) - stamps[-1] < 1.5e-3, (sim_final_time(out), stamps[-1])


@pytest.mark.parametrize("sig", ["INT", "TERM"])
def test_a_signal_to_a_background_run_of_a_script_stops_it(tmp_path, sig):
    """``impedance_cell run ... &`` in a non-interactive shell (which starts the job with SIGINT ignored),
    then ``kill -INT`` (or -TERM) from that script during contact learning: the run stops as on Ctrl-C,
    exit code 130, every node exits 0 (none needed the supervisor's escalation), run.json says interrupted
    and where, the bag is finished and holds every step up to the stop."""
    scenario = tmp_path / "faults.yaml"
    scenario.write_text(SCENARIO)
    out, log = tmp_path / "run", tmp_path / "run.log"
    script = (f"{' '.join(support.CLI)} run --scenario {scenario} --out {out} > {log} 2>&1 &\n"
              "pid=$!\n"
              f"while ! grep -q 'phase contact' {log}; do kill -0 $pid || exit 99; sleep 0.2; done\n"
              "sleep 1\n"
              f"kill -{sig} $pid\n"
              "wait $pid\n"
              "echo rc=$?\n")
    proc = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=support.CLI_TIMEOUT_S)
    assert proc.stdout.strip().splitlines()[-1:] == ["rc=130"], proc.stdout + log.read_text()[-3000:]
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "interrupted" and run["where"]["phase"] == "contact", run["where"]
    assert set(run["exit_codes"].values()) == {0}, run["exit_codes"]
    check_bag_up_to(out, run)


@pytest.mark.alone
def test_a_killed_orchestrator_leaves_no_node_running(tmp_path):
    """kill -9 of the orchestrator during contact learning: every node it started stops within 2 s, as on
    SIGINT (each says it shut down cleanly), and the recorder finishes the bag (readable, one state per
    step). No run.json: the orchestrator that would write it is gone."""
    proc, out = start_run(tmp_path)
    nodes = {}
    try:
        wait_for_line(proc, "phase contact")
        time.sleep(1.0)
        nodes = {exe: child_pid(proc.pid, exe) for exe in ("sim_node", "controller_node", "learner_node",
                                                            "env_id_node", "recorder")}
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        t0 = time.monotonic()
        while any(running(pid) for pid in nodes.values()) and time.monotonic() - t0 < 10.0:
            time.sleep(0.02)
        took = time.monotonic() - t0
        left = [exe for exe, pid in nodes.items() if running(pid)]
    finally:
        for pid in nodes.values():
            if running(pid):
                os.kill(pid, signal.SIGKILL)
    print(f"orchestrator killed: its nodes stopped within {took:.2f} s")
    assert not left and took < 2.0, (left, took)
    logs = out / "logs"
    for name in ("sim", "controller", "learner", "env_id", "recorder"):
        assert "shut down cleanly" in (logs / f"{name}.log").read_text(), name
    assert (out / "metadata.yaml").exists() and not (out / "run.json").exists()
    stamps, q, qdot = without_republished(*bag_joint_states(out))
    assert len(stamps) > 1000 and np.allclose(np.diff(stamps), 1e-3, atol=1e-9) and np.all(np.isfinite(q))


@pytest.mark.alone
def test_a_second_commander_fails_a_realtime_run_naming_it(tmp_path):
    """Real time: a second publisher on /joint_commands during the run makes the simulator's safe stop
    (nodes/sim.py); the orchestrator fails the run at once naming the conflict (exit code 1), run.json
    says failed and lists the conflict, every node exits 0."""
    from graph_probe import Probe
    from sensor_msgs.msg import JointState

    proc, out = start_run(tmp_path, "--realtime", "--no-record")
    probe = Probe("rogue")  # in the test's domain, the run's
    try:
        wait_for_line(proc, "phase free_motion")
        probe.node.create_publisher(JointState, "/joint_commands", 10)
        code, text, err = finish(proc)
    finally:
        probe.close()
        if proc.poll() is None:
            kill_tree(proc)
    assert code == 1, err[-3000:]
    assert "2 publishers on /joint_commands" in err and "real time: safe stop" in err, err[-3000:]
    assert "sim stalled: 2 publishers on /joint_commands (" in text
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "failed" and len(run["command_conflicts"]) == 1
    assert set(run["exit_codes"].values()) == {0}, run["exit_codes"]


def test_a_recorder_behind_at_the_stop_still_gets_the_last_state(tmp_path):
    """The recorder paused for 0.3 s (its queues overflow: what was lost must be resent), resumed, and the
    orchestrator interrupted (SIGINT) at once: exit code 130, every node exits 0, run.json says interrupted
    and where; the nodes wait for the recorder's acknowledgments before they exit (ros/process.py), so
    the bag ends with the simulator's last state. Without that wait this test saw the last 155 and 164 ms
    lost (241 ms in a hand-run reproduction), and CI a bag lose 59 ms without the pause."""
    proc, out = start_run(tmp_path)
    try:
        wait_for_line(proc, "phase contact")
        time.sleep(1.0)
        recorder = child_pid(proc.pid, "recorder")
        os.kill(recorder, signal.SIGSTOP)
        time.sleep(0.3)
        os.kill(recorder, signal.SIGCONT)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        code, _, err = finish(proc)
        print(f"the orchestrator exited {time.monotonic() - t0:.2f} s after the signal")
    finally:
        if proc.poll() is None:
            kill_tree(proc)
    assert code == 130, err[-3000:]
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "interrupted" and run["where"]["phase"] == "contact", run["where"]
    assert set(run["exit_codes"].values()) == {0}, run["exit_codes"]
    check_bag_up_to(out, run)


@pytest.mark.parametrize("node, exe", [("learner", "learner_node"), ("env_id", "env_id_node"),
                                       ("controller", "controller_node")])
def test_a_killed_node_stops_the_run_naming_it(tmp_path, node, exe):
    """kill -9 of a node during contact learning: exit code 1 naming it, the other nodes exit 0, run.json
    says failed and where, and the bag holds every step up to the fault and is finished."""
    proc, out = start_run(tmp_path)
    try:
        wait_for_line(proc, "phase contact")
        time.sleep(1.0)
        t0 = time.monotonic()
        os.kill(child_pid(proc.pid, exe), signal.SIGKILL)
        code, _, err = finish(proc)
        print(f"{node} killed: the orchestrator exited {time.monotonic() - t0:.2f} s after the kill")
    finally:
        if proc.poll() is None:
            kill_tree(proc)
    assert code == 1 and node in err.splitlines()[-1], err[-3000:]
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "failed" and node in run["error"] and run["where"]["phase"] == "contact"
    codes = run["exit_codes"]
    assert codes.pop(node) == -signal.SIGKILL and set(codes.values()) == {0}, run["exit_codes"]
    check_bag_up_to(out, run)


def test_a_killed_recorder_loses_at_most_its_flush_queue_and_stop_and_recover_finishes_the_bag(tmp_path):
    """kill -9 of the recorder: the run stops naming it; the unfinished bag is not readable, and
    impedance_cell recover makes it a finished bag that holds every step up to the last flush of what the
    recorder had taken."""
    proc, out = start_run(tmp_path)
    try:
        wait_for_line(proc, "phase contact")
        time.sleep(1.0)
        os.kill(child_pid(proc.pid, "recorder"), signal.SIGKILL)
        code, _, err = finish(proc)
    finally:
        if proc.poll() is None:
            kill_tree(proc)
    assert code == 1 and "recorder" in err.splitlines()[-1], err[-3000:]
    run = json.loads((out / "run.json").read_text())
    assert not (out / "metadata.yaml").exists()
    rec = support.cli("recover", out)
    assert rec.returncode == 0, rec.stderr
    check_bag_up_to(out, run, whole=False)
    stamps, _, _ = bag_joint_states(out)
    lost = sim_final_time(out) - stamps[-1]  # sim seconds the simulator stepped that the recovered bag lacks
    print(f"recorder killed: the recovered bag ends {lost:.3f} s of sim time before the simulator stopped")
    # what a kill -9 may lose: the chunk written since the last flush (flush_period, 0.5 s wall: at most 0.5 s
    # of sim time, lockstep being slower than real time here), what the recorder had not taken from its queues
    # (1000 messages a topic: 1.0 s of /joint_states) and what the simulator stepped until the stop reached it
    # (the orchestrator polls its nodes every 0.1 s; 0.5 s allowed)
    assert 0.0 <= lost <= 0.5 + 1.0 + 0.5


@pytest.mark.parametrize("case", ["missing", "malformed"])
def test_a_node_failing_at_start_up_stops_the_cell_with_its_own_message(tmp_path, case):
    """A parameter file of the learner missing or malformed: the learner's own one-line message in the
    orchestrator's error, exit code 2, every other node stopped (exit 0), no trial run."""
    import shutil

    from impedance_learning.share import config_dir

    params = tmp_path / "params"
    shutil.copytree(config_dir(), params, ignore=shutil.ignore_patterns("scenarios", "*.urdf"))
    if case == "missing":
        (params / "learner_node.yaml").unlink()
    else:
        (params / "learner_node.yaml").write_text("learner:\n  ros__parameters: [unclosed\n")
    out = tmp_path / "run"
    proc = support.cli("run", "--scenario", "smoke", "--out", out, "--params-dir", params)
    last = proc.stderr.strip().splitlines()[-1]
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert "learner exited with code 2 during start-up: learner_node: cannot start" in last
    assert "Couldn't parse params file" in last and "Traceback" not in proc.stderr
    run = json.loads((out / "run.json").read_text())
    codes = run["exit_codes"]
    assert run["status"] == "failed" and codes.pop("learner") == 2 and set(codes.values()) == {0}
    assert [t["phase"] for t in run["trials"]] == ["before_learning"]  # the in-process baseline only


def test_a_killed_process_tree_leaves_a_bag_that_recover_finishes(tmp_path):
    """kill -9 of the orchestrator and every node at once (a power cut, an OOM kill of the session): the
    bag on disk is unfinished, no run.json is written; recover makes it readable by rosbags, one
    /joint_states per step up to the recorder's last flush."""
    proc, out = start_run(tmp_path)
    try:
        wait_for_line(proc, "phase contact")
        time.sleep(1.0)
        children = [child_pid(proc.pid, exe) for exe in ("sim_node", "controller_node", "learner_node",
                                                          "env_id_node", "recorder")]
        for pid in children + [proc.pid]:  # (the orchestrator last: its death would stop the nodes cleanly)
            os.kill(pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            kill_tree(proc)
    assert not (out / "metadata.yaml").exists() and not (out / "run.json").exists()
    rec = support.cli("recover", out)
    assert rec.returncode == 0, rec.stderr
    stamps, q, _ = bag_joint_states(out)
    assert len(stamps) > 1000 and np.allclose(np.diff(stamps), 1e-3, atol=1e-9) and np.all(np.isfinite(q))
    print(f"process tree killed: recovered {len(stamps)} steps, up to sim time {stamps[-1]:.3f} s")


def test_without_its_learner_the_controller_goes_on_with_the_last_weights(tmp_path):
    """No learner on the graph (started without it, as after a crash when nobody stops the cell): in
    lockstep the controller waits weight_timeout (5 s) for the due weights, then goes on with the ones it
    has, counted and warned; the run completes and the arm stays finite and in its workspace."""
    scenario = tmp_path / "short.yaml"
    scenario.write_text("name: short\nseed: 1\ncircle: {period: 2.0}\n"
                        "phases:\n  - {kind: free_motion, trials: 1, min_trials: 1}\n")
    out = tmp_path / "run"
    proc = support.cli("run", "--scenario", scenario, "--out", out, "--nodes", "sim,controller,env_id,recorder")
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = json.loads((out / "run.json").read_text())
    ctl = next(d for name, d in run["diagnostics"].items() if name.startswith("controller"))
    assert ctl["values"]["weight_timeouts"] == "1" and int(ctl["values"]["late_weight_steps"]) > 1000
    assert ctl["level"] == 1 and "weight_timeouts=1" in ctl["message"]
    assert "going on with the last weights" in (out / "logs" / "controller.log").read_text()
    stamps, q, qdot = bag_joint_states(out)
    assert len(stamps) >= 2000 and np.all(np.isfinite(q)) and np.abs(qdot).max() < 10.0
    sim = next(d for name, d in run["diagnostics"].items() if name.startswith("sim"))
    assert sim["values"]["safety_trips"] == "0"


@pytest.mark.alone
@pytest.mark.parametrize("mode, node, exe", [("realtime", "controller", "controller_node"),
                                             ("lockstep", "sim", "sim_node")])
def test_a_stopped_node_stalls_the_run_which_stops_naming_it(tmp_path, mode, node, exe):
    """SIGSTOP of a node during contact learning (real time: the controller, the simulator goes on in its
    safe stop; lockstep: the simulator, sim time stops): with --stall-timeout 4 the orchestrator stops the
    cell within 4 s and some, saying which node is silent; exit code 1, run.json failed with that reason,
    every node exits 0 (the stopped one is continued to handle its SIGINT), the bag finished."""
    stall = 4.0
    proc, out = start_run(tmp_path, "--stall-timeout", str(stall), *(("--realtime",) if mode == "realtime" else ()))
    try:
        wait_for_line(proc, "phase contact")
        time.sleep(1.0)
        os.kill(child_pid(proc.pid, exe), signal.SIGSTOP)
        t0 = time.monotonic()
        code, _, err = finish(proc)
        took = time.monotonic() - t0
        print(f"{mode}, {node} stopped: the orchestrator exited {took:.2f} s after the SIGSTOP")
    finally:
        if proc.poll() is None:
            kill_tree(proc)
    said = f"stalled: {node} silent for"
    assert code == 1 and said in err.splitlines()[-1], err[-3000:]
    assert took < stall + 15.0  # the watch, then the nodes' stop (SIGINT and their grace)
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "failed" and said in run["error"] and run["where"]["phase"] == "contact"
    assert set(run["exit_codes"].values()) == {0}, run["exit_codes"]
    stamps, _, _ = bag_joint_states(out)  # the bag is finished: readable
    assert len(stamps) > 1000 and stamps[-1] >= run["where"]["sim_time_s"] - 1.5
