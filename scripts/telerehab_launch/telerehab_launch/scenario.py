"""Scenario files: standard ROS 2 parameter files plus a ``telerehab`` launcher section.

A scenario is ``config/<name>.yaml`` of this package (or any path to such a file). Each
top-level key is a node name with ``ros__parameters``; ``/**`` holds parameters every node
shares; ``telerehab`` lists the nodes to start. Overrides (command-line options, ``--set``)
are applied on top and the merged file is what the nodes load.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path


from telerehab_common.param_file import ParamFileError, dump_params, parse_params, read_param_file
from telerehab_common.spec import flatten, resolve

__all__ = ["Scenario", "ScenarioError", "scenario_dir", "available", "load", "parse_set"]

GLOBAL = "/**"
LAUNCHER = "telerehab"


class ScenarioError(ValueError):
    """Unknown or malformed scenario (message is one line)."""


def scenario_dir() -> Path:
    """The installed scenario folder (share/telerehab_launch/config), else the source one."""
    here = Path(__file__).resolve().parent.parent / "config"
    try:
        from ament_index_python.packages import get_package_share_directory
        shared = Path(get_package_share_directory("telerehab_launch")) / "config"
        if shared.is_dir():
            return shared
    except Exception:  # not installed in an ament prefix: use the source tree
        pass
    return here


def available() -> dict[str, Path]:
    return {p.stem: p for p in sorted(scenario_dir().glob("*.yaml"))}


def _unflatten(flat: dict) -> dict:
    tree: dict = {}
    for name, value in flat.items():
        parts = name.split(".")
        node = tree
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return tree


@dataclass
class Scenario:
    name: str
    path: Path
    launcher: dict
    nodes: list[str]
    shared: dict                       # flat parameters of /**
    params: dict[str, dict]            # node -> flat parameters
    overrides: list[str] = field(default_factory=list)

    @property
    def description(self) -> str:
        return str(self.launcher.get("description", ""))

    def values_for(self, node: str) -> dict:
        """Flat parameters a node receives: /** first, then its own section."""
        out = dict(self.shared)
        out.update(self.params.get(node, {}))
        return out

    def set(self, node: str, name: str, value) -> None:
        if node == GLOBAL:
            self.shared[name] = value
            return
        if node not in self.nodes:
            raise ScenarioError(f"--set: node '{node}' is not part of scenario '{self.name}' "
                                f"(nodes: {', '.join(self.nodes)})")
        self.params.setdefault(node, {})[name] = value

    def get(self, node: str, name: str, default=None):
        return self.values_for(node).get(name, default)

    def validate(self, specs: dict) -> dict[str, dict]:
        """Check every node's parameters against its spec table; returns resolved values."""
        out = {}
        for node in self.nodes:
            table = specs[node]
            known = {s.name for s in table}
            values = {k: v for k, v in self.values_for(node).items()
                      if k in known or k not in self.shared}
            out[node] = resolve(table, values, owner=node, strict=True)
        return out

    def retype(self, typed: dict[str, dict]) -> None:
        """Write the checked values ``typed`` (node -> resolved values, validate's) back
        over what was given, so that the file the nodes load has each value in the type
        they declare (an integer given for a double: ``2`` is written ``2.0``; rcl would
        type it INTEGER and the node's DOUBLE declaration would refuse it). A /** value is
        retyped when every node that reads it reads it alike."""
        for node, section in self.params.items():
            for name in section:
                if name in typed.get(node, {}):
                    section[name] = typed[node][name]
        for name in self.shared:
            seen = {repr(values[name]) for node, values in typed.items()
                    if name in values and name not in self.params.get(node, {})}
            if len(seen) == 1:
                self.shared[name] = next(values[name] for node, values in typed.items()
                                         if name in values
                                         and name not in self.params.get(node, {}))

    def to_yaml(self) -> str:
        doc = {LAUNCHER: {"ros__parameters": copy.deepcopy(self.launcher)},
               GLOBAL: {"ros__parameters": _unflatten(self.shared)}}
        for node in self.nodes:
            doc[node] = {"ros__parameters": _unflatten(self.params.get(node, {}))}
        return dump_params(doc, sort_keys=False, default_flow_style=None, width=100)


def load(name_or_path: str) -> Scenario:
    """Load a scenario by name (see :func:`available`) or by path."""
    path = Path(name_or_path)
    if not (path.suffix in (".yaml", ".yml") and path.is_file()):
        table = available()
        if name_or_path not in table:
            raise ScenarioError(f"unknown scenario '{name_or_path}' "
                                f"(available: {', '.join(table) or 'none'})")
        path = table[name_or_path]
    try:
        doc = read_param_file(path)           # typed as rcl types it (1e-3 is a double)
    except ParamFileError as exc:
        raise ScenarioError(str(exc)) from None
    except OSError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ScenarioError(f"{path}: cannot read scenario: {first}") from exc
    if not isinstance(doc, dict):
        raise ScenarioError(f"{path}: not a ROS 2 parameter file (expected a mapping)")
    sections = {}
    for key, body in doc.items():
        if not isinstance(body, dict) or not isinstance(body.get("ros__parameters"), dict):
            raise ScenarioError(f"{path}: section '{key}' has no 'ros__parameters' mapping")
        sections[key] = body["ros__parameters"]
    launcher = sections.pop(LAUNCHER, None)
    if launcher is None or not isinstance(launcher.get("nodes"), list):
        raise ScenarioError(f"{path}: missing '{LAUNCHER}: ros__parameters: nodes: [...]'")
    shared = flatten(sections.pop(GLOBAL, {}))
    nodes = [str(n) for n in launcher["nodes"]]
    extra = sorted(set(sections) - set(nodes))
    if extra:
        raise ScenarioError(f"{path}: section '{extra[0]}' is not in the node list")
    return Scenario(path.stem, path, launcher, nodes, shared,
                    {n: flatten(sections.get(n, {})) for n in nodes})


def parse_set(text: str) -> tuple[str, str, object]:
    """'NODE.PARAM:=VALUE' -> (node, param, value); VALUE is typed as rcl types a
    ``-p NAME:=VALUE`` (telerehab_common.param_file: 1e-3 is a double, also in a list)."""
    if ":=" not in text:
        raise ScenarioError(f"--set '{text}': expected NODE.PARAM:=VALUE")
    lhs, rhs = text.split(":=", 1)
    if lhs.startswith(GLOBAL + "."):
        node, param = GLOBAL, lhs[len(GLOBAL) + 1:]
    elif "." in lhs:
        node, param = lhs.split(".", 1)
    else:
        raise ScenarioError(f"--set '{text}': expected NODE.PARAM:=VALUE")
    if not node or not param:
        raise ScenarioError(f"--set '{text}': expected NODE.PARAM:=VALUE")
    try:
        value = parse_params(rhs, "--set") if rhs.strip() else ""
    except ParamFileError as exc:
        raise ScenarioError(f"--set '{text}': {str(exc).split(': ', 1)[-1]}") from None
    return node, param, value
