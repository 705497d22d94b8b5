"""A probe of the crank's drift (docs/method.md, "Crank: no drift"), not part of the cell: the crank trials run
on a crank geometry set by hand after the estimation, with the refit of deviation 10 off, so that one error at
a time can be put into the crank model (eqs. 46-47) and into the desired circle.

    .venv/bin/python scripts/probe_geometry.py [--scenario crank] [--seed 1] WHERE ERROR

WHERE: ``centre`` (the true radius, the centre ERROR mm off along x, in the model and in the circle),
``radius`` (the true centre, the radius ERROR mm off, in both), ``radius-model`` (the radius error in the
crank model only; the desired circle on the true radius), ``radius-circle`` (in the desired circle only).
It patches the package at run time (the estimator's result and the program's two constructors), in-process,
and prints each crank trial's radial force error, tracking error and the crank EIN's weight norm.
"""

from __future__ import annotations

import argparse

import numpy as np

from impedance_learning.core import crank as crank_mod
from impedance_learning.experiment import program as prog
from impedance_learning.experiment import scenario as scenarios
from impedance_learning.experiment.runner import run_scenario


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("where", choices=("centre", "radius", "radius-model", "radius-circle"))
    ap.add_argument("error", type=float, help="the geometry error [mm]")
    ap.add_argument("--scenario", default="crank")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    sc = scenarios.load(args.scenario, seed=args.seed).replace("estimation", refine=False)
    truth = sc.true_crank
    center, radius = np.asarray(truth.center, dtype=float), float(truth.radius)
    d = args.error * 1e-3
    model_c = center + ([d, 0.0] if args.where == "centre" else [0.0, 0.0])
    model_r = radius + (d if args.where in ("radius", "radius-model") else 0.0)
    circle_r = radius + (d if args.where in ("radius", "radius-circle") else 0.0)

    observe = crank_mod.CrankCenterEstimator.observe

    def set_geometry(self, X, Xdot):
        got = observe(self, X, Xdot)
        if got:  # every estimate is replaced: the crank trials start on the geometry set here
            self.center, self.radius = model_c.copy(), model_r
        return got

    circle, model = prog.CircleTrajectory, prog.CrankEnvironmentModel
    crank_mod.CrankCenterEstimator.observe = set_geometry
    prog.CircleTrajectory = lambda c, r, start, period: circle(tuple(c), circle_r, start, period)
    prog.CrankEnvironmentModel = lambda c, r, *rest: model(c, model_r, *rest)
    norms = []
    metrics = prog._metrics

    def record(side, phase, trial, log, extra=None):
        if phase == "crank":
            norms.append(float(np.linalg.norm(side.ein_crank.params)))
        return metrics(side, phase, trial, log, extra)

    prog._metrics = record
    out = run_scenario(sc, progress=lambda *a: None)
    crank = [t for t in out["trials"] if t["phase"] == "crank"]
    print(f"{sc.name} seed {args.seed}, {args.where} {args.error:g} mm off")
    print("radial force error [N]", [round(t["rms_force_error"], 3) for t in crank])
    print("tracking error [mm]", [round(t["rms_tracking_error"] * 1e3, 2) for t in crank])
    print("crank EIN weight norm", [round(n, 3) for n in norms])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
