"""Reading a bag: :class:`Bag` opens and checks it, lists its topics and iterates its
messages (raw or decoded)."""
from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_typestore

from .errors import BagError, first_line
from .fields import FieldDecoder
from .lock import writer_of
from .pieces import pieces_of
from .typestore import make_typestore

__all__ = ["Bag", "TopicSummary", "check_not_written"]


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag: type, message count (from the metadata) and offered QoS."""

    name: str
    msgtype: str | None
    count: int
    offered_qos: tuple


def check_not_written(path: Path) -> None:
    """BagError when a live process is writing the bag at ``path`` (its folder, or the
    folder of one of its files): a run records into it or is closing it (bag.lock)."""
    folders = [path] if path.is_dir() else [path.parent, path.parent.parent]
    for folder in folders:
        pid = writer_of(folder)
        if pid is not None:
            who = f"process {pid}" if pid else "another process"
            raise BagError(f"{folder}: {who} is still writing this bag (a run records into "
                           "it or is closing it); wait until it has finished")


def _check_path(path: Path) -> None:
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    check_not_written(path)
    if path.is_file():
        if path.suffix not in (".mcap", ".db3"):
            raise BagError(f"{path}: not a rosbag2 bag (expected a folder with metadata.yaml, "
                           "or a .mcap/.db3 file)")
        if path.stat().st_size == 0:
            raise BagError(f"{path}: empty file")
        return
    if not (path / "metadata.yaml").is_file():
        if pieces_of(path):
            raise BagError(f"{path}: no metadata.yaml and nobody is writing it (the recording "
                           "was interrupted); repair it first")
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
            if self.path.is_dir() and pieces_of(self.path):
                hint = " (truncated? repair it)"
            raise BagError(f"{self.path}: cannot read bag: {first_line(exc)}{hint}") from None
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
    def end_ns(self) -> int:
        """Receive time of the newest message [ns]."""
        return int(self.reader.end_time)

    @property
    def message_count(self) -> int:
        return int(self.reader.message_count)

    def _connections(self, topics: Iterable[str] | None) -> list:
        conns = self.reader.connections
        if topics is None:
            return list(conns)
        wanted = set(topics)
        return [c for c in conns if c.topic in wanted]

    def raw_messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None
                     ) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, type, receive time [ns], CDR bytes) in receive-time order (from receive
        time ``start_ns`` on, if given: the storage's index skips what lies before)."""
        conns = self._connections(topics)
        if not conns:
            return
        try:
            for conn, t_ns, data in self.reader.messages(connections=conns, start=start_ns):
                yield conn.topic, conn.msgtype, t_ns, data
        except (AnyReaderError, ReaderError, OSError, ValueError, KeyError) as exc:
            raise BagError(f"{self.path}: cannot read messages: {first_line(exc)}") from None

    def _decoder(self, topic: str, msgtype: str, fields: dict, cache: dict):
        """The decoder of ``topic``: only its ``fields[topic]`` (bag.fields) when given,
        else rosbags' whole message."""
        key = (topic, msgtype)
        if key not in cache:
            cache[key] = lambda data, t=msgtype: self.reader.deserialize(data, t)
            if fields.get(topic):
                try:
                    cache[key] = FieldDecoder(self.reader.typestore, msgtype, fields[topic])
                except (ValueError, KeyError):
                    pass                      # a layout it cannot step over: decode it whole
        return cache[key]

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 fields: dict[str, tuple] | None = None) -> Iterator[tuple[str, int, object]]:
        """(topic, receive time [ns], decoded message) in receive-time order (see
        :meth:`raw_messages` for ``start_ns``). ``fields`` (topic -> field names) decodes
        only those top-level fields of a topic's messages (bag.fields.FieldDecoder)."""
        cache: dict = {}
        for topic, msgtype, t_ns, data in self.raw_messages(topics, start_ns):
            try:
                msg = self._decoder(topic, msgtype, fields or {}, cache)(data)
            except (AnyReaderError, SerdeError, KeyError, ValueError, IndexError,
                    struct.error) as exc:
                raise BagError(f"{self.path}: cannot decode a {msgtype} message on {topic}: "
                               f"{first_line(exc)}") from None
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
