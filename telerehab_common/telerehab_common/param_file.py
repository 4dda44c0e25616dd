"""ROS 2 parameter files read the way rcl reads them (rcl_yaml_param_parser), not as YAML 1.1.

The nodes get their parameters through ``--params-file``, which rcl parses: libyaml for
the structure and its own rule for each scalar, in this order:

* quoted ('...' or "...") is a string;
* ``y Y yes Yes YES true True TRUE on On ON`` is true, ``n N no ... off Off OFF`` false;
* what C's ``strtol(text, 0)`` reads whole is an integer (``0x1f`` hex, ``017`` octal);
  out of int64 range it is not;
* what ``strtod`` reads whole is a double: ``1e-3``, ``.5``, ``1.0e+3``, ``08``, ``inf``,
  ``nan``, and YAML's ``.inf``/``-.inf``/``.nan``; out of double range it is not;
* anything else is a string (``null``, ``~``, ``1_000``, ``1:30``).

PyYAML's YAML 1.1 resolver differs in places (``1e-3`` is a string, ``1_000`` and ``1:30``
integers, ``null`` None, ``017`` 15), so the launcher's in-process engines and ``telerehab
score`` would read another value than the nodes. ``read_param_file`` gives rcl's value,
and refuses what rcl refuses, with the file and line: a file that is not UTF-8 text, a key
given twice in one mapping (rcl would take the last one silently), an empty value, a sequence whose
items are of different types (``[1, 2.5]``), a sequence inside a sequence or a mapping
inside one, an alias (``*name``), a non-scalar key. An empty sequence (no type) is refused
as well: rcl leaves such a parameter without a value, which a node cannot declare.
``dump_params`` writes a document back so that rcl reads every value as it was (a string
that rcl would read as a number or a bool is quoted).
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import yaml

__all__ = ["ParamFileError", "read_param_file", "parse_params", "scalar_value", "dump_params"]

_TRUE = frozenset("Y y yes Yes YES true True TRUE on On ON".split())
_FALSE = frozenset("N n no No NO false False FALSE off Off OFF".split())
_SPECIAL = {f"{sign}.{word}": value for sign in ("", "+", "-")
            for word, value in (("inf", math.inf), ("Inf", math.inf), ("INF", math.inf))
            } | {".nan": math.nan, ".NaN": math.nan, ".NAN": math.nan}
_SPECIAL = {k: (-v if k.startswith("-") else v) for k, v in _SPECIAL.items()}
# C's isspace: strtol and strtod skip it before the number
_WS = r"[ \t\n\v\f\r]*"
_STRTOL = re.compile(rf"^{_WS}([-+]?)(?:0[xX]([0-9a-fA-F]+)|(0[0-7]*)|([1-9][0-9]*))$")
_STRTOD_DEC = re.compile(rf"^{_WS}[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?$")
_STRTOD_HEX = re.compile(rf"^{_WS}([-+]?)(0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)"
                         r"(?:[pP][-+]?[0-9]+)?)$")
_STRTOD_WORD = re.compile(rf"^{_WS}([-+]?)(inf|infinity|nan(?:\([0-9A-Za-z_]*\))?)$",
                          re.IGNORECASE)
_INT64 = (-2 ** 63, 2 ** 63 - 1)


class ParamFileError(ValueError):
    """A parameter file rcl would refuse (the message is one line: file, line, reason)."""


def _strtol(text: str):
    m = _STRTOL.match(text)
    if m is None:
        return None
    sign, hexa, octal, dec = m.groups()
    value = int(hexa, 16) if hexa else int(octal, 8) if octal else int(dec)
    value = -value if sign == "-" else value
    return value if _INT64[0] <= value <= _INT64[1] else None      # ERANGE: not an int


def _strtod(text: str):
    if _STRTOD_DEC.match(text):
        value = float(text)
        digits = re.sub(r"[eE].*$", "", text)
        if math.isinf(value) or (value == 0.0 and re.search(r"[1-9]", digits)):
            return None                                               # ERANGE
        return value
    m = _STRTOD_HEX.match(text)
    if m:
        body = m.group(2)
        value = float.fromhex(body if re.search(r"[pP]", body) else body + "p0")
        return None if math.isinf(value) else (-value if m.group(1) == "-" else value)
    m = _STRTOD_WORD.match(text)
    if m:
        value = math.nan if m.group(2).lower().startswith("nan") else math.inf
        return -value if m.group(1) == "-" else value
    return None


def scalar_value(text: str, quoted: bool = False):
    """The value rcl gives the scalar ``text`` (``quoted``: written in quotes)."""
    if quoted:
        return text
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    value = _strtol(text)
    if value is not None:
        return value
    if text in _SPECIAL:
        return _SPECIAL[text]
    value = _strtod(text)
    return text if value is None else value


def _kind(value) -> str:
    return ("bool" if isinstance(value, bool) else "integer" if isinstance(value, int)
            else "double" if isinstance(value, float) else "string")


class _Reader:
    def __init__(self, where: str):
        self.where = where

    def fail(self, node, text: str):
        raise ParamFileError(f"{self.where}:{node.start_mark.line + 1}: {text}")

    def scalar(self, node):
        if node.style is None and node.value == "":
            self.fail(node, "no value (rcl refuses an empty value; quote it for an "
                            "empty string)")
        return scalar_value(node.value, quoted=node.style in ("'", '"'))

    def value(self, node):
        if isinstance(node, yaml.ScalarNode):
            return self.scalar(node)
        if isinstance(node, yaml.MappingNode):
            return self.mapping(node)
        items, first = [], None
        if not node.value:
            self.fail(node, "an empty sequence has no type (rcl leaves the parameter "
                            "without a value)")
        for item in node.value:
            if not isinstance(item, yaml.ScalarNode):
                what = "a sequence" if isinstance(item, yaml.SequenceNode) else "a mapping"
                self.fail(item, f"{what} inside a sequence is not a parameter value")
            value = self.scalar(item)
            first = first or _kind(value)
            if _kind(value) != first:
                self.fail(item, f"a sequence's items must be of one type: "
                                f"{item.value!r} is {_kind(value)}, the first is {first}")
            items.append(value)
        return items

    def mapping(self, node):
        out, lines = {}, {}
        for key, value in node.value:
            if not isinstance(key, yaml.ScalarNode):
                self.fail(key, "a key must be a plain name")
            if key.style is None and key.value == "":
                self.fail(key, "no key")
            if key.value in lines:
                self.fail(key, f"'{key.value}' is given twice in one section (lines "
                               f"{lines[key.value]} and {key.start_mark.line + 1}); rcl would "
                               "silently take the last: keep one")
            lines[key.value] = key.start_mark.line + 1
            out[key.value] = self.value(value)
        return out


def parse_params(text: str, where: str = "<string>"):
    """The document of a parameter file's ``text`` as rcl types it (``where`` names it in
    errors)."""
    try:
        for event in yaml.parse(text):
            if isinstance(event, yaml.AliasEvent):
                raise ParamFileError(f"{where}:{event.start_mark.line + 1}: an alias "
                                     f"(*{event.anchor}): rcl does not support aliasing")
        node = yaml.compose(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = f":{mark.line + 1}" if mark is not None else ""
        raise ParamFileError(f"{where}{line}: not YAML: {exc.problem or exc.context}") from None
    except yaml.YAMLError as exc:
        raise ParamFileError(f"{where}: not YAML: {exc}") from None
    if node is None:
        return None
    return _Reader(where).value(node)


def read_param_file(path) -> object:
    """The document of the parameter file at ``path`` as rcl types it; OSError if it
    cannot be read, ParamFileError if rcl would refuse it."""
    path = Path(path)
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParamFileError(f"{path}: not a parameter file: not UTF-8 text (byte "
                             f"{data[exc.start]:#04x} at offset {exc.start}; a binary file, or "
                             "another encoding such as Latin-1: save it as UTF-8)") from None
    return parse_params(text, str(path))


class _Dumper(yaml.SafeDumper):
    """safe_dump that quotes a string rcl would read as something else."""


def _str(dumper, text: str):
    style = "'" if scalar_value(text) != text or text == "" or text != text.strip() else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", text, style=style)


_Dumper.add_representer(str, _str)


def dump_params(doc, **options) -> str:
    """``yaml.safe_dump`` of ``doc`` that rcl reads back to the same values."""
    return yaml.dump(doc, Dumper=_Dumper, **options)
