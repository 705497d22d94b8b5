"""Print the N slowest tests of one or more pytest JUnit XML reports, and each report's time.

``python scripts/slowest_tests.py N REPORT.xml [REPORT.xml ...]`` (scripts/test.sh runs it after its two
passes). A test's time is its set-up, call and tear-down together (pytest's junit_duration_report
"total"): a module fixture's set-up is in the time of the first test that uses it. A report's time is
pytest's own wall time for that pass (with xdist, both workers' tests overlap in it).
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path


def read(path: Path) -> tuple[float, list[tuple[float, str]]]:
    """(the pass's wall time, [(time, test id)]) of one report; (0, []) if it is missing."""
    if not path.is_file():
        return 0.0, []
    root = ET.parse(path).getroot()
    suites = [root] if root.tag == "testsuite" else list(root)
    wall = sum(float(s.get("time", 0.0)) for s in suites)
    tests = []
    for suite in suites:
        for case in suite.iter("testcase"):
            name = f"{case.get('classname', '').replace('.', '/')}.py::{case.get('name')}"
            tests.append((float(case.get("time", 0.0)), name))
    return wall, tests


def main(argv: list[str]) -> int:
    n, paths = int(argv[0]), [Path(p) for p in argv[1:]]
    passes = [(p.stem, *read(p)) for p in paths]
    tests = sorted((t for _, _, ts in passes for t in ts), reverse=True)
    print(f"\n{min(n, len(tests))} slowest tests (set-up, call and tear-down):")
    for seconds, name in tests[:n]:
        print(f"{seconds:8.1f} s  {name}")
    modules: dict[str, float] = {}
    for seconds, name in tests:
        modules[name.split("::")[0]] = modules.get(name.split("::")[0], 0.0) + seconds
    print("\nthe modules' tests, summed:")
    for name, seconds in sorted(modules.items(), key=lambda kv: -kv[1])[:10]:
        print(f"{seconds:8.1f} s  {name}")
    for name, wall, ts in passes:
        print(f"{name} pass: {len(ts)} tests in {wall:.1f} s of pytest time")
    print(f"both passes: {sum(w for _, w, _ in passes):.1f} s of pytest time")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
