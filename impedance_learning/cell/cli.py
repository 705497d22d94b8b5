"""``impedance_cell``: the command line of the cell (argument parsing only; the work lives elsewhere)."""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="impedance_cell", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scenario")
    run.add_argument("--in-process", action="store_true", help="run the whole cell in this process")
    run.add_argument("--scenario", required=True, help="scenario name (config/scenarios) or YAML path")
    run.add_argument("--out", default=None, help="output directory (default runs/<scenario>-<time>)")
    run.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    sub.add_parser("bench", help="print steps per second of the contact-learning loop")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    print(f"impedance_cell {args.command}: not wired yet", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
