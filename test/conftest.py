"""The suite's isolation and honesty (its helpers are support.py).

- **ROS domains**: every test module, and every test, runs in a ROS domain of its own, reserved through
  ros/domains.py (flock: no other test, worker or run on this machine holds it) and set as ROS_DOMAIN_ID
  while it runs; discovery stays on this machine. A fixture or test that starts a cell reserves one of its
  own besides (support.reserved_domain). Nothing one test leaves behind can reach another.
- **No process left**: every process the tests start carries RUN_TOKEN_VAR in its environment; at the end
  of each module, and of the run, one still alive (10 s after the module's last fixture went) fails the
  module's last test, is named and killed.
- **A failed fixture is an error**, never an expected failure: pytest would count a strict xfail's failed
  set-up as xfailed.
- **Markers**: ``alone`` (timing-sensitive: scripts/test.sh runs these after the others, one at a time),
  ``cell`` (starts a cell or a whole scenario run). scripts/test.sh hands each xdist worker whole modules
  (``--dist loadfile``: a module fixture is made once), the long ones (SCHEDULE) first. (xdist 3.8's
  ``xdist_group`` is inert under pytest 9.2: it renames ``item._nodeid``, which pytest 9 no longer reads.)
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
import uuid

# first: the package pins the numeric kernels before numpy loads (impedance_learning/portable.py)
import impedance_learning  # noqa: F401
import pytest

import support

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

# modules that start cells, longest first (measured with `scripts/test.sh`'s slowest list): xdist hands each
# worker whole modules in collection order, so the long ones start first and the short ones fill in
SCHEDULE = ("test_orchestrator", "test_faults", "test_hosts", "test_reproduction", "test_secure", "test_sweep",
            "test_cluster")
LEAK_GRACE_S = 10.0


def pytest_configure(config):
    config.addinivalue_line("markers", "alone: timing-sensitive; run after the others, with nothing beside it")
    config.addinivalue_line("markers", "cell: starts a cell or a whole scenario run (minutes of CPU)")
    # this process's token (an xdist worker replaces the one it inherited): its tests' processes carry it
    os.environ[support.RUN_TOKEN_VAR] = f"{os.getpid()}-{uuid.uuid4().hex[:12]}"
    # A shell without job control starts a background command (`scripts/test.sh &`, nohup) with SIGINT and
    # SIGQUIT ignored, and an ignored signal stays ignored across exec: every node a test starts would then
    # ignore the SIGINT that stops it. The suite tests stopping, so it puts the defaults back first.
    inherited = support.ignored_signals(os.getpid()) & {signal.SIGINT, signal.SIGTERM, signal.SIGQUIT}
    if inherited:
        for s in inherited:
            signal.signal(s, signal.default_int_handler if s == signal.SIGINT else signal.SIG_DFL)
        print(f"conftest: this pytest process ({os.getpid()}) started with "
              f"{sorted(signal.Signals(s).name for s in inherited)} ignored; put back to the defaults",
              file=sys.stderr, flush=True)
    if getattr(config.option, "numprocesses", None) and not hasattr(config, "workerinput"):
        _warm_the_compiled_law()  # (the xdist controller, before it starts its workers)


def _warm_the_compiled_law() -> None:
    """Compile the controller's step and the learners' pieces into numba's caches once, before the xdist
    workers start: otherwise each worker, and each node the first cells start, compiles them cold at the
    same time in a fresh clone (26 s of CPU each here), on two CPUs. Two processes, at once: the source
    tree's copy (what the tests and the CLI import) and the installed one (what the ros2-run executables
    import; skipped where the package is not installed)."""
    import subprocess

    code = ("import impedance_learning.core.step_kernel; from impedance_learning.core.learner import compile_pieces; "
            "compile_pieces()")
    installed = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    procs = [subprocess.Popen([sys.executable, "-c", code], cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True)
             for cwd, env in ((support.REPO, None), ("/", installed))]
    t0 = time.monotonic()
    errors = [p.communicate(timeout=900)[1] for p in procs]
    if procs[0].returncode:
        print(f"conftest: compiling the law failed: {errors[0].strip()[-300:]}", file=sys.stderr, flush=True)
    print(f"conftest: the compiled law in numba's caches ({time.monotonic() - t0:.1f} s)", file=sys.stderr, flush=True)


def pytest_collection_modifyitems(config, items):
    """The modules of SCHEDULE first, in its order; the others after, in their own order."""
    def rank(item):
        module = item.module.__name__ if item.module is not None else ""
        return SCHEDULE.index(module) if module in SCHEDULE else len(SCHEDULE)

    items.sort(key=rank)  # (stable: each module keeps its tests' order)


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    """A set-up that raised is an error even under xfail (pytest's skipping plugin would report a strict
    xfail whose fixture failed as xfailed: a paper run that failed would pass as the expected misses)."""
    report = yield
    if call.when == "setup" and call.excinfo is not None and hasattr(report, "wasxfail"):
        report.outcome = "failed"
        del report.wasxfail
    return report


def leftovers() -> dict[int, str]:
    """The processes this session's tests started that still run after LEAK_GRACE_S; killed."""
    token = os.environ[support.RUN_TOKEN_VAR]
    end = time.monotonic() + LEAK_GRACE_S
    while (left := support.started_by(token)) and time.monotonic() < end:
        time.sleep(0.1)
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return left


