"""rosbag2 bags of a run: write, open and check, read, repair. No ROS.

Everything goes through the rosbags library (rosbag2 writer and readers, typestore) and,
for the repair of an interrupted recording, the mcap library's stream reader; no file
format is written by hand here.

- :class:`BagSink` writes raw CDR messages into a new bag (MCAP by default); the
  recorder node writes from its subscription callbacks into it.
- :class:`Bag` opens and checks a bag (rosbag2 folder with metadata.yaml, or a bare
  .mcap/.db3 file), lists its topics and iterates decoded messages.
- :func:`repair` rebuilds a complete bag from what an MCAP file holds up to its last
  complete chunk (a recorder killed with SIGKILL leaves no summary and no
  metadata.yaml).

Every failure is a :class:`BagError` with a one-line message.
"""
from __future__ import annotations

import errno as _errno
import os
import shutil
import struct
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Sequence

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import (Connection, Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)
from rosbags.rosbag2 import ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.serde import SerdeError
from rosbags.typesys import (Stores, TypesysError, get_types_from_idl, get_types_from_msg,
                             get_typestore)

__all__ = ["BagError", "BagSink", "Bag", "TopicSummary", "RepairResult", "make_typestore",
           "make_qos", "repair", "BAG_VERSION", "DURATION_INFINITE_NS"]

BAG_VERSION = 9                        # rosbag2 metadata version of Jazzy
DURATION_INFINITE_NS = 2**63 - 1       # RMW_DURATION_INFINITE as nanoseconds
_MSG_PACKAGE = "telerehab_msgs"


class BagError(Exception):
    """A bag that cannot be written, read or repaired (message is one line)."""


