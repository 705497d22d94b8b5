"""The suite's own rules (conftest.py, support.py), each shown on a small inner test run (pytester) or
directly: a leaked process fails the run, a failed fixture is never an expected failure, every module and
test has a ROS domain of its own, a capability CI expects is not skipped."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import support

pytest_plugins = ["pytester"]
HERE = Path(__file__).parent


@pytest.fixture
def inner(pytester):
    """A pytester directory with this suite's conftest.py and support.py."""
    shutil.copy(HERE / "conftest.py", pytester.path / "conftest.py")
    shutil.copy(HERE / "support.py", pytester.path / "support.py")
    return pytester


# an inner test whose child must end on SIGINT (-2); its module imports signal, subprocess and sys
CHILD_STOPS_ON_SIGINT = """
        def {name}():
            child = subprocess.Popen([sys.executable, "-c", "import time; print('up', flush=True); time.sleep(60)"],
                                     stdout=subprocess.PIPE, text=True)
            assert child.stdout.readline() == "up\\n"
            child.send_signal(signal.SIGINT)
            assert child.wait(timeout=30) == -signal.SIGINT
        """


def run_inner(pytester, *args):
    # (a process of its own: the inner run's conftest sets this process's variables otherwise)
    return pytester.runpytest_subprocess("-p", "no:cacheprovider", *args)


def test_a_process_a_module_leaves_running_fails_the_run_and_is_killed(inner, tmp_path):
    """A test that starts `sleep 600` and forgets it: the module's last test errors naming the process,
    and the process is gone after the run."""
    pidfile = tmp_path / "pid"
    inner.makepyfile(test_leaks=f"""
        import subprocess
        from pathlib import Path

        def test_forgets_a_process():
            proc = subprocess.Popen(["sleep", "600"])
            Path({str(pidfile)!r}).write_text(str(proc.pid))

        def test_after_it():
            pass
        """)
    result = run_inner(inner)
    result.assert_outcomes(passed=2, errors=1)
    result.stdout.fnmatch_lines(["*test_leaks left 1 process(es) running (killed now): * sleep 600*"])
    assert not support.running(int(pidfile.read_text()))


def test_a_test_that_leaves_sigint_blocked_fails_and_the_next_ones_child_stops_on_sigint(inner):
    """A test that blocks SIGINT in the (worker) process and returns: it errors naming the change, and the
    next test's child, which would inherit the blocked SIGINT, ends on SIGINT (-2)."""
    inner.makepyfile(test_signals="""
        import signal, subprocess, sys, time

        def test_blocks_sigint():
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})

        """ + CHILD_STOPS_ON_SIGINT.format(name="test_after_it"))
    result = run_inner(inner)
    result.assert_outcomes(passed=2, errors=1)
    result.stdout.re_match_lines([r".*the test left this process's signals changed.*: blocked \[\] -> \['SIGINT'\],.*"])


def test_a_suite_started_with_sigint_ignored_still_stops_its_children_on_sigint(inner):
    """pytest started as a background command of a shell without job control (SIGINT and SIGQUIT ignored,
    as `scripts/test.sh &` does): conftest puts the defaults back and says so, so a test's child stops on
    SIGINT (-2) and no test sees its signals changed."""
    inner.makepyfile(test_child="""
        import signal, subprocess, sys

        """ + CHILD_STOPS_ON_SIGINT.format(name="test_a_child_stops_on_sigint"))
    proc = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", str(inner.path)],
                          cwd=inner.path, capture_output=True, text=True, timeout=120,
                          preexec_fn=lambda: [signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGQUIT)])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 passed" in proc.stdout
    assert "started with ['SIGINT', 'SIGQUIT'] ignored; put back to the defaults" in proc.stderr


def test_a_run_that_leaves_nothing_passes(inner):
    """The control: a test whose process ends before the module does passes without an error."""
    inner.makepyfile(test_clean="""
        import subprocess

        def test_waits_for_its_process():
            subprocess.run(["sleep", "0.1"], check=True)
        """)
    run_inner(inner).assert_outcomes(passed=1)


def test_a_strict_xfail_whose_fixture_fails_is_an_error(inner):
    """A fixture that raises AssertionError (a failed run) under a strict xfail with raises=AssertionError:
    an error, not an expected failure; the same failure in the test itself stays xfailed."""
    inner.makepyfile(test_xfail="""
        import pytest

        @pytest.fixture
        def failed_run():
            assert False, "the run failed"

        @pytest.mark.xfail(strict=True, raises=AssertionError, reason="missed")
        def test_a_missed_target(failed_run):
            assert False

        @pytest.mark.xfail(strict=True, raises=AssertionError, reason="missed")
        def test_a_missed_target_of_a_good_run():
            assert False
        """)
    run_inner(inner).assert_outcomes(errors=1, xfailed=1)


