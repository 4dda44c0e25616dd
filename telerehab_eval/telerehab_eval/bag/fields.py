"""Decode only some fields of a CDR message (the rest is stepped over, never built).

``telerehab score`` needs a few fields of each message (a ControllerState's stamp,
position_impedance and two flags, not its twenty arrays): ``FieldDecoder(typestore,
msgtype, fields)`` walks the message's layout from the type definition the bag embeds
(rosbags' ``fielddefs``) with CDR's alignment rules, exactly as rosbags' own deserializer
does (an empty sequence is not aligned), and returns an object with just those top-level
fields, nested messages (a header) decoded whole; a wanted field the type does not have
(a bag recorded before the field existed) is left unset. Types it cannot step over (a sequence or
array of messages before a wanted field) are refused at construction (``ValueError``), and
the caller decodes those messages in full.
"""
from __future__ import annotations

import struct
from types import SimpleNamespace

import numpy as np
from rosbags.typesys.base import Nodetype

__all__ = ["FieldDecoder"]

_SIZE = {"bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2,
         "int32": 4, "uint32": 4, "int64": 8, "uint64": 8, "float32": 4, "float64": 8}
_CODE = {"bool": "?", "byte": "B", "char": "B", "int8": "b", "uint8": "B", "int16": "h",
         "uint16": "H", "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q",
         "float32": "f", "float64": "d"}


class FieldDecoder:
    """``decoder(cdr_bytes)`` -> an object holding ``fields`` of a ``msgtype`` message.

    The walk is generated as one Python function per (type, fields), as rosbags generates
    its deserializers: the alignment and skips are arithmetic in one frame, no call per
    field."""

    def __init__(self, typestore, msgtype: str, fields=None):
        self.typestore = typestore
        self._n = 0
        self.lines: list[str] = []
        self.env = {"NS": SimpleNamespace, "frombuffer": np.frombuffer}
        out = self._message(msgtype, None if fields is None else set(fields), "  ",
                            truncate=True)
        src = "def decode(data):\n  pos = 0\n" + "\n".join(self.lines) + f"\n  return {out}\n"
        exec(compile(src, f"<FieldDecoder {msgtype}>", "exec"), self.env)
        self.source, self._decode = src, self.env["decode"]

    def _var(self) -> str:
        self._n += 1
        return f"v{self._n}"

    def _struct(self, code: str) -> str:
        name = f"S_{code.replace('?', 'bool')}"
        self.env.setdefault(name, struct.Struct("<" + code).unpack_from)
        return name

    def _message(self, msgtype: str, wanted, ind: str, truncate: bool = False) -> str:
        """Lines that read a ``msgtype`` at ``pos`` keeping ``wanted`` (None: every field;
        ``truncate``: stop after the last wanted one); returns the expression of its
        value."""
        if msgtype == "builtin_interfaces/msg/Time":            # every header has one
            v = self._var()
            self.lines += [f"{ind}pos = (pos + 3) & -4",
                           f"{ind}{v} = NS(sec=0, nanosec=0)",
                           f"{ind}{v}.sec, {v}.nanosec = {self._struct('iI')}(data, pos)",
                           f"{ind}pos += 8"]
            return v
        _consts, fields = self.typestore.fielddefs[msgtype]
        names = [name for name, _ in fields]
        if truncate and wanted is not None:     # a field the type lacks (an older bag) stays unset
            present = [names.index(n) for n in wanted if n in names]
            fields = fields[:max(present) + 1] if present else []
        kept = []
        for name, desc in fields:
            keep = wanted is None or name in wanted
            value = self._field(desc, keep, ind)
            if keep:
                kept.append(f"{name}={value}")
        return f"NS({', '.join(kept)})"

    def _field(self, desc, keep: bool, ind: str) -> str | None:
        kind, spec = desc
        v = self._var()
        add = self.lines.append
        if kind == Nodetype.NAME:
            return self._message(spec, None, ind) if keep else self._skip_message(spec, ind)
        if kind == Nodetype.BASE:
            typename = spec[0]
            if typename == "string":
                self._string(ind, "n", f"{v} = " if keep else None)
                return v
            size = _SIZE[typename]
            add(f"{ind}pos = (pos + {size - 1}) & -{size}")
            if keep:
                add(f"{ind}{v} = {self._struct(_CODE[typename])}(data, pos)[0]")
            add(f"{ind}pos += {size}")
            return v
        sub = spec[0]
        if sub[0] != Nodetype.BASE:
            raise ValueError("a sequence or array of messages is not stepped over")
        typename = sub[1][0]
        if kind == Nodetype.ARRAY:
            add(f"{ind}n = {spec[1]}")
        else:                            # a sequence: uint32 count, then the items
            add(f"{ind}pos = (pos + 3) & -4")
            add(f"{ind}n = {self._struct('I')}(data, pos)[0]")
            add(f"{ind}pos += 4")
        if typename == "string":
            add(f"{ind}{v} = []")
            add(f"{ind}for _ in range(n):")
            self._string(ind + "  ", "m", f"{v}.append(" if keep else None)
            return v
        size = _SIZE[typename]
        if kind == Nodetype.ARRAY:
            add(f"{ind}pos = (pos + {size - 1}) & -{size}")
        else:                            # aligned only when there are items (as rosbags)
            add(f"{ind}if n:")
            add(f"{ind}  pos = (pos + {size - 1}) & -{size}")
        if keep:
            dtype = f"DT_{typename}"
            self.env.setdefault(dtype, np.dtype("<" + _CODE[typename]))
            add(f"{ind}{v} = frombuffer(data, dtype={dtype}, count=n, offset=pos)")
        add(f"{ind}pos += {size} * n")
        return v

    def _string(self, ind: str, n: str, into: str | None) -> None:
        """Emit the read of one CDR string (uint32 length with its NUL, then the bytes):
        ``into`` prefixes the decoded value (``"x = "``, ``"xs.append("``), None skips it."""
        add = self.lines.append
        add(f"{ind}pos = (pos + 3) & -4")
        add(f"{ind}{n} = {self._struct('I')}(data, pos)[0]")
        if into is not None:
            close = ")" if into.endswith("(") else ""
            add(f"{ind}{into}bytes(data[pos + 4:pos + 3 + {n}]).decode(){close}")
        add(f"{ind}pos += 4 + {n}")

    def _skip_message(self, msgtype: str, ind: str) -> None:
        if msgtype == "builtin_interfaces/msg/Time":
            self.lines.append(f"{ind}pos = ((pos + 3) & -4) + 8")
        else:
            self._message(msgtype, set(), ind)

    def __call__(self, raw: bytes):
        """The wanted fields of one serialized message (4-byte CDR header, little endian)."""
        if raw[1] != 1:
            raise ValueError("not a little-endian CDR message")
        return self._decode(memoryview(raw)[4:])
