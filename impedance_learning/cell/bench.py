"""``impedance_cell bench``: steps per second of the full contact-learning loop, in one process.

The loop measured is the one of the contact phase: simulator (surface environment), impedance law with
PCN/VCN/FCN forward passes, F_c-hat (linear model + EIN), and learning of FCN and EIN and the virtual
trajectory at every step. A free-motion trial first trains PCN/VCN (not timed).
"""

from __future__ import annotations

import time

from impedance_learning.core.controller import Mode
from impedance_learning.core.trajectory import LineTrajectory
from sim_node.physics import EnvironmentKind

from . import scenario as scenarios
from .experiment import Cell


def contact_loop_rate(scenario_name: str = "contact", seconds: float | None = None, repeats: int = 3) -> dict:
    """Best and median steps/s over ``repeats`` contact trials of ``seconds`` simulated seconds."""
    sc = scenarios.load(scenario_name)
    cell = Cell(sc)
    cell.run_motion(Mode.TRACK, cell.circle, cell.circle.period)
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


def sliding_contact_rate(scenario_name: str = "contact", seconds: float = 4.0, repeats: int = 3) -> dict:
    """Steps/s when every step is in contact with the force loop on (the worst case): the end-point slides
    along the surface, 5 mm below it as planned, across the model switch."""
    sc = scenarios.load(scenario_name)
    cell = Cell(sc)
    cell.run_motion(Mode.TRACK, cell.circle, cell.circle.period)
    y = cell.surface_cfg.y_surface
    start = cell.sim.end_point()[0]
    a, b = (-0.14, y + 0.002), (-0.14, y - 0.005)
    cell.run_motion(Mode.TRACK, LineTrajectory(tuple(start), a, 2.0), 2.0, learn=False)
    cell.sim.set_environment(EnvironmentKind.SURFACE)
    cell.run_motion(Mode.CONTACT, LineTrajectory(a, b, 0.5), 0.5, key="descend")
    rates, contact = [], []
    for i in range(repeats):
        c, d = ((-0.14, b[1]), (-0.06, b[1])) if i % 2 == 0 else ((-0.06, b[1]), (-0.14, b[1]))
        t0 = time.perf_counter()
        log = cell.run_motion(Mode.CONTACT, LineTrajectory(c, d, seconds), seconds, key=f"slide{i % 2}")
        rates.append(log.n / (time.perf_counter() - t0))
        contact.append(float(log.force_active.mean()))
    rates.sort()
    return {"steps": log.n, "force_loop_fraction": min(contact), "median_steps_per_s": rates[len(rates) // 2],
            "best_steps_per_s": rates[-1]}


def main(repeats: int = 3) -> int:
    r = contact_loop_rate(repeats=repeats)
    print(f"in-process contact trial (circle, surface, all learning on): {r['median_steps_per_s']:.0f} steps/s "
          f"median, {r['best_steps_per_s']:.0f} best, over {r['steps']} steps per run "
          f"({r['contact_steps']} in contact); {r['real_time_factor_at_1kHz']:.2f}x real time at 1 kHz")
    s = sliding_contact_rate(repeats=repeats)
    print(f"in-process sliding contact (every step in contact, force loop on "
          f"{100 * s['force_loop_fraction']:.0f} %): {s['median_steps_per_s']:.0f} steps/s median, "
          f"{s['best_steps_per_s']:.0f} best, over {s['steps']} steps per run")
    return 0