def test_every_module_and_test_has_a_domain_of_its_own_held_while_it_runs(inner):
    """Two modules, two tests each: the module domains and the test domains are all different, each
    set as ROS_DOMAIN_ID while its module or test runs, and locked (ros/domains.py) meanwhile."""
    body = """
        import fcntl, os
        import pytest
        from impedance_learning.ros.domains import DEFAULT_LOCK_DIR

        SEEN = []

        @pytest.fixture(scope="module")
        def module_domain():
            return os.environ["ROS_DOMAIN_ID"]

        def held(domain):
            with open(DEFAULT_LOCK_DIR / f"{domain}.lock", "rb") as f:
                try:
                    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    return True
                fcntl.flock(f, fcntl.LOCK_UN)
                return False

        @pytest.mark.parametrize("k", [1, 2])
        def test_domains(module_domain, k):
            mine = os.environ["ROS_DOMAIN_ID"]
            assert held(mine) and held(module_domain) and mine != module_domain
            with open(os.environ["DOMAINS_FILE"], "a") as f:
                f.write(f"{module_domain} {mine}\\n")
        """
    inner.makepyfile(test_one=body, test_two=body)
    record = inner.path / "domains.txt"
    os.environ["DOMAINS_FILE"] = str(record)
    try:
        run_inner(inner).assert_outcomes(passed=4)
    finally:
        del os.environ["DOMAINS_FILE"]
    pairs = [line.split() for line in record.read_text().splitlines()]
    modules = {m for m, _ in pairs}
    tests = [t for _, t in pairs]
    assert len(modules) == 2 and len(set(tests)) == 4 and not modules & set(tests), pairs


@pytest.mark.parametrize("expected", [False, True])
def test_a_missing_capability_skips_unless_the_run_expects_it(monkeypatch, expected):
    """require(): a capability this machine lacks skips the test with the reason, or fails it where the
    run expects the capability (IMPEDANCE_TEST_REQUIRE, set by .ci/run); one it has lets the test go on."""
    monkeypatch.setitem(support.CAPABILITIES, "fifo", lambda: "no SCHED_FIFO here (a stand-in)")
    monkeypatch.setitem(support.CAPABILITIES, "netns", lambda: "")
    monkeypatch.setenv(support.REQUIRE_VAR, "fifo,netns" if expected else "netns")
    support.require("netns")  # there: goes on
    with pytest.raises(pytest.fail.Exception if expected else pytest.skip.Exception, match="no SCHED_FIFO here"):
        support.require("fifo")


def test_ci_expects_every_capability_the_suite_has():
    """.ci/run sets IMPEDANCE_TEST_REQUIRE to every capability the suite has (SCHED_FIFO, network namespaces,
    Node.js with Foxglove's client): in CI they must not skip."""
    text = (support.REPO / ".ci" / "run").read_text()
    line = next(ln for ln in text.splitlines() if f"{support.REQUIRE_VAR}=" in ln)
    assert set(line.split("=", 1)[1].split(",")) == set(support.CAPABILITIES) == {"fifo", "netns", "node"}


def test_no_test_module_imports_another():
    """Test modules share helpers through support.py (and graph_probe.py, ros_reference.py), never by
    importing one another."""
    offenders = []
    for path in sorted(HERE.glob("test_*.py")):
        for number, line in enumerate(path.read_text().splitlines(), 1):
            words = line.split()
            if len(words) >= 2 and words[0] in ("import", "from") and words[1].startswith("test_"):
                offenders.append(f"{path.name}:{number}: {line.strip()}")
    assert not offenders, offenders


def test_shared_runs_are_made_once_and_loaded_by_the_others(tmp_path_factory, tmp_path):
    """support.shared: the first caller computes (in a directory of its own), later callers load the
    result without computing."""
    calls = []

    def compute(directory):
        calls.append(directory)
        (directory / "made").write_text("x")
        return {"value": 42}

    name = f"probe_{os.getpid()}_{tmp_path.name}"
    assert support.shared(tmp_path_factory, name, compute) == {"value": 42}
    assert support.shared(tmp_path_factory, name, compute) == {"value": 42}
    assert len(calls) == 1 and (calls[0] / "made").is_file()


def test_the_blocked_signals_of_a_process_are_read_from_proc():
    """support.blocked_signals: a child that blocks SIGUSR1 shows it, and not SIGUSR2."""
    code = ("import signal, sys; signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGUSR1}); "
            "print('ok', flush=True); sys.stdin.read()")
    proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ok"
        import signal

        held = support.blocked_signals(proc.pid)
        assert signal.SIGUSR1 in held and signal.SIGUSR2 not in held, held
    finally:
        proc.communicate("", timeout=30)
