"""CDR, the layer under the wire codec (telerehab_common.wire: whole messages of the
generated classes, both ways) and the bag's field reader (telerehab_eval.bag.fields: some
fields of a message by name, from the bag's type definitions).

Both compile the walk over a message type into one straight-line Python function; this
module holds what that walk is made of, once: the primitives (:data:`PRIMITIVES`: struct
code, size, array typecode), the alignment rule, strings and sequences, each as the lines of
generated code that read or write it on a :class:`Source`.

The layout (ROS 2's little-endian XCDR1, encapsulation ``00 01 00 00``): every primitive
aligned to its size (8 at most) counted from the end of the 4-byte encapsulation header; a
string as its uint32 length with the terminating NUL, then its bytes and the NUL; a
sequence as its uint32 count, then its items, aligned only when there are any (an empty
sequence is not aligned, as rosbags and Fast DDS write it). The generated readers keep ``o``,
the offset into the whole message ``d`` (header included, so the body starts at 4), and, when
checked, ``L = len(d)``; the writers append to the bytearray ``b``, which starts with the
header.
"""
from __future__ import annotations

import struct
from array import array
from typing import Any, Callable, NamedTuple

__all__ = ["ENCAPSULATION", "HEADER", "Primitive", "PRIMITIVES", "primitive", "Source",
           "aligned", "read_align", "read_primitive", "read_count", "read_string", "read_items",
           "write_align", "write_count", "write_string"]

ENCAPSULATION = b"\x00\x01\x00\x00"          # CDR, little endian, XCDR1 (what Fast DDS writes)
HEADER = len(ENCAPSULATION)                  # the alignment counts from here


class Primitive(NamedTuple):
    code: str                  # struct format character
    size: int                  # bytes, and the alignment
    typecode: str | None       # array typecode of a sequence taken as one block; None: item
                               # by item (bool, byte and char are Python bool, bytes, str)
    struct: struct.Struct      # little-endian, one value


def _p(code: str, size: int, typecode: str | None) -> Primitive:
    return Primitive(code, size, typecode, struct.Struct("<" + code))


# the primitives under their .msg names (the bag's type definitions, rosbags' fielddefs)
PRIMITIVES = {
    "bool": _p("?", 1, None), "byte": _p("B", 1, None), "char": _p("B", 1, None),
    "uint8": _p("B", 1, "B"), "int8": _p("b", 1, "b"),
    "uint16": _p("H", 2, "H"), "int16": _p("h", 2, "h"),
    "uint32": _p("I", 4, "I"), "int32": _p("i", 4, "i"),
    "uint64": _p("Q", 8, "Q"), "int64": _p("q", 8, "q"),
    "float32": _p("f", 4, "f"), "float64": _p("d", 8, "d"),
}
# rosidl's names where they differ (the generated classes' SLOT_TYPES)
_IDL_NAMES = {"boolean": "bool", "octet": "byte", "float": "float32", "double": "float64"}
if array("I").itemsize != 4 or array("q").itemsize != 8:      # pragma: no cover
    raise ImportError("telerehab_common.cdr needs 4-byte 'I' and 8-byte 'q' arrays")
U32 = PRIMITIVES["uint32"].struct


def primitive(typename: str) -> Primitive:
    """The primitive of a .msg or rosidl type name (``float64`` or ``double``); KeyError
    for any other (a string, a message)."""
    return PRIMITIVES[_IDL_NAMES.get(typename, typename)]


class Source:
    """The source of one generated function: its lines, the names it uses (``env``: the
    constants it was given) and fresh variable names."""

    def __init__(self, **env) -> None:
        self.lines: list[str] = []
        self.env: dict[str, Any] = {"U32": U32, "array": array, **env}
        self.n = 0
        self.al4 = True          # writing: the length is known to be a multiple of 4

    def var(self, stem: str = "v") -> str:
        self.n += 1
        return f"{stem}{self.n}"

    def const(self, value, stem: str = "K") -> str:
        name = self.var(stem)
        self.env[name] = value
        return name

    def emit(self, indent: int, line: str) -> None:
        self.lines.append("    " * indent + line)

    def function(self, name: str, label: str) -> Callable:
        """Compile the lines (the definition of ``name``) and return the function."""
        self.source = "\n".join(self.lines) + "\n"
        exec(compile(self.source, label, "exec"), self.env)
        return self.env[name]