def _line(exc: BaseException) -> str:
    """First line of an exception's message (its type name if it has none)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


# --------------------------------------------------------------------------- types

def _msg_dirs() -> list[Path]:
    """Folders that may hold the telerehab_msgs .msg files: the install prefixes
    (AMENT_PREFIX_PATH, this interpreter's prefix), then the source tree."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    dirs = [Path(p) / "share" / _MSG_PACKAGE / "msg" for p in prefixes]
    dirs.append(Path(__file__).resolve().parents[2] / _MSG_PACKAGE / "msg")
    return dirs


def make_typestore(msg_dir: str | Path | None = None):
    """The ROS 2 Jazzy typestore of rosbags plus the telerehab_msgs types, registered
    from their .msg files (so a bag embeds their full definitions)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    candidates = [Path(msg_dir)] if msg_dir is not None else _msg_dirs()
    folder = next((d for d in candidates if any(d.glob("*.msg"))), None)
    if folder is None:
        raise BagError(f"cannot find the {_MSG_PACKAGE} .msg files (looked in "
                       f"{', '.join(str(d) for d in candidates)})")
    types: dict = {}
    for path in sorted(folder.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{_MSG_PACKAGE}/msg/{path.stem}"))
    store.register(types)
    return store


def _ns_time(ns: int | None) -> QosTime:
    ns = DURATION_INFINITE_NS if ns is None else int(ns)
    sec, nsec = divmod(ns, 1_000_000_000)
    return QosTime(sec, nsec)


def make_qos(history: int | str, depth: int, reliability: int | str, durability: int | str, *,
             deadline_ns: int | None = None, lifespan_ns: int | None = None,
             liveliness: int | str = "automatic", liveliness_lease_ns: int | None = None,
             avoid_ros_namespace_conventions: bool = False) -> Qos:
    """A rosbags QoS record (as written into the bag's offered_qos_profiles).

    Policies are the rmw enum values (rclpy's ``QoSProfile.history.value`` etc. are
    the same numbers) or their names ("keep_last", "reliable", "transient_local", ...);
    durations are nanoseconds, None meaning infinite.
    """
    def enum(cls, value):
        return cls(value) if isinstance(value, int) else cls[str(value).upper()]

    return Qos(enum(QosHistory, history), int(depth), enum(QosReliability, reliability),
               enum(QosDurability, durability), _ns_time(deadline_ns), _ns_time(lifespan_ns),
               enum(QosLiveliness, liveliness), _ns_time(liveliness_lease_ns),
               bool(avoid_ros_namespace_conventions))


# --------------------------------------------------------------------------- writing

_STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


class BagSink:
    """Writes raw CDR messages into a new rosbag2 bag at ``path``.

    ``write(topic, msgtype, data, t_ns)`` adds the topic's connection on first use
    (or use :meth:`add_topic` first to record its offered QoS); ``close()`` completes
    the bag (MCAP summary and metadata.yaml). rosbags' MCAP writer buffers messages in
    1 MiB chunks; the sink flushes the file after each completed chunk, so a process
    killed mid-way leaves a file that :func:`repair` reads up to the last chunk.

    A failing write (disk full, I/O error) aborts the writer and raises
    :class:`BagError` naming the error; the sink is then closed. ``writer`` injects a
    writer object with the rosbags Writer interface (tests).
    """

    def __init__(self, path: str | Path, typestore=None, *, storage: str = "mcap",
                 version: int = BAG_VERSION, writer=None):
        self.path = Path(path)
        self.typestore = typestore if typestore is not None else make_typestore()
        if writer is None:
            if storage not in _STORAGES:
                raise BagError(f"storage '{storage}' is not one of {', '.join(_STORAGES)}")
            if self.path.exists():
                raise BagError(f"{self.path} exists already (a bag is never overwritten)")
            try:
                writer = Writer(self.path, version=version, storage_plugin=_STORAGES[storage])
            except WriterError as exc:
                raise BagError(f"{self.path}: {_line(exc)}") from None
        self.writer = writer
        self.connections: dict[tuple[str, str], Connection] = {}
        self.counts: dict[str, int] = {}
        self.error: BagError | None = None
        self.closed = False
        self._chunks = 0
        self._guard("cannot create the bag", writer.open)

    # -- internals
    def _fail(self, what: str, exc: BaseException) -> BagError:
        if isinstance(exc, OSError) and exc.errno is not None:
            reason = f"{os.strerror(exc.errno)} ({_errno.errorcode.get(exc.errno, exc.errno)})"
        else:
            reason = _line(exc)
        self.error = BagError(f"{self.path}: {what}: {reason}")
        self.closed = True
        try:
            self.writer.abort()
        except Exception:  # the writer is already broken; the first error is the one to report
            pass
        return self.error

    def _guard(self, what: str, fn, *args):
        try:
            return fn(*args)
        except (OSError, WriterError, TypesysError, KeyError, ValueError) as exc:
            raise self._fail(what, exc) from None

    def _check_open(self) -> None:
        if self.error is not None:
            raise self.error
        if self.closed:
            raise BagError(f"{self.path}: bag is closed")

    def _flush_chunks(self) -> None:
        # rosbags' McapWriter keeps its file and the written chunk indexes as
        # storage.bio / storage.chunks; flush the file once per completed chunk
        storage = getattr(self.writer, "storage", None)
        chunks = getattr(storage, "chunks", None)
        if chunks is not None and len(chunks) != self._chunks:
            self._chunks = len(chunks)
            storage.bio.flush()

    # -- API
    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = (), *,
                  msgdef: str | None = None, rihs01: str | None = None) -> Connection:
        """Add the connection of ``topic`` (once per topic and type)."""
        self._check_open()
        key = (topic, msgtype)
        if key not in self.connections:
            if msgdef is None and msgtype not in self.typestore.fielddefs:
                raise BagError(f"{topic}: type {msgtype} is not known to the typestore")
            self.connections[key] = self._guard(
                f"cannot add {topic}", lambda: self.writer.add_connection(
                    topic, msgtype, typestore=self.typestore, msgdef=msgdef, rihs01=rihs01,
                    offered_qos_profiles=list(offered_qos)))
            self.counts.setdefault(topic, 0)
        return self.connections[key]

    def write(self, topic: str, msgtype: str, data: bytes | memoryview, t_ns: int) -> None:
        """Write one serialized (CDR) message received at ``t_ns``."""
        conn = self.connections.get((topic, msgtype))
        if conn is None:
            conn = self.add_topic(topic, msgtype)
        elif self.error is not None or self.closed:
            self._check_open()
        try:
            self.writer.write(conn, int(t_ns), data)
            self._flush_chunks()
        except (OSError, WriterError) as exc:
            raise self._fail(f"write failed on {topic}", exc) from None
        self.counts[topic] += 1

    def flush(self) -> None:
        """Push completed chunks to the file (also done after every chunk)."""
        if not self.closed:
            self._guard("flush failed", self._flush_chunks)

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def close(self) -> None:
        """Complete the bag (summary, metadata.yaml); a no-op once closed or failed."""
        if self.closed:
            return
        self._guard("cannot complete the bag", self.writer.close)
        self.closed = True

    def abort(self) -> None:
        """Stop without completing the bag (it can still be repaired)."""
        if not self.closed:
            self.closed = True
            try:
                self.writer.abort()
            except Exception:
                pass

    def __enter__(self) -> "BagSink":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


# --------------------------------------------------------------------------- reading

@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag: type, message count (from the metadata) and offered QoS."""

    name: str
    msgtype: str | None
    count: int
    offered_qos: tuple


def _check_path(path: Path) -> None:
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if path.is_file():
        if path.suffix not in (".mcap", ".db3"):
            raise BagError(f"{path}: not a rosbag2 bag (expected a folder with metadata.yaml, "
                           "or a .mcap/.db3 file)")
        if path.stat().st_size == 0:
            raise BagError(f"{path}: empty file")
        return
    if not (path / "metadata.yaml").is_file():
        if list(path.glob("*.mcap")):
            raise BagError(f"{path}: no metadata.yaml (recording interrupted?); "
                           "repair it first")
        raise BagError(f"{path}: not a rosbag2 bag (no metadata.yaml)")


class Bag:
    """A rosbag2 bag opened for reading (a context manager).

    ``path`` is a bag folder (metadata.yaml plus storage files, MCAP or sqlite3) or a
    bare .mcap/.db3 file. Message types are taken from the definitions the bag embeds;
    ``typestore`` (default: Jazzy + telerehab_msgs) is used for bags without any.
    """

    def __init__(self, path: str | Path, typestore=None):
        self.path = Path(path)
        _check_path(self.path)
        self._default_store = typestore
        self._reader: AnyReader | None = None

    def open(self) -> "Bag":
        if self._reader is not None:
            return self
        store = self._default_store
        if store is None:
            try:
                store = make_typestore()
            except BagError:
                store = get_typestore(Stores.ROS2_JAZZY)
        try:
            reader = AnyReader([self.path], default_typestore=store)
            reader.open()
        except (AnyReaderError, ReaderError, OSError, TypesysError, KeyError, ValueError) as exc:
            hint = ""
            if self.path.is_dir() and list(self.path.glob("*.mcap")):
                hint = " (truncated? repair it)"
            raise BagError(f"{self.path}: cannot read bag: {_line(exc)}{hint}") from None
        self._reader = reader
        return self

    def close(self) -> None:
        if self._reader is not None:
            reader, self._reader = self._reader, None
            reader.close()

    def __enter__(self) -> "Bag":
        return self.open()

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    @property
    def reader(self) -> AnyReader:
        if self._reader is None:
            self.open()
        return self._reader

    @property
    def topics(self) -> dict[str, TopicSummary]:
        """Topics by name, with the metadata's message counts."""
        out = {}
        for name, info in sorted(self.reader.topics.items()):
            qos: list = []
            for c in info.connections:
                qos.extend(getattr(c.ext, "offered_qos_profiles", []) or [])
            out[name] = TopicSummary(name, info.msgtype, int(info.msgcount), tuple(qos))
        return out

    @property
    def message_count(self) -> int:
        return int(self.reader.message_count)

    def _connections(self, topics: Iterable[str] | None) -> list:
        conns = self.reader.connections
        if topics is None:
            return list(conns)
        wanted = set(topics)
        return [c for c in conns if c.topic in wanted]

    def raw_messages(self, topics: Iterable[str] | None = None
                     ) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, type, receive time [ns], CDR bytes) in receive-time order."""
        conns = self._connections(topics)
        if not conns:
            return
        try:
            for conn, t_ns, data in self.reader.messages(connections=conns):
                yield conn.topic, conn.msgtype, t_ns, data
        except (AnyReaderError, ReaderError, OSError, ValueError, KeyError) as exc:
            raise BagError(f"{self.path}: cannot read messages: {_line(exc)}") from None

    def messages(self, topics: Iterable[str] | None = None
                 ) -> Iterator[tuple[str, int, object]]:
        """(topic, receive time [ns], decoded message) in receive-time order."""
        for topic, msgtype, t_ns, data in self.raw_messages(topics):
            try:
                msg = self.reader.deserialize(data, msgtype)
            except (AnyReaderError, SerdeError, KeyError, ValueError) as exc:
                raise BagError(f"{self.path}: cannot decode a {msgtype} message on {topic}: "
                               f"{_line(exc)}") from None
            yield topic, t_ns, msg

    def file_counts(self) -> dict[str, int]:
        """Messages per topic as read from the storage files (not the metadata)."""
        counts = {name: 0 for name in self.topics}
        for topic, _, _, _ in self.raw_messages():
            counts[topic] += 1
        return counts

    def verify(self) -> dict[str, int]:
        """Check that every message can be read and that the metadata's counts equal
        the files'; returns the counts."""
        meta = {name: t.count for name, t in self.topics.items()}
        files = self.file_counts()
        bad = [f"{n} {meta[n]} != {files[n]}" for n in meta if meta[n] != files[n]]
        if bad:
            raise BagError(f"{self.path}: metadata counts differ from the files: "
                           f"{', '.join(bad)}")
        return files


# --------------------------------------------------------------------------- repair

@dataclass(frozen=True)
class RepairResult:
    """What :func:`repair` recovered: the new bag and its messages per topic."""

    path: Path
    counts: dict
    truncated: bool           # the source ended inside a record (data after it is lost)
    reason: str = ""          # why reading stopped early

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


def _mcap_files(path: Path) -> list[Path]:
    if path.is_file():
        if path.suffix != ".mcap":
            raise BagError(f"{path}: repair reads MCAP files only")
        return [path]
    if not path.is_dir():
        raise BagError(f"{path}: no such bag")
    files = sorted(path.glob("*.mcap"))
    if not files:
        if list(path.glob("*.db3")):
            raise BagError(f"{path}: repair reads MCAP bags only (this one is sqlite3)")
        raise BagError(f"{path}: no .mcap file to repair")
    return files


def _schema_types(schema) -> dict:
    text = bytes(schema.data).decode("utf-8")
    if schema.encoding == "ros2msg":
        return get_types_from_msg(text, schema.name)
    if schema.encoding == "ros2idl":
        sep = "=" * 80 + "\n"
        types: dict = {}
        for part in (text.split(sep)[1:] if text.startswith(sep + "IDL: ") else [text]):
            types.update(get_types_from_idl(part.split("\n", 1)[1] if part.startswith("IDL: ")
                                            else part))
        return types
    raise BagError(f"schema {schema.name}: encoding '{schema.encoding}' is not a ROS 2 one")


def _copy_mcap(src: Path, sink: BagSink, store) -> tuple[bool, str]:
    """Copy every message of ``src`` readable up to its last complete record (chunk)
    into ``sink``. Returns (truncated, reason)."""
    from mcap.data_stream import ReadDataStream
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader, read_magic

    schemas: dict[int, object] = {}
    channels: dict[int, tuple[str, str]] = {}
    with src.open("rb") as f:
        try:
            read_magic(ReadDataStream(f))
        except (McapError, struct.error):
            raise BagError(f"{src}: not an MCAP file") from None
        f.seek(0)
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    schema = schemas.get(record.schema_id)
                    if schema is None:
                        raise BagError(f"{src}: channel {record.topic} has no schema")
                    if schema.name not in store.fielddefs:
                        store.register(_schema_types(schema))
                    qos = parse_qos(record.metadata.get("offered_qos_profiles", "") or [])
                    msgdef = schema.data.decode("utf-8")
                    sink.add_topic(record.topic, schema.name, qos, msgdef=msgdef,
                                   rihs01=store.hash_rihs01(schema.name))
                    channels[record.id] = (record.topic, schema.name)
                elif isinstance(record, Message):
                    topic, msgtype = channels[record.channel_id]
                    sink.write(topic, msgtype, record.data, record.log_time)
        except (McapError, EOFError, struct.error, KeyError, ValueError, UnicodeDecodeError,
                TypesysError) as exc:
            # the file ends inside a record (a cut chunk), or a record is damaged:
            # everything before it has been copied
            return True, _line(exc)
    return False, ""


def repair(path: str | Path, out: str | Path | None = None) -> RepairResult:
    """Rebuild a complete bag from an MCAP recording that was not closed (SIGKILL,
    power loss) or whose metadata.yaml is missing or wrong.

    ``path`` is the bag folder (or a bare .mcap file). The mcap library's stream reader
    reads it up to the last complete record - the rest of a cut chunk is lost - and
    rosbags' writer writes a new bag with the same topics, types, QoS and receive
    times. With ``out`` the new bag is created there (it must not exist); otherwise
    ``path`` is replaced by it (built in a temporary folder next to it, then renamed).
    """
    path = Path(path)
    files = _mcap_files(path)
    if out is not None:
        target = Path(out)
        if target.exists():
            raise BagError(f"{target} exists already (a bag is never overwritten)")
        tmp_root = None
        build = target
    else:
        bag_dir = path if path.is_dir() else path.parent / path.stem
        tmp_root = bag_dir.parent / f".{bag_dir.name}.repairing"
        if tmp_root.exists():
            shutil.rmtree(tmp_root)
        tmp_root.mkdir()
        build = tmp_root / bag_dir.name
    store = get_typestore(Stores.EMPTY)
    sink = BagSink(build, store)
    truncated, reason = False, ""
    try:
        for f in files:
            t, r = _copy_mcap(f, sink, store)
            truncated, reason = truncated or t, reason or r
        sink.close()
    except BaseException:
        sink.abort()
        if tmp_root is not None:
            shutil.rmtree(tmp_root, ignore_errors=True)
        raise
    counts = dict(sink.counts)
    if tmp_root is None:
        return RepairResult(build, counts, truncated, reason)
    # swap: the old folder goes aside, the new one takes its name, then the old is removed
    if path.is_dir():
        old = path.parent / f".{path.name}.broken"
        if old.exists():
            shutil.rmtree(old)
        path.rename(old)
        build.rename(path)
        shutil.rmtree(old)
        shutil.rmtree(tmp_root, ignore_errors=True)
        return RepairResult(path, counts, truncated, reason)
    # a bare file: the repaired bag is a folder next to it (named after the file)
    dest = path.parent / path.stem
    if dest.exists():
        shutil.rmtree(tmp_root, ignore_errors=True)
        raise BagError(f"{dest} exists already (a bag is never overwritten)")
    build.rename(dest)
    shutil.rmtree(tmp_root, ignore_errors=True)
    return RepairResult(dest, counts, truncated, reason)
