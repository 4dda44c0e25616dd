"""Decode only some fields of a CDR message (the rest is stepped over, never built).

``telerehab score`` needs a few fields of each message (a ControllerState's stamp,
position_impedance and two flags, not its twenty arrays): ``FieldDecoder(typestore,
msgtype, fields)`` walks the message's layout from the type definition the bag embeds
(rosbags' ``fielddefs``) with CDR's alignment rules (telerehab_common.cdr, the layer it
shares with the wire codec), exactly as rosbags' own deserializer does (an empty sequence
is not aligned), and returns an object with just those top-level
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

from telerehab_common.cdr import (Source, primitive, read_align, read_count, read_items,
                                  read_primitive, read_string)

__all__ = ["FieldDecoder"]

_TIME = "builtin_interfaces/msg/Time"             # every header has one
_SEC_NANOSEC = struct.Struct("<iI")


class FieldDecoder:
    """``decoder(cdr_bytes)`` -> an object holding ``fields`` of a ``msgtype`` message.

    The walk is generated as one Python function per (type, fields), as rosbags generates
    its deserializers: the alignment and skips are arithmetic in one frame, no call per
    field (the CDR pieces of telerehab_common.cdr, unchecked: rosbags read the bag)."""

    def __init__(self, typestore, msgtype: str, fields=None):
        self.typestore = typestore
        self.src = Source(NS=SimpleNamespace, frombuffer=np.frombuffer)
        self.src.emit(0, "def decode(d):")
        self.src.emit(1, "o = 4")
        out = self._message(msgtype, None if fields is None else set(fields), 1, truncate=True)
        self.src.emit(1, f"return {out}")
        self._decode = self.src.function("decode", f"<FieldDecoder {msgtype}>")
        self.source = self.src.source

    def _message(self, msgtype: str, wanted, ind: int, truncate: bool = False) -> str:
        """Lines that read a ``msgtype`` at ``o`` keeping ``wanted`` (None: every field;
        ``truncate``: stop after the last wanted one); returns the expression of its
        value."""
        src = self.src
        if msgtype == _TIME:
            v = src.var()
            read_align(src, ind, 4)
            src.emit(ind, f"{v} = NS(sec=0, nanosec=0)")
            src.emit(ind, f"{v}.sec, {v}.nanosec = {src.const(_SEC_NANOSEC, 'S')}"
                          ".unpack_from(d, o); o += 8")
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

    def _field(self, desc, keep: bool, ind: int) -> str | None:
        kind, spec = desc
        src = self.src
        if kind == Nodetype.NAME:
            return self._message(spec, None, ind) if keep else self._skip_message(spec, ind)
        v = src.var() if keep else None
        if kind == Nodetype.BASE:
            if spec[0] == "string":
                read_string(src, ind, v)
            else:
                read_primitive(src, ind, primitive(spec[0]), v)
            return v
        sub = spec[0]
        if sub[0] != Nodetype.BASE:
            raise ValueError("a sequence or array of messages is not stepped over")
        typename = sub[1][0]
        # an array's size is in its type, a sequence's count before its items
        n = src.const(spec[1], "N") if kind == Nodetype.ARRAY else read_count(src, ind)
        if typename == "string":
            if keep:
                src.emit(ind, f"{v} = []")
            src.emit(ind, f"for _ in range({n}):")
            e = src.var() if keep else None
            read_string(src, ind + 1, e)
            if keep:
                src.emit(ind + 1, f"{v}.append({e})")
            return v
        p = primitive(typename)
        if not keep:
            read_items(src, ind, n, p, None)
            return v
        dtype = src.const(np.dtype("<" + p.code), "DT")
        read_items(src, ind, n, p, f"{v} = frombuffer(d, dtype={dtype}, count={n}, offset=o)",
                   empty=f"{v} = frombuffer(d, dtype={dtype}, count=0)")
        return v

    def _skip_message(self, msgtype: str, ind: int) -> None:
        if msgtype == _TIME:
            read_align(self.src, ind, 4)
            self.src.emit(ind, "o += 8")
        else:
            self._message(msgtype, set(), ind)

    def __call__(self, raw: bytes):
        """The wanted fields of one serialized message (4-byte CDR header, little endian)."""
        if raw[1] != 1:
            raise ValueError("not a little-endian CDR message")
        return self._decode(raw)

