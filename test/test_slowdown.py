"""The emulated slow phase (cell/slowdown.py): bursts take the asked fraction of a CPU, and bad values
are refused."""

import os
import random
import subprocess
import time

import pytest

import support

from impedance_learning.bench import slowdown


class FakeClock:
    """perf_counter advancing 1 us per reading; the fake sleep advances it by the time asked."""

    def __init__(self):
        self.now = 0.0

    def clock(self) -> float:
        self.now += 1e-6
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


@pytest.mark.parametrize("fraction", [0.1, 0.25, 0.5])
def test_bursts_take_the_fraction_asked_of_the_time(fraction):
    t = FakeClock()
    busy, elapsed = slowdown.bursts(fraction, 1e-4, 2.0, random.Random(1), clock=t.clock, sleep=t.sleep)
    assert elapsed == pytest.approx(2.0, abs=0.01)
    assert busy / elapsed == pytest.approx(fraction, rel=0.05)  # exponential bursts: 2 s holds thousands


def test_bursts_refuse_a_fraction_outside_zero_to_one():
    for bad in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="fraction"):
            slowdown.bursts(bad, 1e-4, 0.1, random.Random(1))


@pytest.mark.alone
def test_a_real_worker_takes_about_the_fraction_of_its_cpu_and_says_so():
    """A worker taking 30 % of a CPU for 1 s under SCHED_FIFO 99: it took 20-31 % (sleeps overshoot), and
    says so."""

    support.require("fifo")
    cpu = sorted(os.sched_getaffinity(0))[0]
    workers = slowdown.Slowdown(0.3, cpus=[cpu], seconds=1.0).start()
    deadline = time.monotonic() + 20
    while workers.running() and time.monotonic() < deadline:
        time.sleep(0.05)
    (r,) = workers.stop()
    assert "error" not in r, r
    assert r["cpu"] == cpu and r["seconds"] == pytest.approx(1.0, abs=0.2)
    assert 0.2 <= r["taken"] <= 0.31, r  # (sleeps overshoot: somewhat less than asked, never more)
    assert r["policy"] == "SCHED_FIFO 99", r


def test_the_command_refuses_a_bad_fraction_with_exit_code_2():
    proc = support.cli("slowdown", "--fraction", "1.5", "--seconds", "1")
    assert proc.returncode == 2, proc.stderr
    assert "--fraction" in proc.stderr


@pytest.mark.alone
def test_the_command_started_in_the_background_stops_its_workers_on_sigterm():
    """A shell starts a background job with SIGINT ignored: SIGTERM ends the command, which ends its
    workers and prints what each took, exit code 0."""
    import signal

    proc = subprocess.Popen([*support.CLI, "slowdown", "--fraction", "0.2", "--seconds", "600"], stdout=subprocess.PIPE,
                            text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    first = proc.stdout.readline()  # once its workers run
    assert first.startswith("taking 20 % of CPUs"), first
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    assert out.count("took") == len(os.sched_getaffinity(0)), out
    assert "error" not in out, out
    assert not [line for line in subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout.splitlines()
                if "impedance_learning.bench.slowdown" in line and "--fraction 0.2" in line]
