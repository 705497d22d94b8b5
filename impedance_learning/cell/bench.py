"""``impedance_cell bench``: steps per second of the full contact-learning loop, in one process.

The loop measured is the one of the contact phase: simulator (surface environment), impedance law with
PCN/VCN/FCN forward passes, F_c-hat (linear model + EIN), and learning of FCN and EIN and the virtual
trajectory at every step. A free-motion trial first trains PCN/VCN (not timed).
"""

from __future__ import annotations

import time

from impedance_learning.core.controller import Mode
from sim_node.physics import EnvironmentKind

from . import scenario as scenarios
from .experiment import Cell


def contact_loop_rate(scenario_name: str = "contact", seconds: float | None = None, repeats: int = 3) -> dict:
    """Best and median steps/s over ``repeats`` contact trials of ``seconds`` simulated seconds."""
    sc = scenarios.load(scenario_name)
    cell = Cell(sc)
    cell.run_motion(Mode.TRACK, cell.circle, cell.circle.period)
    cell.learner.learn_tracking = False
    cell.sim.set_environment(EnvironmentKind.SURFACE)
    seconds = seconds or cell.circle.period
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        log = cell.run_motion(Mode.CONTACT, cell.circle, seconds, key="contact")
        rates.append(log.n / (time.perf_counter() - t0))
    rates.sort()
    return {"steps": log.n, "contact_steps": int(log.contact.sum()), "best_steps_per_s": rates[-1],
            "median_steps_per_s": rates[len(rates) // 2], "real_time_factor_at_1kHz": rates[len(rates) // 2] / 1000.0}


def main(repeats: int = 3) -> int:
    r = contact_loop_rate(repeats=repeats)
    print(f"in-process contact-learning loop: {r['median_steps_per_s']:.0f} steps/s median, "
          f"{r['best_steps_per_s']:.0f} best, over {r['steps']} steps per run ({r['contact_steps']} in contact); "
          f"{r['real_time_factor_at_1kHz']:.2f}x real time at 1 kHz")
    return 0
