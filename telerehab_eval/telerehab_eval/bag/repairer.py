"""Repairing a bag: :func:`repair` rebuilds a complete bag from what its MCAP files hold
up to their last complete record (a recorder killed with SIGKILL leaves no summary and no
metadata.yaml), keeping the pieces of a split bag as pieces."""
from __future__ import annotations

import shutil
import struct
from dataclasses import dataclass
from pathlib import Path

from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import (Stores, TypesysError, get_types_from_idl, get_types_from_msg,
                             get_typestore)

from .errors import BagError, first_line
from .lock import LOCK_NAME
from .pieces import merge_metadata, piece_metadata, pieces_of, write_metadata
from .reader import check_not_written
from .writer import BagSink

__all__ = ["repair", "RepairResult"]


@dataclass(frozen=True)
class RepairResult:
    """What :func:`repair` recovered: the new bag and its messages per topic."""

    path: Path
    counts: dict
    truncated: bool           # the source ended inside a record (data after it is lost)
    reason: str = ""          # why reading stopped early
    files: tuple = ()         # the bag's files (pieces), in order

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
    files = pieces_of(path)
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
            return True, first_line(exc)
    return False, ""


@dataclass
class _Piece:
    """One MCAP file of the bag: where it is, its name in the repaired bag, its own
    metadata once complete (kept as it is) or rebuilt (``built``: the new file)."""

    src: Path
    name: str
    meta: dict | None = None
    built: Path | None = None


def _rebuild(piece: _Piece, work: Path, store) -> tuple[bool, str]:
    """Copy what ``piece.src`` holds up to its last complete record into a new file of
    the same name in ``work``; returns (truncated, reason). A piece with no complete
    message is left without a file (``built`` None)."""
    folder = work / Path(piece.name).stem
    try:
        sink = BagSink(folder, store)
    except OSError as exc:
        raise BagError(f"{folder}: cannot create the repaired piece ({exc.strerror})") from None
    try:
        try:
            truncated, reason = _copy_mcap(piece.src, sink, store)
        except BagError:
            if piece.src.parent.name == piece.src.stem and piece.src.stat().st_size < 64:
                # the piece being written when its writer died, cut before its header
                truncated, reason = True, f"{piece.name} ends before its first record"
            else:
                raise
        if sink.message_count:
            sink.close()
        else:
            sink.abort()
    except BaseException:
        sink.abort()
        raise
    if sink.message_count:
        piece.built = folder / piece.name
        piece.meta = piece_metadata(piece.built)
    return truncated, reason


def _plan(path: Path) -> list[_Piece]:
    pieces = [_Piece(f, f.name, piece_metadata(f)) for f in _mcap_files(path)]
    names = [p.name for p in pieces]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise BagError(f"{path}: two pieces named {twice[0]} (one complete, one in its "
                       "folder): move one away first")
    return pieces


def _work_folder(path: Path, where: Path) -> Path:
    work = where / ".repairing"
    try:
        if work.exists():
            shutil.rmtree(work)
        work.mkdir()
    except OSError as exc:
        raise BagError(f"{path}: cannot repair it in place: cannot write into {where} "
                       f"({exc.strerror}); give --out DIR somewhere writable") from None
    return work


def repair(path: str | Path, out: str | Path | None = None) -> RepairResult:
    """Rebuild a complete bag from an MCAP recording that was not closed (SIGKILL,
    power loss) or whose metadata.yaml is missing or wrong.

    ``path`` is the bag folder (or a bare .mcap file). Each MCAP piece of it (bag.pieces:
    one file, or the pieces of a split bag with the one that was being written) that is
    complete (summary and its own rosbag2 metadata) is kept as it is; one that is not is
    rebuilt: the mcap library's stream reader reads it up to the last complete record -
    the rest of a cut chunk is lost - and rosbags' writer writes it again with the same
    topics, types, QoS and receive times (a piece with no complete message is left out).
    metadata.yaml is then written listing every piece (bag.pieces.merge_metadata). With
    ``out`` the bag is created there (it must not exist); a bare file's goes into the
    folder named after it; otherwise the folder is repaired in place. A bag that a live
    process is still writing is refused (bag.lock); so is one with nothing to keep.
    """
    path = Path(path)
    check_not_written(path)
    pieces = _plan(path)
    in_place = out is None and path.is_dir()
    target = path if in_place else Path(out) if out is not None else path.parent / path.stem
    if not in_place:
        if target.exists():
            raise BagError(f"{target} exists already (a bag is never overwritten)")
        try:
            target.mkdir(parents=True)
        except OSError as exc:
            raise BagError(f"{target}: cannot create the repaired bag ({exc.strerror})") \
                from None
    work = None
    try:
        store = get_typestore(Stores.EMPTY)
        truncated, reason = False, ""
        for piece in pieces:
            if piece.meta is None:
                work = work or _work_folder(path, target)
                t, r = _rebuild(piece, work, store)
                truncated, reason = truncated or t, reason or r
        kept = [p for p in pieces if p.meta is not None]
        if not kept:
            why = (f"the recording was cut ({reason}) inside its first chunk" if truncated
                   else "the MCAP holds none")
            raise BagError(f"{path}: no complete message to keep ({why}); nothing written, "
                           f"{path} left as it was")
        meta = merge_metadata([p.meta for p in kept])
        _assemble(pieces, target, in_place)
        write_metadata(target, meta)
    except BaseException:
        if not in_place:
            shutil.rmtree(target, ignore_errors=True)
        raise
    finally:
        if work is not None:
            shutil.rmtree(work, ignore_errors=True)
    counts = {t["topic_metadata"]["name"]: 0 for t in meta["topics_with_message_count"]}
    for t in meta["topics_with_message_count"]:
        counts[t["topic_metadata"]["name"]] += t["message_count"]
    return RepairResult(target, counts, truncated, reason, tuple(meta["relative_file_paths"]))


def _assemble(pieces: list[_Piece], target: Path, in_place: bool) -> None:
    """Put every piece into ``target`` under its name: a rebuilt one moved there (in
    place replacing the cut one), a complete one copied (in place: moved up from the
    folder it was written in); in place, a piece with nothing complete is removed, with
    the folder it was written in and a dead writer's lock file."""
    for piece in pieces:
        dest = target / piece.name
        if piece.built is not None:
            piece.built.replace(dest)
        elif piece.meta is not None and not in_place:
            shutil.copyfile(piece.src, dest)
        elif piece.meta is not None and piece.src != dest:
            piece.src.replace(dest)
        elif piece.meta is None and in_place:
            piece.src.unlink()
        if in_place and piece.src.parent != target:
            shutil.rmtree(piece.src.parent, ignore_errors=True)
    if in_place:
        (target / LOCK_NAME).unlink(missing_ok=True)
