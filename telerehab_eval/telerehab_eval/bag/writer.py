"""Writing a bag: :class:`BagSink` puts raw CDR messages into a new rosbag2 bag."""
from __future__ import annotations

import errno as _errno
import os
from pathlib import Path
from typing import Sequence

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer, WriterError
from rosbags.typesys import TypesysError

from .errors import BagError, first_line
from .typestore import make_typestore

__all__ = ["BagSink", "BAG_VERSION"]

BAG_VERSION = 9                        # rosbag2 metadata version of Jazzy

_STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
COMPRESSIONS = ("none", "zstd")


class BagSink:
    """Writes raw CDR messages into a new rosbag2 bag at ``path``.

    ``write(topic, msgtype, data, t_ns)`` adds the topic's connection on first use
    (or use :meth:`add_topic` first to record its offered QoS); ``close()`` completes
    the bag (MCAP summary and metadata.yaml). rosbags' MCAP writer buffers messages in
    1 MiB chunks; the sink flushes the file after each completed chunk, so a process
    killed mid-way leaves a file that :func:`repair` reads up to the last chunk.

    ``compression`` "zstd" compresses each MCAP chunk with zstd (rosbag2's MCAP storage
    compression: the file stays an MCAP file that any MCAP reader indexes, its metadata
    says no file or message compression); "none" writes the chunks as they are.

    A failing write (disk full, I/O error) aborts the writer and raises
    :class:`BagError` naming the error; the sink is then closed. ``writer`` injects a
    writer object with the rosbags Writer interface (tests).
    """

    def __init__(self, path: str | Path, typestore=None, *, storage: str = "mcap",
                 version: int = BAG_VERSION, writer=None, compression: str = "none"):
        self.path = Path(path)
        self.typestore = typestore if typestore is not None else make_typestore()
        if writer is None:
            if storage not in _STORAGES:
                raise BagError(f"storage '{storage}' is not one of {', '.join(_STORAGES)}")
            if self.path.exists():
                raise BagError(f"{self.path} exists already (a bag is never overwritten)")
            if compression not in COMPRESSIONS or (compression != "none" and storage != "mcap"):
                raise BagError(f"compression '{compression}' is not one of "
                               f"{', '.join(COMPRESSIONS)} (zstd: mcap storage only)")
            try:
                writer = Writer(self.path, version=version, storage_plugin=_STORAGES[storage])
                if compression == "zstd":
                    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            except WriterError as exc:
                raise BagError(f"{self.path}: {first_line(exc)}") from None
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
            reason = first_line(exc)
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
