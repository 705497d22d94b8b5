"""What a real-time cell's late commands do to the method, in-process (``python -m impedance_learning.bench.holds``).

In real time the simulator steps on its deadlines: when the controller's answer to a state comes after the
next deadline, the simulator applies the last command it has once more (nodes/sim.py ``realtime_tick``,
counted as ``held_commands``). This runs a scenario in-process (experiment/runner.py, lockstep, the given
learning schedule) with the simulator doing that on a fraction of one phase's steps, drawn at random (its
own seed): the controller sees every state and its tau_k for a held step k is computed, sampled and
learned as usual, but the simulator applies tau_{k-1} instead, as on the graph when an answer is late by
less than a period. ``--late-command`` chooses what the simulator applies then: ``hold`` (tau_{k-1}, the
node's behaviour) or ``extrapolate`` (2 tau_{k-1} - tau_{k-2}, a first-order hold; what the simulator's
``late_command`` parameter of that name does). Prints every trial of the phase, and the phase's figures.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

import impedance_learning  # noqa: F401  (first: the package's numeric kernels, portable.py)

LATE_COMMANDS = ("hold", "extrapolate", "skip")


class LateCommands:
    """``InProcessCell.actuate``: on a drawn fraction of the steps of phase ``kind``, the torque a late
    command leaves the simulator with (``policy``) instead of tau_k."""

    def __init__(self, fraction: float, kind: str, policy: str, seed: int):
        self.fraction, self.kind, self.policy = fraction, kind, policy
        self.rng = np.random.default_rng(seed)
        self.phases: list[str] = []  # InProcessCell.drive's on_phase
        self.applied: list[np.ndarray] = []  # the last two torques applied
        self.late = 0
        self.steps = 0

    def __call__(self, k: int, tau: np.ndarray) -> list[np.ndarray]:
        late = (bool(self.phases) and self.phases[-1] == self.kind and len(self.applied) == 2
                and self.rng.random() < self.fraction)
        if self.phases and self.phases[-1] == self.kind:
            self.steps += 1
        if late and self.policy == "skip":  # tau_k for two steps; the controller never sees the state between
            self.late += 1
            self.applied = [np.array(tau)] * 2
            return [tau, tau]
        if late:
            self.late += 1
            prev, last = self.applied
            tau = last.copy() if self.policy == "hold" else 2.0 * last - prev
        self.applied = [self.applied[-1], np.array(tau)] if self.applied else [np.array(tau)]
        return [tau]


def run(scenario: str, seed: int | None, schedule: dict, fraction: float, kind: str, policy: str,
        hold_seed: int) -> tuple[list[dict], LateCommands]:
    """The scenario's trials (metrics dicts) with late commands on ``fraction`` of phase ``kind``'s steps."""
    from impedance_learning.experiment import scenario as scenarios
    from impedance_learning.experiment.program import scenario_program
    from impedance_learning.experiment.runner import InProcessCell

    sc = scenarios.load(scenario, seed)
    if schedule:
        sc = sc.replace("schedule", **schedule)
    cell = InProcessCell(sc)
    late = LateCommands(fraction, kind, policy, hold_seed)
    cell.actuate = late
    trials: list[dict] = []
    cell.drive(scenario_program(cell.side, sc.phases), lambda done: trials.append(done.metrics),
               on_phase=late.phases.append)
    return trials, late


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m impedance_learning.bench.holds", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="crank")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--fraction", type=float, default=0.0045, help="of the phase's steps (default: 0.45 %%)")
    ap.add_argument("--phase", default="crank", help="the phase whose commands come late (default: crank)")
    ap.add_argument("--late-command", choices=LATE_COMMANDS, default="hold")
    ap.add_argument("--hold-seed", type=int, default=0)
    for key, default in (("batch", 10), ("delay", 20), ("env_batch", 10), ("env_delay", 20)):
        ap.add_argument(f"--{key.replace('_', '-')}", type=int, default=default,
                        help=f"learning schedule (default {default}: REALTIME_SCHEDULE)")
    a = ap.parse_args(argv)
    if not 0.0 <= a.fraction <= 1.0:
        print(f"--fraction: must be in [0, 1], got {a.fraction}", file=sys.stderr)
        return 2
    schedule = {"batch": a.batch, "delay": a.delay, "env_batch": a.env_batch, "env_delay": a.env_delay}
    trials, late = run(a.scenario, a.seed, schedule, a.fraction, a.phase, a.late_command, a.hold_seed)
    print(f"{a.scenario}: {late.late} of {late.steps} {a.phase} steps late ({a.late_command}), schedule {schedule}")
    for m in trials:
        if m["phase"] == a.phase:
            print(f"  trial {m['trial']:2d}: rms tracking {m['rms_tracking_error'] * 1e3:6.2f} mm, "
                  f"rms force error {m.get('rms_force_error') or float('nan'):.3f} N, "
                  f"peak force {m.get('peak_force') or float('nan'):.2f} N")
    return 0


if __name__ == "__main__":
    sys.exit(main())
