"""The reference written from the declarations: the nodes' parameter files (config/<executable>.yaml) and
the tables of docs/interfaces.md (topics, recording profiles, services, parameters, scenario keys).

``python -m impedance_learning.ros.reference --write`` rewrites them in the source tree; ``--check`` (and
test_reference.py) says which differ from what the declarations give. The prose of docs/interfaces.md
stays as written: only the parts between ``<!-- BEGIN name -->`` and ``<!-- END name -->`` are generated.
"""

from __future__ import annotations

import argparse
import re
import sys
import textwrap
from pathlib import Path

from impedance_learning.core.settings import plain, settings_of
from impedance_learning.executables import NODES
from impedance_learning.share import SOURCE_ROOT

from .interfaces import DEFAULT_RECORD_PROFILE, RECORD_PROFILES, SERVICES, TOPICS, recorded
from .parameters import PARAMETERS

WIDTH = 110
NODE_TITLES = {"sim": "the simulator", "controller": "the controller", "learner": "the learner",
               "env_id": "the environment-identification", "recorder": "the recorder"}


def _yaml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '""' if value == "" else value
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_yaml_value(v) for v in value) + "]"
    return repr(value)


def _constraint(p) -> str:
    parts = []
    if p.range is not None:
        lo, hi = p.range
        parts.append(f"range [{lo}, {hi}]" if isinstance(p.default, int) else f"range [{lo:g}, {hi:g}]")
    if p.choices is not None:
        parts.append("one of " + ", ".join(p.choices))
    if p.read_only:
        parts.append("read-only")
    return "; ".join(parts)


def parameter_file(node: str) -> str:
    """The text of config/<executable>.yaml: every parameter of ``node`` at its default, described."""
    exe = next(e for e, n in NODES.items() if n.name == node)
    lines = [f"# Parameters of {NODE_TITLES[node]} node (/{node}), each at its declared default:",
             f"#   ros2 run impedance_learning {exe} --ros-args --params-file config/{exe}.yaml",
             "# Written from impedance_learning/ros/parameters.py (change a default there) by",
             "#   python -m impedance_learning.ros.reference --write",
             f"{node}:", "  ros__parameters:"]
    for p in PARAMETERS[node]:
        note = p.description + (f" ({_constraint(p)})" if _constraint(p) else "")
        lines += textwrap.wrap(note, WIDTH - 6, initial_indent="    # ", subsequent_indent="    #   ")
        lines.append(f"    {p.name}: {_yaml_value(p.default)}")
    return "\n".join(lines) + "\n"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _qos_text(q) -> str:
    rel = "best effort" if q.reliability.name == "BEST_EFFORT" else "reliable"
    dur = ", transient local" if q.durability.name == "TRANSIENT_LOCAL" else ""
    return f"{rel}{dur}, keep last {q.depth}"


def topics_table() -> str:
    rows = ["| topic | type | publisher | QoS (offered; the cell's subscribers) | when | meaning | recorded in |",
            "|---|---|---|---|---|---|---|"]
    for t in TOPICS:
        qos = _qos_text(t.qos)
        if t.subscriber_qos is not None:
            qos += f" ({', '.join(t.subscribers)}: {_qos_text(t.subscriber_qos)})"
        rows.append(f"| `{t.name}` | {t.type} | {t.publisher} | {qos} | {_cell(t.period)} | {_cell(t.meaning)} | "
                    f"{', '.join(t.recorded_in)} |")
    return "\n".join(rows) + "\n"


def record_profiles_table() -> str:
    rows = ["| profile (`impedance_cell run --record`, the recorder's `profile`) | bag | the cell's topics it leaves out |",
            "|---|---|---|"]
    for name, what in RECORD_PROFILES.items():
        left_out = [f"`{t.name}`" for t in TOPICS if not recorded(name, t.name)]
        shown = "every one" if len(left_out) == len(TOPICS) else ", ".join(left_out) or "none"
        default = " (default)" if name == DEFAULT_RECORD_PROFILE else ""
        rows.append(f"| `{name}`{default} | {_cell(what)} | {shown} |")
    return "\n".join(rows) + "\n"


def services_table() -> str:
    rows = ["| service | type | server | meaning |", "|---|---|---|---|"]
    for s in SERVICES:
        rows.append(f"| `{s.name}` | {s.type} | {s.server} | {_cell(s.meaning)} |")
    rows.append("| `/<node>/get_parameters`, `set_parameters`, `list_parameters`, `describe_parameters`, ... | "
                "rcl_interfaces | every node | the standard parameter services |")
    return "\n".join(rows) + "\n"


def parameters_table() -> str:
    rows = ["| node | parameter | default | constraints | meaning |", "|---|---|---|---|---|"]
    for node, params in PARAMETERS.items():
        for p in params:
            rows.append(f"| {node} | `{p.name}` | `{_yaml_value(p.default)}` | {_constraint(p)} | "
                        f"{_cell(p.description)} |")
    return "\n".join(rows) + "\n"


def scenario_table() -> str:
    from impedance_learning.experiment.scenario import SECTIONS, CellConfig, Phase

    rows = ["| key | default | unit | bounds | meaning | declared in |", "|---|---|---|---|---|---|"]

    def add(prefix: str, cls) -> None:
        where = f"`{cls.__module__.replace('impedance_learning.', '')}.{cls.__name__}`"
        for s in settings_of(cls):
            rows.append(f"| `{prefix}{s.name}` | `{_yaml_value(plain(s.default))}` | {s.unit} | {s.bounds()} | "
                        f"{_cell(s.doc)} | {where} |")

    add("", CellConfig)
    for name, cls in SECTIONS.items():
        add(f"{name}.", cls)
    add("phases[i].", Phase)
    return "\n".join(rows) + "\n"


GENERATED = {"topics": topics_table, "record_profiles": record_profiles_table, "services": services_table,
             "parameters": parameters_table, "scenario": scenario_table}
INTERFACES_MD = Path("docs") / "interfaces.md"


def fill(text: str) -> str:
    """``text`` with every generated part replaced by what the declarations give."""
    for name, make in GENERATED.items():
        pattern = re.compile(rf"(<!-- BEGIN {name} -->\n).*?(<!-- END {name} -->)", re.S)
        if not pattern.search(text):
            raise ValueError(f"{INTERFACES_MD} has no part '{name}' (<!-- BEGIN {name} --> ... <!-- END {name} -->)")
        text = pattern.sub(lambda m, body=make(): m.group(1) + body + m.group(2), text)
    return text


def expected(root: Path = SOURCE_ROOT) -> dict[Path, str]:
    """Every generated file's path (relative to ``root``) and the text it must have."""
    out = {Path("config") / f"{exe}.yaml": parameter_file(n.name) for exe, n in NODES.items()}
    out[INTERFACES_MD] = fill((root / INTERFACES_MD).read_text())
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="rewrite the files in the source tree")
    parser.add_argument("--check", action="store_true", help="exit 1 if a file differs")
    args = parser.parse_args(argv)
    stale = []
    for rel, text in expected().items():
        path = SOURCE_ROOT / rel
        if not path.is_file() or path.read_text() != text:
            stale.append(rel)
            if args.write:
                path.write_text(text)
    for rel in stale:
        print(f"{'wrote' if args.write else 'differs'}: {rel}")
    return 1 if stale and not args.write else 0


if __name__ == "__main__":
    sys.exit(main())
