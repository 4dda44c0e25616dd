"""The wire codec: ROS 2 messages to and from their CDR bytes with ``struct``, no rclpy.

ROS 2 carries a message as CDR (little-endian XCDR1, encapsulation ``00 01 00 00``): every
primitive aligned to its size (8 at most) from the end of the 4-byte encapsulation header, a
string as its uint32 length with the terminating NUL then its bytes, a sequence as its
uint32 count then its elements. rclpy's ``serialize_message`` / ``deserialize_message`` go
through the C type support and build every field through the message's Python setters:
18-39 us per loop message here against a few microseconds for ``struct`` (docs/results.md
"Speed"). A :class:`Codec` is compiled once per message class from its ``SLOT_TYPES`` (the
rosidl definitions every generated Python message carries) into two straight-line functions,
so that a per-sample message costs a handful of ``pack``/``unpack_from`` calls.

Decoding checks everything before it builds anything: the encapsulation, every length
against the buffer, string terminators and UTF-8, no bytes left over beyond the final
alignment; a message that does not fit is a :class:`CodecError` naming the reason, never a
half-read message. Bytes after the last field are ignored, as Fast DDS does: rclpy's
``serialize_message`` returns the type support's size estimate, up to 4 bytes more per empty
sequence, and neither it nor the wire zeroes the alignment padding, so the codec's bytes
(padding zeroed, as rosbags writes it) equal rclpy's in every byte that carries a value. :class:`TopicLayout` decodes a topic's messages, refuses and counts
what is not well formed, and fixes the topic's sequence lengths after its first message,
counting the messages that leave them (the nodes' input checks refuse those by name).

Tests: tests/unit/test_wire.py checks the bytes against rclpy's serialization and rosbags'
CDR over random values, joint counts, names and roles.
"""
from __future__ import annotations

import importlib
import struct
import sys
from array import array
from typing import Any, Callable

__all__ = ["Codec", "CodecError", "TopicLayout", "codec_for", "ENCAPSULATION", "maker",
           "stamped_header", "stamp_time"]

ENCAPSULATION = b"\x00\x01\x00\x00"          # CDR, little endian, XCDR1 (what Fast DDS writes)
_LITTLE = sys.byteorder == "little"

# rosidl basic type -> (struct code, size, array typecode or None)
_BASIC = {
    "boolean": ("?", 1, None), "octet": ("B", 1, None), "char": ("B", 1, None),
    "uint8": ("B", 1, "B"), "int8": ("b", 1, "b"),
    "uint16": ("H", 2, "H"), "int16": ("h", 2, "h"),
    "uint32": ("I", 4, "I"), "int32": ("i", 4, "i"),
    "uint64": ("Q", 8, "Q"), "int64": ("q", 8, "q"),
    "float": ("f", 4, "f"), "double": ("d", 8, "d"),
}
if array("I").itemsize != 4 or array("q").itemsize != 8:      # pragma: no cover
    raise ImportError("telerehab_common.wire needs 4-byte 'I' and 8-byte 'q' arrays")


class CodecError(ValueError):
    """A message that cannot be encoded or decoded; ``reason`` is the one-line cause."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class _Gen:
    """Source of one encode or decode function, built field by field."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.al4 = True          # encoding: the offset is known to be a multiple of 4
        self.env: dict[str, Any] = {"struct": struct, "array": array, "CodecError": CodecError,
                                    "NEW": object.__new__}
        self.n = 0

    def var(self, stem: str = "v") -> str:
        self.n += 1
        return f"{stem}{self.n}"

    def const(self, value, stem: str = "K") -> str:
        name = self.var(stem)
        self.env[name] = value
        return name

    def emit(self, indent: int, line: str) -> None:
        self.lines.append("    " * indent + line)


def _message_class(t) -> type:
    module = importlib.import_module(".".join(t.namespaces))
    return getattr(module, t.name)


def _fields(cls) -> list[tuple[str, Any]]:
    return list(zip(cls.get_fields_and_field_types().keys(), cls.SLOT_TYPES))


def _kind(t) -> str:
    """'basic', 'string', 'nested', 'seq', 'array' or the unsupported type's class name."""
    name = type(t).__name__
    return {"BasicType": "basic", "UnboundedString": "string", "BoundedString": "string",
            "NamespacedType": "nested", "UnboundedSequence": "seq", "BoundedSequence": "seq",
            "Array": "array"}.get(name, name)


