"""The wire codec: ROS 2 messages to and from their CDR bytes with ``struct``, no rclpy.

ROS 2 carries a message as CDR (its layout, alignment, primitives, strings and sequences:
telerehab_common.cdr, the layer this codec shares with the bag's field reader). rclpy's
``serialize_message`` / ``deserialize_message`` go through the C type support and build
every field through the message's Python setters: 18-39 us per loop message here against a few microseconds for ``struct`` (docs/results.md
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

from .cdr import (ENCAPSULATION, WRITE_ENV, Source, primitive, read_count, read_items,
                  read_primitive, read_string, write_align, write_count, write_string)

__all__ = ["Codec", "CodecError", "TopicLayout", "codec_for", "ENCAPSULATION", "maker",
           "stamped_header", "stamp_time"]

_LITTLE = sys.byteorder == "little"


class CodecError(ValueError):
    """A message that cannot be encoded or decoded; ``reason`` is the one-line cause."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def _source() -> Source:
    """The source of one generated function (cdr.Source) with the codec's names."""
    return Source(struct=struct, CodecError=CodecError, NEW=object.__new__)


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
def _block(t) -> str | None:
    """The array typecode of a sequence or array of ``t`` coded as one block (a primitive
    with one, on a little-endian host), else None (item by item)."""
    return primitive(t.typename).typecode if _kind(t) == "basic" and _LITTLE else None


def _enc_value(g: Source, ind: int, t, expr: str, path: str) -> None:
    kind = _kind(t)
    if kind == "basic":
        p = primitive(t.typename)
        write_align(g, ind, p.size)
        s = g.const(p.struct, "S")
        if t.typename in ("octet", "char"):
            g.emit(ind, f"x = {expr}")
            g.emit(ind, f"b += {s}.pack(x[0] if isinstance(x, (bytes, bytearray)) else (ord(x) if isinstance(x, str) else x))")
        else:
            g.emit(ind, f"b += {s}.pack({expr})")
        g.al4 = g.al4 and p.size >= 4
    elif kind == "string":
        write_string(g, ind, expr)
    elif kind == "nested":
        x = g.var("m")
        g.emit(ind, f"{x} = {expr}")
        for name, ft in _fields(_message_class(t)):
            _enc_value(g, ind, ft, f"{x}.{name}", f"{path}.{name}")
    elif kind in ("seq", "array"):
        x = g.var("q")
        g.emit(ind, f"{x} = {expr}")
        if kind == "seq":
            write_count(g, ind, x)
        else:
            g.emit(ind, f"if len({x}) != {t.size}: raise CodecError('{path}: {{}} values, "
                        f"the array has {t.size}'.format(len({x})))")
        vt = t.value_type
        tc = _block(vt)
        if tc is not None:
            size = primitive(vt.typename).size
            before = g.al4
            g.emit(ind, f"if len({x}):")
            write_align(g, ind + 1, size)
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
def _dec_value(g: Source, ind: int, t, path: str, shape: bool) -> str:
    """Emit code that decodes one value; returns the expression holding it (a variable)."""
    kind = _kind(t)
    out = g.var("x")
    if kind == "basic":
        read_primitive(g, ind, primitive(t.typename), out)
        if t.typename == "octet":
            g.emit(ind, f"{out} = bytes(({out},))")
        elif t.typename == "char":
            g.emit(ind, f"{out} = chr({out})")
    elif kind == "string":
        read_string(g, ind, out, path)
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
            n = read_count(g, ind, path)
            if shape:
                g.emit(ind, f"shape.append({n})")
            if hasattr(t, "maximum_size"):
                g.emit(ind, f"if {n} > {t.maximum_size}: raise CodecError('{path}: {{}} values, "
                            f"at most {t.maximum_size}'.format({n}))")
        else:
            n = g.const(t.size, "N")
        vt = t.value_type
        tc = _block(vt)
        if tc is not None:
            p = primitive(vt.typename)
            g.emit(ind, f"{out} = array('{tc}')")
            read_items(g, ind, n, p, f"{out}.frombytes(d[o:o + {p.size} * {n}])", path)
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


def _dec_construct(g: Source, ind: int, cls, out: str, parts) -> None:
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
        g = _source()
        g.env.update(WRITE_ENV)
        g.emit(0, "def encode(m):")
        g.emit(1, "b = bytearray(ENC)")
        for name, t in _fields(cls):
            _enc_value(g, 1, t, f"m.{name}", name)
        g.emit(1, "return bytes(b)")
        inner = g.function("encode", f"<wire encode {cls.__name__}>")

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
        g = _source()
        g.emit(0, "def decode(d, shape):")
        g.emit(1, "L = len(d); o = 4")
        parts = [(name, _dec_value(g, 1, t, name, True)) for name, t in _fields(cls)]
        _dec_construct(g, 1, cls, "msg", parts)
        g.emit(1, "return msg, o")
        return g.function("decode", f"<wire decode {cls.__name__}>")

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
def _default_expr(g: Source, t) -> str:
    """An expression for a fresh default value of a field of rosidl type ``t``."""
    kind = _kind(t)
    if kind == "basic":
        return {"boolean": "False", "float": "0.0", "double": "0.0", "octet": "b'\\x00'",
                "char": "'\\x00'"}.get(t.typename, "0")
    if kind == "string":
        return "''"
    if kind == "nested":
        return f"{g.const(maker(_message_class(t)), 'MK')}()"
    if kind == "seq" and _kind(t.value_type) == "basic" and primitive(t.value_type.typename).typecode:
        return f"array('{primitive(t.value_type.typename).typecode}')"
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
    g = _source()
    g.env.update(N=object(), C=cls, CF=bool(cls()._check_fields), ARRAY=array)
    params = ", ".join(f"{n}=N" for n, _ in fields)
    g.emit(0, f"def make({params}):")
    g.emit(1, "m = NEW(C); m._check_fields = CF")
    for n, t in fields:
        default = _default_expr(g, t)
        tc = (primitive(t.value_type.typename).typecode if _kind(t) == "seq"
              and _kind(t.value_type) == "basic" else None)
        if tc:
            g.emit(1, f"m._{n} = {default} if {n} is N else ({n} if type({n}) is ARRAY and "
                      f"{n}.typecode == '{tc}' else ARRAY('{tc}', {n}))")
        else:
            g.emit(1, f"m._{n} = {default} if {n} is N else {n}")
    g.emit(1, "return m")
    _MAKERS[cls] = g.function("make", f"<wire make {cls.__name__}>")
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
