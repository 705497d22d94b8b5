"""One declaration per setting: a dataclass field that carries its default, unit, description and bounds.

The configuration dataclasses of the core and the simulator (learning rates, the circle, the surface, the
crank, ...) declare their fields with :func:`setting`. A scenario file is validated against them and its
defaults are theirs (experiment/scenario.py), and the reference documentation lists them
(docs/interfaces.md): the dataclass is the one place where a setting's name, type, default, range and
meaning are written.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple


def setting(default: Any, doc: str, unit: str = "", low: float | None = None, high: float | None = None,
            above: float | None = None) -> Any:
    """A dataclass field with its default and what a user needs to know of it.

    doc: one line, the paper's symbol and equation where there is one. unit: SI unit ("" for none).
    low / high: inclusive bounds; above: an exclusive lower bound (the value must be greater). A tuple
    default fixes the length; every element obeys the bounds.
    """
    meta = {"doc": doc, "unit": unit, "low": low, "high": high, "above": above}
    return dataclasses.field(default=default, metadata=meta)


class Setting(NamedTuple):
    """A declared field: name, default, doc, unit and bounds (None where there is none)."""

    name: str
    default: Any
    doc: str
    unit: str
    low: float | None
    high: float | None
    above: float | None

    def bounds(self) -> str:
        """The bounds in words ("> 0", "[0, 1]", "" for none)."""
        if self.above is not None:
            text = f"> {self.above:g}"
            return text + (f", <= {self.high:g}" if self.high is not None else "")
        if self.low is not None and self.high is not None:
            return f"[{self.low:g}, {self.high:g}]"
        if self.low is not None:
            return f">= {self.low:g}"
        if self.high is not None:
            return f"<= {self.high:g}"
        return ""

    def check(self, value: Any) -> str:
        """Why ``value`` does not fit this setting (empty if it does): its type is the default's."""
        d = self.default
        if isinstance(d, bool):
            return "" if isinstance(value, bool) else f"must be true or false, got {value!r}"
        if isinstance(d, str):
            return "" if isinstance(value, str) else f"must be a string, got {value!r}"
        if isinstance(d, tuple):
            if not isinstance(value, (list, tuple)) or len(value) != len(d):
                return f"must be a list of {len(d)} numbers, got {value!r}"
            for v in value:
                problem = self._number(v, float)
                if problem:
                    return problem
            return ""
        return self._number(value, int if isinstance(d, int) else float)

    def _number(self, value: Any, kind: type) -> str:
        if isinstance(value, bool) or not isinstance(value, (int, float) if kind is float else int):
            return f"must be {'an integer' if kind is int else 'a number'}, got {value!r}"
        if self.above is not None and not value > self.above:
            return f"must be > {self.above:g}, got {value!r}"
        if self.low is not None and value < self.low:
            return f"must be >= {self.low:g}, got {value!r}"
        if self.high is not None and value > self.high:
            return f"must be <= {self.high:g}, got {value!r}"
        return ""


def settings_of(cls) -> list[Setting]:
    """The declared fields of a configuration dataclass, in declaration order."""
    out = []
    for f in dataclasses.fields(cls):
        if "doc" not in f.metadata:
            continue
        m = f.metadata
        out.append(Setting(f.name, f.default, m["doc"], m["unit"], m["low"], m["high"], m["above"]))
    return out


def plain(value: Any) -> Any:
    """A setting's value as YAML and JSON write it: tuples as lists."""
    return list(value) if isinstance(value, tuple) else value
