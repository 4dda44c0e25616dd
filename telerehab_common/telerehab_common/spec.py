"""Declarative parameter tables shared by nodes, launcher and in-process runs. No ROS.

Every tunable of a node is one :class:`ParamSpec`: name, default, description and the
allowed range. The node turns the table into ROS parameters with descriptors
(telerehab_common.ros.ros_params); the launcher checks scenario files and ``--set`` values
against the same table before it starts a process, so a bad value is one clear line.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

__all__ = ["ParamSpec", "ParamError", "check_value", "check_topic", "resolve", "flatten",
           "joint_vector"]


class ParamError(ValueError):
    """A parameter value that does not fit its :class:`ParamSpec` (message is one line)."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: ``kind`` is float, int, bool, str, float[], int[] or str[] (the type
    rcl gives the default, as the node declares it: a list of integers is int[]).

    ``low``/``high`` bound every element of numeric values; ``length`` fixes the array
    length (None: any, checked later against the joint count); ``choices`` restricts
    strings.
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: Sequence[str] | None = None
    length: int | None = None
    read_only: bool = True

    @property
    def kind(self) -> str:
        d = self.default
        if isinstance(d, bool):
            return "bool"
        if isinstance(d, int):
            return "int"
        if isinstance(d, float):
            return "float"
        if isinstance(d, str):
            return "str"
        if isinstance(d, (list, tuple)):
            if d and all(isinstance(x, str) for x in d):
                return "str[]"
            if d and all(isinstance(x, int) and not isinstance(x, bool) for x in d):
                return "int[]"
            return "float[]"
        raise TypeError(f"parameter {self.name}: unsupported default {d!r}")

    def range_text(self) -> str:
        parts = []
        if self.low is not None or self.high is not None:
            lo = "-inf" if self.low is None else f"{self.low:g}"
            hi = "inf" if self.high is None else f"{self.high:g}"
            parts.append(f"[{lo}, {hi}]")
        if self.choices:
            parts.append("one of " + "|".join(self.choices))
        if self.length is not None:
            parts.append(f"{self.length} values")
        return ", ".join(parts)


def _number(spec: ParamSpec, x: Any, where: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ParamError(f"{where}: expected a number, got {x!r}")
    x = float(x)
    if not math.isfinite(x):
        raise ParamError(f"{where}: {x} is not finite")
    if (spec.low is not None and x < spec.low) or (spec.high is not None and x > spec.high):
        raise ParamError(f"{where}: {x:g} is outside {spec.range_text()}")
    return x


def _integer(spec: ParamSpec, x: Any, where: str) -> int:
    if isinstance(x, float) and math.isfinite(x):
        raise ParamError(f"{where}: expected an integer, got {x!r} (an integer parameter: "
                         f"write it without a decimal point{f', {int(x)}' if x.is_integer() else ''})")
    if isinstance(x, bool) or not isinstance(x, int):
        raise ParamError(f"{where}: expected an integer, got {x!r}")
    _number(spec, x, where)
    return int(x)


def check_value(spec: ParamSpec, value: Any, owner: str = "") -> Any:
    """Return ``value`` converted to the spec's kind, or raise :class:`ParamError`: an
    integer given for a double is the double it means (2 -> 2.0, what the node is then
    given: registry.validate), a double given for an integer is refused."""
    where = f"{owner}.{spec.name}" if owner else spec.name
    kind = spec.kind
    if kind == "bool":
        if not isinstance(value, bool):
            raise ParamError(f"{where}: expected true/false, got {value!r}")
        return value
    if kind == "int":
        return _integer(spec, value, where)
    if kind == "float":
        return _number(spec, value, where)
    if kind == "str":
        if not isinstance(value, str):
            raise ParamError(f"{where}: expected a string, got {value!r}")
        if spec.choices and value not in spec.choices:
            raise ParamError(f"{where}: '{value}' is not one of {', '.join(spec.choices)}")
        return value
    if not isinstance(value, (list, tuple)):
        raise ParamError(f"{where}: expected a list, got {value!r}")
    if spec.length is not None and len(value) != spec.length:
        raise ParamError(f"{where}: expected {spec.length} values, got {len(value)}")
    if kind == "str[]":
        if not all(isinstance(x, str) for x in value):
            raise ParamError(f"{where}: expected a list of strings")
        return [str(x) for x in value]
    if kind == "int[]":
        return [_integer(spec, x, f"{where}[{i}]") for i, x in enumerate(value)]
    return [_number(spec, x, f"{where}[{i}]") for i, x in enumerate(value)]


def flatten(tree: dict, prefix: str = "") -> dict:
    """{'a': {'b': 1}} -> {'a.b': 1}, the way ROS 2 parameter files nest names."""
    out = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def resolve(specs: Iterable[ParamSpec], values: dict, owner: str = "",
            strict: bool = True) -> dict:
    """Defaults overlaid with ``values`` (flat names), each checked against its spec.

    With ``strict``, a name that is in ``values`` but has no spec is an error.
    """
    table = {s.name: s for s in specs}
    if strict:
        unknown = sorted(set(values) - set(table))
        if unknown:
            raise ParamError(f"{owner or 'node'}: unknown parameter '{unknown[0]}'"
                             f" (known: {', '.join(sorted(table))})")
    out = {}
    for name, spec in table.items():
        raw = values.get(name, spec.default)
        out[name] = check_value(spec, raw, owner)
    return out


_TOPIC = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$")


def check_topic(name: str, where: str) -> str:
    """``name`` if it is an absolute ROS topic name (/a/b_2), else :class:`ParamError`
    naming ``where`` (what rcl would refuse later, with a traceback in the node)."""
    if not isinstance(name, str) or not _TOPIC.match(name):
        raise ParamError(f"{where}: '{name}' is not an absolute topic name (/name/of_it: "
                         "letters, digits and _, each part not starting with a digit)")
    return name


def joint_vector(values: dict, name: str, n: int):
    """``values[name]`` as a float array of exactly ``n`` entries, or :class:`ParamError`."""
    import numpy as np

    v = np.asarray(values[name], dtype=float)
    if v.shape != (n,):
        raise ParamError(f"{name}: expected {n} values (one per joint), got {v.size}")
    return v