# -- encoding ------------------------------------------------------------------------------
# The generator tracks whether the offset is a multiple of 4 where that is known without
# running (g.al4): after 4- and 8-byte values that started so, and after sequences of them;
# an alignment to 4 that is known costs no code.
def _enc_align(g: _Gen, ind: int, size: int) -> None:
    if size == 1 or (size == 4 and g.al4):
        return
    if size == 2 and g.al4:
        return
    g.emit(ind, f"r = (len(b) - 4) & {size - 1}")
    g.emit(ind, f"if r: b += Z[{size} - r]")
    g.al4 = size >= 4


def _enc_value(g: _Gen, ind: int, t, expr: str, path: str) -> None:
    kind = _kind(t)
    if kind == "basic":
        code, size, _ = _BASIC[t.typename]
        _enc_align(g, ind, size)
        s = g.const(struct.Struct("<" + code), "S")
        if t.typename in ("octet", "char"):
            g.emit(ind, f"x = {expr}")
            g.emit(ind, f"b += {s}.pack(x[0] if isinstance(x, (bytes, bytearray)) else (ord(x) if isinstance(x, str) else x))")
        else:
            g.emit(ind, f"b += {s}.pack({expr})")
        g.al4 = g.al4 and size >= 4
    elif kind == "string":
        x = g.var("s")
        _enc_align(g, ind, 4)
        g.emit(ind, f"{x} = {expr}.encode()")
        g.emit(ind, f"b += U32.pack(len({x}) + 1); b += {x}; b += NUL")
        g.al4 = False
    elif kind == "nested":
        x = g.var("m")
        g.emit(ind, f"{x} = {expr}")
        for name, ft in _fields(_message_class(t)):
            _enc_value(g, ind, ft, f"{x}.{name}", f"{path}.{name}")
    elif kind in ("seq", "array"):
        x = g.var("q")
        g.emit(ind, f"{x} = {expr}")
        if kind == "seq":
            _enc_align(g, ind, 4)
            g.emit(ind, f"b += U32.pack(len({x}))")
        else:
            g.emit(ind, f"if len({x}) != {t.size}: raise CodecError('{path}: {{}} values, "
                        f"the array has {t.size}'.format(len({x})))")
        vt = t.value_type
        if _kind(vt) == "basic" and _BASIC[vt.typename][2] is not None and _LITTLE:
            code, size, tc = _BASIC[vt.typename]
            before = g.al4
            g.emit(ind, f"if len({x}):")
            _enc_align(g, ind + 1, size)
            g.emit(ind + 1, f"b += ({x} if isinstance({x}, array) and {x}.typecode == '{tc}' "
                            f"else array('{tc}', {x})).tobytes()")
            g.al4 = before and size >= 4     # empty or not, still a multiple of 4
        else:
            e = g.var("e")
            g.al4 = False
            g.emit(ind, f"for {e} in {x}:")
            _enc_value(g, ind + 1, vt, e, f"{path}[]")
            g.al4 = False
    else:
        raise TypeError(f"{path}: {kind} is not supported by the wire codec")


# -- decoding ------------------------------------------------------------------------------
def _dec_align(g: _Gen, ind: int, size: int) -> None:
    if size > 1:
        g.emit(ind, f"r = (o - 4) & {size - 1}")
        g.emit(ind, f"if r: o += {size} - r")


def _dec_count(g: _Gen, ind: int, path: str) -> str:
    n = g.var("n")
    _dec_align(g, ind, 4)
    g.emit(ind, f"{n}, = U32.unpack_from(d, o); o += 4")
    g.emit(ind, f"if {n} > L: raise CodecError('{path}: length {{}} past the end'.format({n}))")
    return n