@contextlib.contextmanager
def signals_kept(who: str):
    """What the tests' processes inherit from this one stays as it was: the signals its main thread blocks
    and those it ignores (a child started with SIGINT blocked or ignored never stops on it). ``who``
    changed them: it fails, and they are put back."""
    pid = os.getpid()
    blocked, ignored = support.blocked_signals(pid), support.ignored_signals(pid)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:  # (put back also when the test or fixture failed otherwise)
        now_blocked, now_ignored = support.blocked_signals(pid), support.ignored_signals(pid)
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        for s in now_ignored - ignored:
            signal.signal(s, handlers.get(s, signal.SIG_DFL))
    if (now_blocked, now_ignored) == (blocked, ignored):
        return

    def names(sigs):
        return sorted(signal.Signals(s).name for s in sigs)

    pytest.fail(f"{who} left this process's signals changed (its children inherit them): blocked "
                f"{names(blocked)} -> {names(now_blocked)}, ignored {names(ignored)} -> {names(now_ignored)}; "
                "put back", pytrace=False)


def _fail_on(left: dict[int, str], where: str) -> None:
    if left:
        pytest.fail(f"{where} left {len(left)} process(es) running (killed now): "
                    + "; ".join(f"{pid} {cmd[:200]}" for pid, cmd in left.items()), pytrace=False)


@pytest.fixture(scope="session", autouse=True)
def session_isolation():
    """Nothing the run started outlives it; the shared runs leave the signals as they were."""
    with signals_kept("a session fixture"):
        yield
    _fail_on(leftovers(), "the test run")


@pytest.fixture(scope="module", autouse=True)
def module_isolation(request):
    """The module's own ROS domain (its module-scoped fixtures run in it); nothing it started outlives it."""
    with signals_kept(f"{request.module.__name__}'s fixtures"):
        with support.reserved_domain() as domain, support.default_domain(domain):
            yield domain
            left = leftovers()
        _fail_on(left, f"{request.module.__name__}")


@pytest.fixture(autouse=True)
def test_domain():
    """The test's own ROS domain: what its probes and the processes it starts join, unless told otherwise."""
    with support.reserved_domain() as domain, support.default_domain(domain):
        yield domain


@pytest.fixture(autouse=True)
def signal_state():
    """The test leaves this process's signals as it found them (:func:`signals_kept`)."""
    with signals_kept("the test"):
        yield


# -- runs that several tests (and both xdist workers) share: each is made once per test run ----------------

@pytest.fixture(scope="session")
def smoke_in_process(tmp_path_factory):
    """The smoke scenario in-process on its own (the paper's, every-step) schedule: its summary."""
    from impedance_learning.experiment import scenario as sc

    return support.shared(tmp_path_factory, "smoke_in_process", lambda d: support.in_process_trials(sc.load("smoke")))


@pytest.fixture(scope="session")
def smoke_on_the_graph_schedule(tmp_path_factory):
    """The smoke scenario in-process on the graph's schedule, with its bag: the summary and ``out_dir``."""
    from impedance_learning.experiment import scenario as sc

    def compute(directory):
        s = support.on_the_graph_schedule(sc.load("smoke"))
        return dict(support.in_process_trials(s, share=False, recorder_dir=directory / "bag"),
                    out_dir=str(directory / "bag"))

    return support.shared(tmp_path_factory, "smoke_graph_schedule", compute)


@pytest.fixture(scope="session")
def tiny_on_the_graph_schedule(tmp_path_factory):
    """support.TINY in-process on the graph's schedule: its summary and the scenario file."""
    from impedance_learning.experiment import scenario as sc

    def compute(directory):
        path = support.scenario_file(directory, support.TINY)
        s = support.on_the_graph_schedule(sc.load(str(path)))
        return dict(support.in_process_trials(s, share=False), scenario_path=str(path))

    return support.shared(tmp_path_factory, "tiny_graph_schedule", compute)


@pytest.fixture(scope="session")
def paper_and_varied_start(tmp_path_factory):
    """``impedance_cell run --in-process`` of `paper` and of `varied_start` (seed 1), started together (a
    process each: two CPUs): {scenario: run.json with its out_dir}."""
    import json

    def compute(directory):
        outs = {name: directory / name for name in ("paper", "varied_start")}
        procs = {name: support.start_cli("run", "--in-process", "--scenario", name, "--no-record", "--out", out)
                 for name, out in outs.items()}
        try:
            done = {name: support.finish(proc) for name, proc in procs.items()}
        finally:
            for proc in procs.values():
                if proc.poll() is None:
                    proc.kill()
        for name, (code, _, err) in done.items():
            assert code == 0, f"{name}: {err[-2000:]}"
        return {name: dict(json.loads((out / "run.json").read_text()), out_dir=str(out)) for name, out in outs.items()}

    return support.shared(tmp_path_factory, "paper_and_varied_start", compute)
