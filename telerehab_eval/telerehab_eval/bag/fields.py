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
_U32 = struct.Struct("<I")


def _read_string(data, pos: int) -> tuple[str, int]:
    pos = (pos + 3) & -4
    n = _U32.unpack_from(data, pos)[0]
    return bytes(data[pos + 4:pos + 4 + n - 1]).decode(), pos + 4 + n


def _skip_string(data, pos: int) -> tuple[None, int]:
    pos = (pos + 3) & -4
    return None, pos + 4 + _U32.unpack_from(data, pos)[0]


_TIME = struct.Struct("<iI")


def _read_time(data, pos: int):
    """builtin_interfaces/Time in one read (every header has one)."""
    pos = (pos + 3) & -4
    sec, nanosec = _TIME.unpack_from(data, pos)
    return SimpleNamespace(sec=sec, nanosec=nanosec), pos + 8


class FieldDecoder:
    """``decoder(cdr_bytes)`` -> an object holding ``fields`` of a ``msgtype`` message."""

    def __init__(self, typestore, msgtype: str, fields=None):
        self.typestore = typestore
        self.steps = self._compile(msgtype, None if fields is None else set(fields))

    def _compile(self, msgtype: str, wanted):
        """One (name or None, reader) per field up to the last wanted one."""
        _consts, fields = self.typestore.fielddefs[msgtype]
        names = [name for name, _ in fields]
        if wanted is not None:           # a field the type lacks (an older bag) stays unset
            present = [names.index(n) for n in wanted if n in names]
            fields = fields[:max(present) + 1] if present else []
        return [(name if wanted is None or name in wanted else None,
                 self._reader(desc, name if wanted is None or name in wanted else None))
                for name, desc in fields]

    def _reader(self, desc, keep):
        kind, spec = desc
        if kind == Nodetype.NAME:
            if spec == "builtin_interfaces/msg/Time":
                return _read_time
            steps = self._compile(spec, None)
            return lambda data, pos: self._walk(steps, data, pos)
        if kind == Nodetype.BASE:
            typename = spec[0]
            if typename == "string":
                return _read_string if keep else _skip_string
            size, st = _SIZE[typename], struct.Struct("<" + _CODE[typename])

            def base(data, pos):
                pos = (pos + size - 1) & -size
                return st.unpack_from(data, pos)[0], pos + size
            return base
        sub = spec[0]
        if sub[0] != Nodetype.BASE:
            raise ValueError("a sequence or array of messages is not stepped over")
        typename = sub[1][0]
        if kind == Nodetype.ARRAY:
            count = spec[1]
            if typename == "string":
                def strings(data, pos):
                    out = []
                    for _ in range(count):
                        s, pos = _read_string(data, pos)
                        out.append(s)
                    return out, pos
                return strings
            size, dtype = _SIZE[typename], np.dtype("<" + _CODE[typename])

            def array(data, pos):
                pos = (pos + size - 1) & -size
                value = np.frombuffer(data, dtype=dtype, count=count, offset=pos) if keep else None
                return value, pos + size * count
            return array
        # a sequence: uint32 count, then the items (aligned only when there are some)
        if typename == "string":
            one = _read_string if keep else _skip_string

            def string_seq(data, pos):
                pos = (pos + 3) & -4
                n = _U32.unpack_from(data, pos)[0]
                pos += 4
                out = []
                for _ in range(n):
                    s, pos = one(data, pos)
                    out.append(s)
                return (out if keep else None), pos
            return string_seq
        size, dtype = _SIZE[typename], np.dtype("<" + _CODE[typename])

        def seq(data, pos):
            pos = (pos + 3) & -4
            n = _U32.unpack_from(data, pos)[0]
            pos += 4
            if n:
                pos = (pos + size - 1) & -size
            value = np.frombuffer(data, dtype=dtype, count=n, offset=pos) if keep else None
            return value, pos + size * n
        return seq

    @staticmethod
    def _walk(steps, data, pos):
        out = SimpleNamespace()
        for name, read in steps:
            value, pos = read(data, pos)
            if name is not None:
                setattr(out, name, value)
        return out, pos

    def __call__(self, raw: bytes):
        """The wanted fields of one serialized message (4-byte CDR header, little endian)."""
        if raw[1] != 1:
            raise ValueError("not a little-endian CDR message")
        data = memoryview(raw)[4:]
        return self._walk(self.steps, data, 0)[0]
