"""The message paths of a Foxglove layout file, checked against the graph's topics and their
types (docs/foxglove/telerehab_layout.json, docs/live_view.md). No ROS.

A layout is the JSON the Foxglove app imports and exports: ``configById`` (each panel's
settings, keyed ``Kind!id``) and ``layout`` (the split tree of those ids). The paths are
Foxglove message paths, of which this reads the part the layout uses: ``/topic``, then
``.field``, ``[index]`` or ``[a:b]`` (the steps after it apply to each element) and
``{field==value}`` filters. A path is good when
its topic is in the graph's table (recorder_topics.GRAPH_TYPES) and each step exists in
the topic's type as the typestore of the bags defines it; a Plot series must end on a
number.
"""
from __future__ import annotations

import json
import re
from collections.abc import Iterator, Mapping
from pathlib import Path

from rosbags.interfaces import Nodetype

from telerehab_common.cdr import PRIMITIVES

__all__ = ["LAYOUT_FILE", "load_layout", "layout_paths", "panel_ids", "check_path",
           "layout_errors"]

# <repo>/telerehab_eval/telerehab_eval/view_layout.py -> <repo>/docs/foxglove/...
LAYOUT_FILE = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "telerehab_layout.json"

_TOPIC = re.compile(r"(/[A-Za-z0-9_/]*[A-Za-z0-9_])")
_STEP = re.compile(r"\.(?P<field>[A-Za-z_]\w*)|\[(?P<index>-?\d+)\]|\[(?P<slice>-?\d*:-?\d*)\]"
                   r"|\{(?P<filter>[A-Za-z_]\w*)\s*==\s*(?P<value>\"[^\"]*\"|'[^']*'|[-\w.]+)\}")
_NUMBERS = frozenset(PRIMITIVES)          # (every primitive of a .msg but string)
# panel settings that name a whole topic
_TOPIC_KEYS = ("topicPath", "topicToRender")


def load_layout(path: str | Path = LAYOUT_FILE) -> dict:
    return json.loads(Path(path).read_text())


def layout_paths(layout: Mapping) -> Iterator[tuple[str, str, bool]]:
    """(panel id, message path, must be a number) of every path the panels name."""
    for panel, config in layout["configById"].items():
        if panel.startswith("Plot!"):
            for series in config.get("paths", []):
                yield panel, series["value"], True
        for key in _TOPIC_KEYS:
            if key in config:
                yield panel, config[key], False


def panel_ids(tree) -> Iterator[str]:
    """The panel ids of the layout's split tree."""
    if isinstance(tree, str):
        yield tree
    elif isinstance(tree, Mapping):
        for side in ("first", "second"):
            yield from panel_ids(tree[side])


def _field(typestore, msgtype: str, name: str):
    """(node type, description) of field ``name`` of ``msgtype``, or None."""
    return dict(typestore.fielddefs[msgtype][1]).get(name)


def check_path(path: str, types: Mapping[str, str], typestore, number: bool = False) -> str | None:
    """Why ``path`` names nothing of the graph, or None when it is good."""
    head = _TOPIC.match(path)
    if head is None:
        return f"{path}: no topic"
    topic, rest = head.group(1), path[head.end():]
    if topic not in types:
        return f"{path}: {topic} is not a topic of the graph"
    node = (Nodetype.NAME, types[topic])        # the type the next step applies to
    while rest:
        step = _STEP.match(rest)
        if step is None:
            return f"{path}: cannot read '{rest}'"
        rest = rest[step.end():]
        kind, desc = node
        if step["field"] or step["filter"]:
            name = step["field"] or step["filter"]
            if step["filter"] and kind in (Nodetype.SEQUENCE, Nodetype.ARRAY):
                kind, desc = desc[0]        # a filter on an array keeps the matching elements
            found = _field(typestore, desc, name) if kind == Nodetype.NAME else None
            if found is None:
                return f"{path}: no field '{name}' there"
            if step["field"]:
                node = found
        else:       # [i] is one element, [a:b] the elements the next steps apply to each
            if kind not in (Nodetype.SEQUENCE, Nodetype.ARRAY):
                what = step["index"] or step["slice"]
                return f"{path}: [{what}] of something that is not an array"
            node = desc[0]
    if number and not (node[0] == Nodetype.BASE and node[1][0] in _NUMBERS):
        return f"{path}: not a number (a plot needs one)"
    return None


def layout_errors(layout: Mapping, types: Mapping[str, str], typestore) -> list[str]:
    """Every path of ``layout`` that names nothing of the graph, and every panel of the tree
    without settings (or settings of no panel in the tree)."""
    errors = [f"{panel}: {why}" for panel, path, number in layout_paths(layout)
              if (why := check_path(path, types, typestore, number))]
    shown, configured = set(panel_ids(layout["layout"])), set(layout["configById"])
    errors += [f"{p}: in the layout but has no settings" for p in sorted(shown - configured)]
    errors += [f"{p}: has settings but is not in the layout" for p in sorted(configured - shown)]
    return errors