def _dec_value(g: _Gen, ind: int, t, path: str, shape: bool) -> str:
    """Emit code that decodes one value; returns the expression holding it (a variable)."""
    kind = _kind(t)
    out = g.var("x")
    if kind == "basic":
        code, size, _ = _BASIC[t.typename]
        _dec_align(g, ind, size)
        s = g.const(struct.Struct("<" + code), "S")
        g.emit(ind, f"{out}, = {s}.unpack_from(d, o); o += {size}")
        if t.typename == "octet":
            g.emit(ind, f"{out} = bytes(({out},))")
        elif t.typename == "char":
            g.emit(ind, f"{out} = chr({out})")
    elif kind == "string":
        n = _dec_count(g, ind, path)
        g.emit(ind, f"if {n} == 0 or o + {n} > L or d[o + {n} - 1] != 0: "
                    f"raise CodecError('{path}: string not terminated within the message')")
        g.emit(ind, f"{out} = str(d[o:o + {n} - 1], 'utf-8'); o += {n}")
        if hasattr(t, "maximum_size"):
            g.emit(ind, f"if len({out}) > {t.maximum_size}: raise CodecError('{path}: string "
                        f"longer than {t.maximum_size}')")
    elif kind == "nested":
        cls = _message_class(t)
        parts = [(name, _dec_value(g, ind, ft, f"{path}.{name}", shape))
                 for name, ft in _fields(cls)]
        _dec_construct(g, ind, cls, out, parts)
    elif kind in ("seq", "array"):
        if kind == "seq":
            n = _dec_count(g, ind, path)
            if shape:
                g.emit(ind, f"shape.append({n})")
            if hasattr(t, "maximum_size"):
                g.emit(ind, f"if {n} > {t.maximum_size}: raise CodecError('{path}: {{}} values, "
                            f"at most {t.maximum_size}'.format({n}))")
        else:
            n = g.const(t.size, "N")
        vt = t.value_type
        if _kind(vt) == "basic" and _BASIC[vt.typename][2] is not None and _LITTLE:
            code, size, tc = _BASIC[vt.typename]
            g.emit(ind, f"{out} = array('{tc}')")
            g.emit(ind, f"if {n}:")
            _dec_align(g, ind + 1, size)
            g.emit(ind + 1, f"if o + {size} * {n} > L: raise CodecError('{path}: {{}} values "
                            f"past the end'.format({n}))")
            g.emit(ind + 1, f"{out}.frombytes(d[o:o + {size} * {n}]); o += {size} * {n}")
            if kind == "array":
                g.emit(ind, f"{out} = {out}.tolist()")
        else:
            g.emit(ind, f"{out} = []")
            g.emit(ind, f"for _ in range({n}):")
            e = _dec_value(g, ind + 1, vt, f"{path}[]", shape)
            g.emit(ind + 1, f"{out}.append({e})")
    else:
        raise TypeError(f"{path}: {kind} is not supported by the wire codec")
    return out


def _dec_construct(g: _Gen, ind: int, cls, out: str, parts) -> None:
    """Emit the construction of ``cls`` from decoded ``parts`` [(field, variable)].

    A generated message's ``__init__`` builds a default for every field it is then given
    (a Header and its Time for ``header=``) and copies every array; when every field is
    stored as it is decoded (a slot ``_name`` per field, no fixed-size arrays, which rclpy
    keeps as numpy arrays) the slots are filled directly, with the class's own
    ``_check_fields`` default. Otherwise through the constructor."""
    c = g.const(cls, "C")
    slots = set(getattr(cls, "__slots__", ()))
    direct = "_check_fields" in slots and all(
        f"_{name}" in slots and _kind(t) != "array" for name, t in _fields(cls))
    if not direct:
        g.emit(ind, f"{out} = {c}({', '.join(f'{name}={p}' for name, p in parts)})")
        return
    check = g.const(bool(cls()._check_fields), "CF")
    g.emit(ind, f"{out} = NEW({c}); {out}._check_fields = {check}")
    for name, p in parts:
        g.emit(ind, f"{out}._{name} = {p}")


