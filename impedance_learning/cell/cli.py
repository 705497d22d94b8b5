"""``impedance_cell``: the command line of the cell. Argument parsing only; the work is in plain functions."""

from __future__ import annotations

import argparse
import sys

from impedance_learning.core.errors import ConfigError, ImpedanceError, ModelError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="impedance_cell",
                                     description="On-line impedance learning cell (PCN, VCN, FCN, EIN).")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scenario and write run.json")
    run.add_argument("--in-process", action="store_true",
                     help="run simulator, controller and learners in this one process")
    run.add_argument("--scenario", required=True, help="scenario name (config/scenarios/NAME.yaml) or YAML path")
    run.add_argument("--out", default=None, help="output directory (default: runs/<scenario>-<UTC time>)")
    run.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    run.add_argument("--quiet", action="store_true", help="do not print the per-trial table")
    run.add_argument("--nodes", default=None, help="graph: start only these nodes (comma-separated: "
                     "sim,controller,learner,env_id), the others run elsewhere on the same domain")
    run.add_argument("--batch", type=int, default=1, help="graph: steps per batch of samples (N)")
    run.add_argument("--delay", type=int, default=1, help="graph: steps before learned weights are used (D)")
    bench = sub.add_parser("bench", help="steps per second of the in-process contact-learning loop")
    bench.add_argument("--repeats", type=int, default=3, help="contact trials to time (default 3)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "run":
        from .run import run_command

        try:
            nodes = None if args.nodes is None else [n.strip() for n in args.nodes.split(",") if n.strip()]
            return run_command(args.scenario, args.out, args.seed, quiet=args.quiet, graph=not args.in_process,
                               nodes=nodes, batch=args.batch, delay=args.delay)
        except (ConfigError, ModelError) as exc:
            print(f"impedance_cell run: bad scenario or configuration: {exc}", file=sys.stderr)
            return 2
        except ImpedanceError as exc:
            print(f"impedance_cell run: failed: {exc}", file=sys.stderr)
            return 1
    if args.command == "bench":
        from .bench import main as bench_main

        return bench_main(args.repeats)
    return 2


if __name__ == "__main__":
    sys.exit(main())
