"""Repairing a bag: :func:`repair` rebuilds a complete bag from what an MCAP file holds
up to its last complete record (a recorder killed with SIGKILL leaves no summary and no
metadata.yaml)."""
from __future__ import annotations

import shutil
import struct
from dataclasses import dataclass
from pathlib import Path

from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import (Stores, TypesysError, get_types_from_idl, get_types_from_msg,
                             get_typestore)

from .errors import BagError, first_line
from .writer import BagSink

__all__ = ["repair", "RepairResult"]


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
            return True, first_line(exc)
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
        try:
            if tmp_root.exists():
                shutil.rmtree(tmp_root)
            tmp_root.mkdir()
        except OSError as exc:
            raise BagError(f"{path}: cannot repair it in place: cannot write into "
                           f"{bag_dir.parent} ({exc.strerror}); give --out DIR somewhere "
                           "writable") from None
        build = tmp_root / bag_dir.name
    store = get_typestore(Stores.EMPTY)
    try:
        sink = BagSink(build, store)
    except OSError as exc:
        if tmp_root is not None:
            shutil.rmtree(tmp_root, ignore_errors=True)
        raise BagError(f"{build}: cannot create the repaired bag ({exc.strerror})") from None
    truncated, reason = False, ""
    try:
        for f in files:
            t, r = _copy_mcap(f, sink, store)
            truncated, reason = truncated or t, reason or r
        if not sink.message_count:
            why = (f"the recording was cut ({reason}) inside its first chunk" if truncated
                   else "the MCAP holds none")
            raise BagError(f"{path}: no complete message to keep ({why}); nothing written, "
                           f"{path} left as it was")
        sink.close()
    except BaseException:
        sink.abort()       # nothing of a failed repair is left behind, the source untouched
        shutil.rmtree(tmp_root if tmp_root is not None else build, ignore_errors=True)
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