class Codec:
    """CDR encode/decode of one rosidl message class (see the module docstring).

    ``encode(msg) -> bytes``; ``decode(data) -> msg`` raises CodecError;
    ``decode_shaped(data) -> (msg, shape)`` also returns the sequence lengths in field order.
    """

    def __init__(self, cls: type):
        self.cls = cls
        self.type_name = _type_name(cls)
        self.encode = self._compile_encode(cls)
        self._decode = self._compile_decode(cls)

    @staticmethod
    def _compile_encode(cls) -> Callable[[Any], bytes]:
        g = _Gen()
        g.env.update(U32=struct.Struct("<I"), NUL=b"\x00", Z=[b"\x00" * i for i in range(9)],
                     ENC=ENCAPSULATION)
        g.emit(0, "def encode(m):")
        g.emit(1, "b = bytearray(ENC)")
        for name, t in _fields(cls):
            _enc_value(g, 1, t, f"m.{name}", name)
        g.emit(1, "return bytes(b)")
        exec(compile("\n".join(g.lines), f"<wire encode {cls.__name__}>", "exec"), g.env)
        inner = g.env["encode"]

        def encode(msg) -> bytes:
            try:
                return inner(msg)
            except CodecError:
                raise
            except (struct.error, AttributeError, TypeError, ValueError, OverflowError,
                    UnicodeError) as exc:
                raise CodecError(f"{cls.__name__} not encodable: {exc}") from None
        return encode

    @staticmethod
    def _compile_decode(cls):
        g = _Gen()
        g.env.update(U32=struct.Struct("<I"))
        g.emit(0, "def decode(d, shape):")
        g.emit(1, "L = len(d); o = 4")
        parts = [(name, _dec_value(g, 1, t, name, True)) for name, t in _fields(cls)]
        _dec_construct(g, 1, cls, "msg", parts)
        g.emit(1, "return msg, o")
        exec(compile("\n".join(g.lines), f"<wire decode {cls.__name__}>", "exec"), g.env)
        return g.env["decode"]

    def decode_shaped(self, data) -> tuple[Any, tuple]:
        if len(data) < 4 or data[:2] != ENCAPSULATION[:2]:
            head = bytes(data[:2]).hex() or "nothing"
            raise CodecError(f"{self.type_name}: not little-endian CDR (encapsulation {head})")
        shape: list[int] = []
        try:
            msg, _end = self._decode(data, shape)
        except CodecError as exc:
            raise CodecError(f"{self.type_name}: {exc.reason}") from None
        except struct.error:
            raise CodecError(f"{self.type_name}: message ends early ({len(data)} bytes)") from None
        except UnicodeDecodeError:
            raise CodecError(f"{self.type_name}: a string is not UTF-8") from None
        except (AssertionError, TypeError, ValueError) as exc:   # a setter refused a value
            raise CodecError(f"{self.type_name}: {exc or 'value out of range'}") from None
        return msg, tuple(shape)

    def decode(self, data):
        return self.decode_shaped(data)[0]


def _type_name(cls) -> str:
    """``pkg/msg/Name`` of a generated message class."""
    module = cls.__module__.split(".")
    return f"{module[0]}/msg/{cls.__name__}"


_CODECS: dict[type, Codec | None] = {}


def codec_for(cls: type) -> Codec | None:
    """The codec of a message class (compiled once), or None if a field type is not
    supported (wide strings) or the class is not a generated message."""
    if cls not in _CODECS:
        try:
            _CODECS[cls] = Codec(cls) if hasattr(cls, "SLOT_TYPES") else None
        except (TypeError, ImportError, AttributeError):
            _CODECS[cls] = None
    return _CODECS[cls]


class TopicLayout:
    """A topic's decoding: its codec, the refusals and the topic's layout (the length of each
    sequence, fixed by the first message in which it is not empty).

    ``decode`` returns the message, or None for bytes that are not a well-formed message of
    the type (cut, lengths past the end, an unterminated or non-UTF-8 string, another
    encapsulation): refused, counted in ``refused`` by reason, ``last_reason`` the newest. A
    well-formed message whose lengths leave the layout (a joint count that changed, a
    filled sequence where the layout has another length) is delivered all the same and
    counted in ``off_layout``: what a node can use is its input checks' call, which names
    the field and refuses the sample as it does for a message from its own process. An
    empty sequence always fits (the channel's SiteMotion is empty until the first master
    sample arrives)."""

    def __init__(self, topic: str, codec: Codec):
        self.topic, self.codec = topic, codec
        self.shape: list | None = None        # per sequence: its length, None while empty
        self.refused: dict[str, int] = {}
        self.off_layout = 0
        self.last_reason = ""

    def decode(self, data):
        try:
            msg, shape = self.codec.decode_shaped(data)
        except CodecError as exc:
            return self._refuse(exc.reason)
        if self.shape is None:
            self.shape = [None] * len(shape)
        fixed = self.shape
        for i, n in enumerate(shape):
            if n and fixed[i] != n:
                if fixed[i] is not None:
                    self.off_layout += 1
                    break
                fixed[i] = n
        return msg

    def _refuse(self, reason: str):
        key = reason.split(":", 1)[1].strip().split(" ")[0] if ":" in reason else reason
        self.refused[key] = self.refused.get(key, 0) + 1
        self.last_reason = f"{self.topic}: {reason}"
        return None