# -- reading ----------------------------------------------------------------------------------
def aligned(size: int, pos: str = "o") -> str:
    """The expression of offset ``pos`` moved up to the next multiple of ``size`` counted
    from the header (the header is 4 bytes: only an 8-byte value sees the difference)."""
    if size == 8:
        return f"(({pos} + 3) & -8) + 4"
    return f"({pos} + {size - 1}) & -{size}"


def read_align(src: Source, ind: int, size: int) -> None:
    if size > 1:
        src.emit(ind, f"o = {aligned(size)}")


def read_primitive(src: Source, ind: int, p: Primitive, out: str | None) -> None:
    """Read one primitive into ``out`` (None: step over it)."""
    read_align(src, ind, p.size)
    if out is None:
        src.emit(ind, f"o += {p.size}")
    else:
        src.emit(ind, f"{out}, = {src.const(p.struct, 'S')}.unpack_from(d, o); o += {p.size}")


def read_count(src: Source, ind: int, path: str | None = None) -> str:
    """Read a sequence's count or a string's length; returns its variable. ``path`` (the
    field, for the error): checked against the message's length (a CodecError)."""
    n = src.var("n")
    read_align(src, ind, 4)
    src.emit(ind, f"{n}, = U32.unpack_from(d, o); o += 4")
    if path is not None:
        src.emit(ind, f"if {n} > L: raise CodecError('{path}: length {{}} past the end'"
                      f".format({n}))")
    return n


def read_string(src: Source, ind: int, out: str | None, path: str | None = None) -> None:
    """Read one string into ``out`` (None: step over it); ``path``: checked (the length
    against the message, the terminator; a CodecError naming ``path``)."""
    n = read_count(src, ind, path)
    if path is not None:
        src.emit(ind, f"if {n} == 0 or o + {n} > L or d[o + {n} - 1] != 0: "
                      f"raise CodecError('{path}: string not terminated within the message')")
    if out is None:
        src.emit(ind, f"o += {n}")
    else:
        src.emit(ind, f"{out} = str(d[o:o + {n} - 1], 'utf-8'); o += {n}")


def read_items(src: Source, ind: int, n: str, p: Primitive, read: str | None,
               path: str | None = None, empty: str | None = None) -> None:
    """The ``n`` items of a sequence or array of primitives as one block: aligned when there
    are any, ``read`` (a line of the caller's, None: step over them) at offset ``o``, and
    past them; ``empty``: the caller's line when there are none. ``path``: the block checked
    against the message's length."""
    src.emit(ind, f"if {n}:")
    read_align(src, ind + 1, p.size)
    if path is not None:
        src.emit(ind + 1, f"if o + {p.size} * {n} > L: raise CodecError('{path}: {{}} values "
                          f"past the end'.format({n}))")
    if read is not None:
        src.emit(ind + 1, read)
    src.emit(ind + 1, f"o += {p.size} * {n}")
    if empty is not None:
        src.emit(ind, "else:")
        src.emit(ind + 1, empty)


# -- writing ----------------------------------------------------------------------------------
# The writer tracks whether the length is a multiple of 4 where that is known without running
# (src.al4): after 4- and 8-byte values that started so, and after sequences of them; an
# alignment to 2 or 4 that is known costs no code.
def write_align(src: Source, ind: int, size: int) -> None:
    if size == 1 or (size <= 4 and src.al4):
        return
    src.emit(ind, f"r = (len(b) - 4) & {size - 1}")
    src.emit(ind, f"if r: b += Z[{size} - r]")
    src.al4 = size >= 4


def write_count(src: Source, ind: int, expr: str) -> None:
    """A sequence's count ``len(expr)``."""
    write_align(src, ind, 4)
    src.emit(ind, f"b += U32.pack(len({expr}))")


def write_string(src: Source, ind: int, expr: str) -> None:
    x = src.var("s")
    write_align(src, ind, 4)
    src.emit(ind, f"{x} = {expr}.encode()")
    src.emit(ind, f"b += U32.pack(len({x}) + 1); b += {x}; b += NUL")
    src.al4 = False


WRITE_ENV = {"NUL": b"\x00", "Z": [b"\x00" * i for i in range(9)], "ENC": ENCAPSULATION}
