"""How far one rounding moves a run's metrics: the yardstick for "the same behaviour" of a faster step.

A faster step computes the same quantities in another order (compiled loops instead of numpy and
Pinocchio, fused multiply-adds, another inverse): each result changes in its last bit or two. The closed
loop is sensitive to such changes (a contact onset one step later, a learning rate scheduled from a
slightly different E_e), so a scenario's metrics move by far more than 1e-16 through it. This module
measures how far: the scenario run in-process as it is, and once more with the controller's model mass
scaled by one unit in the last place (``model_error.mass_scale`` times 1 + 2^-52, so M-hat and M-hat^-1
change by rounding and nothing else), and prints the largest absolute and relative difference of every
trial metric between the two runs.

A change to the arithmetic of the step keeps the behaviour when its runs differ from the old ones by no
more than this floor (docs/performance.md, "The same behaviour"): a larger difference is a change of the
method, a smaller one cannot be told from rounding.

    python -m impedance_learning.bench.rounding --scenario smoke
"""

from __future__ import annotations

import argparse
import sys

from impedance_learning.experiment import scenario as scenarios
from impedance_learning.experiment.runner import run_scenario

ULP = 2.0 ** -52  # one unit in the last place of 1.0
_SKIP = ("phase", "trial")  # (labels, not measurements)


def differences(a: list[dict], b: list[dict]) -> tuple[float, float, str]:
    """The largest absolute and relative difference between two runs' trial metrics (the same trials,
    metric by metric, element by element), and where the absolute one is ("trial 3 rms_force_error").
    Relative: |x - y| / max(|x|, 1e-12)."""
    if len(a) != len(b):
        raise ValueError(f"the runs have {len(a)} and {len(b)} trials")
    worst_abs, worst_rel, where = 0.0, 0.0, ""
    for i, (ta, tb) in enumerate(zip(a, b)):
        for key in sorted(set(ta) | set(tb)):
            if key in _SKIP:
                continue
            xa, xb = ta.get(key), tb.get(key)
            xs, ys = (xa, xb) if isinstance(xa, list) and isinstance(xb, list) else ([xa], [xb])
            if len(xs) != len(ys):
                raise ValueError(f"trial {i} {key}: {len(xs)} against {len(ys)} values")
            for x, y in zip(xs, ys):
                if x is None or y is None or isinstance(x, (bool, str)):
                    if x != y:
                        return float("inf"), float("inf"), f"trial {i} {key}: {x!r} against {y!r}"
                    continue
                d = abs(float(x) - float(y))
                if d > worst_abs:
                    worst_abs, where = d, f"trial {i} {key}"
                worst_rel = max(worst_rel, d / max(abs(float(x)), 1e-12))
    return worst_abs, worst_rel, where


def perturbed(sc: scenarios.Scenario) -> scenarios.Scenario:
    """The scenario with the controller's model mass scaled by one more unit in the last place."""
    return sc.replace("model_error", mass_scale=sc.model_error.mass_scale * (1.0 + ULP))


def floor(scenario_name: str) -> dict:
    """Both runs of the scenario in-process; their largest differences."""
    sc = scenarios.load(scenario_name)
    quiet = lambda *_: None  # noqa: E731
    a = run_scenario(sc, progress=quiet)["trials"]
    b = run_scenario(perturbed(sc), progress=quiet)["trials"]
    worst_abs, worst_rel, where = differences(a, b)
    return {"scenario": sc.name, "trials": len(a), "max_abs": worst_abs, "max_rel": worst_rel, "where": where}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m impedance_learning.bench.rounding", description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="smoke", help="scenario name or YAML path (default smoke)")
    args = ap.parse_args(argv)
    out = floor(args.scenario)
    print(f"{out['scenario']}: {out['trials']} trials; one rounding of M-hat moves the metrics by at most "
          f"{out['max_abs']:.3g} (absolute, {out['where']}) and {out['max_rel']:.3g} (relative)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