# -- building messages -----------------------------------------------------------------------
def _default_expr(g: _Gen, t) -> str:
    """An expression for a fresh default value of a field of rosidl type ``t``."""
    kind = _kind(t)
    if kind == "basic":
        return {"boolean": "False", "float": "0.0", "double": "0.0", "octet": "b'\\x00'",
                "char": "'\\x00'"}.get(t.typename, "0")
    if kind == "string":
        return "''"
    if kind == "nested":
        return f"{g.const(maker(_message_class(t)), 'MK')}()"
    if kind == "seq" and _kind(t.value_type) == "basic" and _BASIC[t.value_type.typename][2]:
        return f"array('{_BASIC[t.value_type.typename][2]}')"
    if kind == "seq":
        return "[]"
    raise TypeError(kind)


_MAKERS: dict[type, Callable] = {}


def maker(cls: type) -> Callable[..., Any]:
    """A fast constructor of ``cls``: ``maker(cls)(field=value, ...)`` is ``cls(field=value,
    ...)`` without the generated ``__init__``'s cost (it builds a default of every field it
    is then given, imports inside, copies arrays): the slots are filled directly, a numeric
    sequence given as a list or tuple becomes the ``array`` the setter would have made.
    Values are taken as they are, unchecked, as the setters do when ``_check_fields`` is off
    (the default); for the node's own outgoing messages, the per-sample ones. Classes with
    fixed-size arrays (numpy in rclpy) fall back to the class itself."""
    made = _MAKERS.get(cls)
    if made is not None:
        return made
    slots = set(getattr(cls, "__slots__", ()))
    fields = _fields(cls)
    if not ("_check_fields" in slots and all(
            f"_{n}" in slots and _kind(t) in ("basic", "string", "nested", "seq")
            for n, t in fields)):
        _MAKERS[cls] = cls
        return cls
    g = _Gen()
    g.env.update(NEW=object.__new__, N=object(), C=cls, CF=bool(cls()._check_fields),
                 ARRAY=array)
    params = ", ".join(f"{n}=N" for n, _ in fields)
    g.emit(0, f"def make({params}):")
    g.emit(1, "m = NEW(C); m._check_fields = CF")
    for n, t in fields:
        default = _default_expr(g, t)
        tc = (_BASIC[t.value_type.typename][2] if _kind(t) == "seq"
              and _kind(t.value_type) == "basic" else None)
        if tc:
            g.emit(1, f"m._{n} = {default} if {n} is N else ({n} if type({n}) is ARRAY and "
                      f"{n}.typecode == '{tc}' else ARRAY('{tc}', {n}))")
        else:
            g.emit(1, f"m._{n} = {default} if {n} is N else {n}")
    g.emit(1, "return m")
    exec(compile("\n".join(g.lines), f"<wire make {cls.__name__}>", "exec"), g.env)
    _MAKERS[cls] = g.env["make"]
    return _MAKERS[cls]


def stamp_time(stamp_ns: int):
    """A builtin_interfaces/Time of integer nanoseconds (maker-built)."""
    global _TIME
    if _TIME is None:
        from builtin_interfaces.msg import Time
        _TIME = maker(Time)
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return _TIME(sec=sec, nanosec=nsec)


def stamped_header(stamp_ns: int, frame_id: str = ""):
    """A std_msgs/Header stamped with integer nanoseconds (maker-built)."""
    global _HEADER
    if _HEADER is None:
        from std_msgs.msg import Header
        _HEADER = maker(Header)
    return _HEADER(stamp=stamp_time(stamp_ns), frame_id=frame_id)


_TIME = _HEADER = None
