"""Tests of nodes/controller.py's step selection (``try_step``, ``catch_up``), without ROS: the node's
methods on a stand-in that records which states the program is run on and which are answered."""

import time
from types import SimpleNamespace

import numpy as np
import pytest

from impedance_learning.nodes.controller import ControllerNode

DT_NS = 1_000_000
CATCH_UP_STATES = 2


def stand_in(wait_for_weights: bool = False, catch_up_states: int = CATCH_UP_STATES):
    """A controller with no ROS: step() records (k, stamp, answered) and counts the step as advance does."""
    c = SimpleNamespace(done=False, _waiting=None, _js={}, _wrench={}, _answer_ns=0, _quiet=False,
                        _last_cmd=None, wait_for_weights=wait_for_weights, catch_up_states=catch_up_states, ran=[],
                        dt_ns=DT_NS, _js_wall={}, _step_cost_ns=0,
                        counters={"steps": 0, "repeated_states": 0, "resent_commands": 0, "caught_up_states": 0,
                                  "skipped_states": 0})
    c.catch_up = lambda behind: ControllerNode.catch_up(c, behind)
    c.catch_up_budget = lambda ns, missed: ControllerNode.catch_up_budget(c, ns, missed)

    def step(k, m):
        c.ran.append((k, c._answer_ns, not c._quiet))
        c.counters["steps"] += 1
    c.step = step
    return c


def queue(c, *steps):
    for s in steps:
        c._js[s * DT_NS] = (np.full(4, float(s)), np.zeros(4))
        c._js_wall[s * DT_NS] = time.monotonic_ns()
        c._wrench[s * DT_NS] = np.zeros(3)


def test_a_late_real_time_controller_runs_its_program_on_the_states_it_missed_and_answers_the_newest():
    c = stand_in()
    queue(c, 1)
    ControllerNode.try_step(c, 1 * DT_NS)
    queue(c, 2, 3)  # the controller was late: two states queued at its next look
    ControllerNode.try_step(c, 3 * DT_NS)
    assert c.ran == [(0, 1 * DT_NS, True), (1, 2 * DT_NS, False), (2, 3 * DT_NS, True)]
    assert c.counters["caught_up_states"] == 1 and c.counters["skipped_states"] == 0
    assert not c._js and not c._wrench


def test_states_further_behind_than_the_catch_up_limit_are_skipped_and_counted():
    c = stand_in()
    queue(c, 1)
    ControllerNode.try_step(c, 1 * DT_NS)
    behind = CATCH_UP_STATES + 3
    queue(c, *range(2, 2 + behind + 1))
    newest = 1 + behind + 1
    ControllerNode.try_step(c, newest * DT_NS)
    stamps = [ns // DT_NS for _, ns, _ in c.ran[1:]]
    assert stamps == list(range(newest - CATCH_UP_STATES, newest + 1))  # the last CATCH_UP_STATES, then it
    assert [answered for _, _, answered in c.ran[1:]] == [False] * CATCH_UP_STATES + [True]
    assert c.counters["skipped_states"] == behind - CATCH_UP_STATES


@pytest.mark.parametrize("cost_us, caught", [(100, 2), (300, 2), (400, 1), (600, 0)])
def test_a_controller_catches_up_only_with_what_leaves_the_newest_answer_in_time(cost_us, caught):
    """At a recent cost per answer of cost_us (and a 1 ms period), the missed states the program still runs
    on are those that fit in the period besides the newest's answer; the rest are skipped."""
    c = stand_in(catch_up_states=5)
    queue(c, 1)
    ControllerNode.try_step(c, 1 * DT_NS)
    c._step_cost_ns = cost_us * 1000
    queue(c, 2, 3, 4)
    ControllerNode.try_step(c, 4 * DT_NS)
    assert c.counters["caught_up_states"] == caught and c.counters["skipped_states"] == 2 - caught
    assert c.ran[-1][1] == 4 * DT_NS and c.ran[-1][2]


def test_with_catch_up_states_0_a_late_controller_answers_the_newest_only():
    c = stand_in(catch_up_states=0)
    queue(c, 1)
    ControllerNode.try_step(c, 1 * DT_NS)
    queue(c, 2, 3)
    ControllerNode.try_step(c, 3 * DT_NS)
    assert [ns // DT_NS for _, ns, _ in c.ran] == [1, 3]
    assert c.counters["caught_up_states"] == 0 and c.counters["skipped_states"] == 1


def test_lockstep_never_catches_up():
    c = stand_in(wait_for_weights=True)
    queue(c, 1)
    ControllerNode.try_step(c, 1 * DT_NS)
    queue(c, 2, 3)
    ControllerNode.try_step(c, 3 * DT_NS)
    assert [ns // DT_NS for _, ns, _ in c.ran] == [1, 3]
    assert c.counters["caught_up_states"] == 0


def test_the_first_state_is_answered_without_catching_up():
    """Before the first answer nothing is caught up with (the program starts at the newest state)."""
    c = stand_in()
    queue(c, 1, 2)
    ControllerNode.try_step(c, 2 * DT_NS)
    assert c.ran == [(0, 2 * DT_NS, True)]
