"""Writing a bag: :class:`BagSink` puts raw CDR messages into a new rosbag2 bag, in one file
or split into pieces (``max_duration_ns`` / ``max_size``, as rosbag2's
``--max-bag-duration`` / ``--max-bag-size``: bag.pieces)."""
from __future__ import annotations

import errno as _errno
import os
import shutil
from pathlib import Path
from typing import Sequence

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer, WriterError
from rosbags.typesys import TypesysError

from .errors import BagError, first_line
from .lock import WriteLock
from .pieces import merge_metadata, piece_metadata, piece_name, write_metadata
from .typestore import make_typestore

__all__ = ["BagSink", "BAG_VERSION", "COMPRESSIONS"]

BAG_VERSION = 9                        # rosbag2 metadata version of Jazzy

_STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
COMPRESSIONS = ("none", "zstd")
_WRITE_ERRORS = (OSError, WriterError, TypesysError, KeyError, ValueError)


class BagSink:
    """Writes raw CDR messages into a new rosbag2 bag at ``path``.

    ``write(topic, msgtype, data, t_ns)`` adds the topic's connection on first use
    (or use :meth:`add_topic` first to record its offered QoS); ``close()`` completes
    the bag (MCAP summary and metadata.yaml). rosbags' MCAP writer buffers messages in
    1 MiB chunks; the sink flushes the file after each completed chunk, so a process
    killed mid-way leaves a file that :func:`repair` reads up to the last chunk. While it
    writes, the sink holds the bag's write lock (bag.lock): readers tell a bag being
    written from one whose writer was killed.

    ``compression`` "zstd" compresses each MCAP chunk with zstd (rosbag2's MCAP storage
    compression: the file stays an MCAP file that any MCAP reader indexes, its metadata
    says no file or message compression); "none" writes the chunks as they are.

    Splitting (MCAP only), as rosbag2's writer decides it before each message: with
    ``max_size`` [bytes] > 0 a piece is closed at the first message that finds its file at
    that size or more (the file grows by whole chunks: a piece ends at most one chunk and
    its summary above it), with ``max_duration_ns`` > 0 at the first message received more
    than that after the piece's first; that message opens the next piece, in which every
    topic is added again. Pieces are ``BAG_0.mcap``, ``BAG_1.mcap``, ... (bag.pieces); 0 and
    0 write the one file ``BAG.mcap`` of rosbags' writer. Every message is in exactly one
    piece.

    A failing write (disk full, I/O error) aborts the writer and raises
    :class:`BagError` naming the error; the sink is then closed. ``writer`` injects a
    writer object with the rosbags Writer interface (tests; one file).
    """

    def __init__(self, path: str | Path, typestore=None, *, storage: str = "mcap",
                 version: int = BAG_VERSION, writer=None, compression: str = "none",
                 max_duration_ns: int = 0, max_size: int = 0):
        self.path = Path(path)
        self.typestore = typestore if typestore is not None else make_typestore()
        self.split = bool(max_duration_ns or max_size)
        if writer is None:
            if storage not in _STORAGES:
                raise BagError(f"storage '{storage}' is not one of {', '.join(_STORAGES)}")
            if self.path.exists():
                raise BagError(f"{self.path} exists already (a bag is never overwritten)")
            if compression not in COMPRESSIONS or (compression != "none" and storage != "mcap"):
                raise BagError(f"compression '{compression}' is not one of "
                               f"{', '.join(COMPRESSIONS)} (zstd: mcap storage only)")
            if self.split and storage != "mcap":
                raise BagError(f"storage '{storage}': bags split into pieces are MCAP only")
        elif self.split:
            raise BagError("a split bag is written by rosbags' writer only")
        self._storage, self._version, self._compression = storage, version, compression
        self._max_ns = int(max_duration_ns) if max_duration_ns else 2**63
        self._max_size = int(max_size)
        self.connections: dict[tuple[str, str], Connection] = {}
        self.counts: dict[str, int] = {}
        self.error: BagError | None = None
        self.closed = False
        self.pieces: list[dict] = []        # the complete pieces' own metadata, in order
        self._topics: list[tuple] = []      # add_connection arguments, to add each again
        self._lock: WriteLock | None = None
        self._chunks = 0
        self._full = False                  # the open piece reached max_size
        self._piece_t0: int | None = None   # receive time of the open piece's first message
        self.writer = writer
        if self.split:
            try:
                self.path.mkdir(mode=0o755, parents=True)
            except OSError as exc:
                raise BagError(f"{self.path}: cannot create the bag: "
                               f"{first_line(exc)}") from None
            self._hold_lock()
            self._guard("cannot create the bag", self._open_piece)
        else:
            if writer is None:
                self.writer = self._new_writer(self.path)
            self._guard("cannot create the bag", self.writer.open)
            self._hold_lock()

    # -- internals
    def _new_writer(self, path: Path):
        try:
            writer = Writer(path, version=self._version, storage_plugin=_STORAGES[self._storage])
            if self._compression == "zstd":
                writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        except WriterError as exc:
            raise BagError(f"{path}: {first_line(exc)}") from None
        return writer

    def _hold_lock(self) -> None:
        if self.path.is_dir():
            try:
                self._lock = WriteLock(self.path)
            except OSError as exc:
                raise self._fail("cannot hold its write lock", exc) from None

    def _release_lock(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def _piece_folder(self) -> Path:
        # rosbags names the file after its folder: BAG/BAG_3/BAG_3.mcap, moved up when done
        return self.path / Path(piece_name(self.path, len(self.pieces))).stem

    def _open_piece(self) -> None:
        self.writer = self._new_writer(self._piece_folder())
        self.writer.open()
        self.connections = {}
        for topic, msgtype, kwargs in self._topics:
            self.connections[(topic, msgtype)] = self.writer.add_connection(
                topic, msgtype, **kwargs)
        self._chunks, self._full, self._piece_t0 = 0, False, None

    def _close_piece(self) -> None:
        """Complete the open piece and move its file into the bag folder."""
        folder = self._piece_folder()
        self.writer.close()
        file = self.path / f"{folder.name}.mcap"
        (folder / file.name).rename(file)
        shutil.rmtree(folder)
        meta = piece_metadata(file)
        if meta is None:
            raise ValueError(f"{file.name} holds no rosbag2 metadata after closing")
        self.pieces.append(meta)

    def _next_piece(self) -> None:
        self._close_piece()
        self._open_piece()

    def _fail(self, what: str, exc: BaseException) -> BagError:
        if isinstance(exc, OSError) and exc.errno is not None:
            reason = f"{os.strerror(exc.errno)} ({_errno.errorcode.get(exc.errno, exc.errno)})"
        else:
            reason = first_line(exc)
        self.error = BagError(f"{self.path}: {what}: {reason}")
        self.closed = True
        try:
            if self.writer is not None:
                self.writer.abort()
        except Exception:  # the writer is already broken; the first error is the one to report
            pass
        self._release_lock()
        return self.error

    def _guard(self, what: str, fn, *args):
        try:
            return fn(*args)
        except _WRITE_ERRORS as exc:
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
            self._full = 0 < self._max_size <= storage.bio.tell()

    # -- API
    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = (), *,
                  msgdef: str | None = None, rihs01: str | None = None) -> Connection:
        """Add the connection of ``topic`` (once per topic and type)."""
        self._check_open()
        key = (topic, msgtype)
        if key not in self.connections:
            if msgdef is None and msgtype not in self.typestore.fielddefs:
                raise BagError(f"{topic}: type {msgtype} is not known to the typestore")
            kwargs = dict(typestore=self.typestore, msgdef=msgdef, rihs01=rihs01,
                          offered_qos_profiles=list(offered_qos))
            self.connections[key] = self._guard(
                f"cannot add {topic}", lambda: self.writer.add_connection(topic, msgtype,
                                                                          **kwargs))
            self._topics.append((topic, msgtype, kwargs))
            self.counts.setdefault(topic, 0)
        return self.connections[key]

    def write(self, topic: str, msgtype: str, data: bytes | memoryview, t_ns: int) -> None:
        """Write one serialized (CDR) message received at ``t_ns``."""
        conn = self.connections.get((topic, msgtype))
        if conn is None:
            conn = self.add_topic(topic, msgtype)
        elif self.error is not None or self.closed:
            self._check_open()
        if self.split:
            if self._piece_t0 is None:
                self._piece_t0 = t_ns
            elif self._full or t_ns - self._piece_t0 > self._max_ns:
                self._guard("cannot start its next piece", self._next_piece)
                self._piece_t0 = t_ns
                conn = self.connections[(topic, msgtype)]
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
        if self.split:
            self._guard("cannot complete the bag", self._close_piece)
            write_metadata(self.path, merge_metadata(self.pieces))
        else:
            self._guard("cannot complete the bag", self.writer.close)
        self.closed = True
        self._release_lock()

    def abort(self) -> None:
        """Stop without completing the bag (it can still be repaired)."""
        if not self.closed:
            self.closed = True
            try:
                self.writer.abort()
            except Exception:
                pass
            self._release_lock()

    def __enter__(self) -> "BagSink":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False
