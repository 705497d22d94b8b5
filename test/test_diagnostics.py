"""Tests of impedance_learning/ros/diagnostics.py's ThrottledLog: each kind of line at most once a period."""

from impedance_learning.ros import diagnostics
from impedance_learning.ros.diagnostics import ThrottledLog


class Logger:
    def __init__(self):
        self.lines = []

    def warning(self, message):
        self.lines.append(("warning", message))

    def error(self, message):
        self.lines.append(("error", message))


def test_a_kind_of_line_is_logged_once_per_period_and_the_rest_counted(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(diagnostics.time, "monotonic", lambda: now[0])
    logger = Logger()
    log = ThrottledLog(logger, period_s=1.0)
    assert log("warning", "a", "a 1") and not log("warning", "a", "a 2")
    assert log("error", "b", "b 1")  # another kind: its own period
    now[0] += 0.999
    assert not log("warning", "a", "a 3")
    now[0] += 0.002
    assert log("warning", "a", "a 4")
    assert logger.lines == [("warning", "a 1"), ("error", "b 1"), ("warning", "a 4")]
    assert log.suppressed == 2


def test_the_first_line_of_a_kind_is_logged_at_once_even_at_time_0(monkeypatch):
    monkeypatch.setattr(diagnostics.time, "monotonic", lambda: 0.0)
    logger = Logger()
    assert ThrottledLog(logger)("warning", "a", "first")
    assert logger.lines == [("warning", "first")]
