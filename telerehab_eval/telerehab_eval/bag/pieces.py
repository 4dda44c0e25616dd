"""The files of a split bag, as rosbag2 splits one: ``BAG/BAG_0.mcap``, ``BAG/BAG_1.mcap``,
... each a complete MCAP file (its own schemas, channels, chunk and message indexes,
summary), and one ``BAG/metadata.yaml`` that lists them all.

rosbags' writer writes one file per bag, named after its folder; a split bag is therefore
one rosbags bag per piece, written in a folder of its own inside the bag (``BAG/BAG_3/``,
so its file is ``BAG_3.mcap``) and moved up when complete. Each complete piece carries its
own rosbag2 metadata, as rosbags writes it into the MCAP file (the ``rosbag2`` metadata
record, ``serialized_metadata``); the bag's metadata.yaml is those of its pieces merged:
the files listed in order with their own start, duration and message count, the topics'
counts summed, the bag's start and duration over all of them. The recorder writes it when
the bag is complete, and `repair` when it rebuilds one.
"""
from __future__ import annotations

import re
import struct
from pathlib import Path

import yaml

from .errors import BagError, first_line

__all__ = ["piece_name", "piece_index", "pieces_of", "open_piece", "piece_metadata",
           "merge_metadata", "write_metadata", "METADATA"]

METADATA = "metadata.yaml"
_NO_TIME = 2**63 - 1            # rosbags' starting time of a file without messages
# libyaml's safe loader and dumper where PyYAML has them (ten times faster: a piece's
# metadata is read when it closes, in the recorder)
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def piece_name(bag: Path, index: int) -> str:
    """The file name of piece ``index`` of the bag in folder ``bag`` (rosbag2's)."""
    return f"{bag.name}_{index}.mcap"


def piece_index(file: Path) -> tuple[int, str]:
    """Sort key of a piece: the number at the end of its name (``bag_10`` after
    ``bag_9``), then the name."""
    m = re.search(r"_(\d+)$", file.stem)
    return (int(m.group(1)) if m else -1, file.name)


def open_piece(bag: Path) -> list[Path]:
    """The piece still being written (or cut by a kill): ``BAG/X/X.mcap``."""
    return [d / f"{d.name}.mcap" for d in bag.iterdir()
            if d.is_dir() and (d / f"{d.name}.mcap").is_file()]


def pieces_of(bag: Path) -> list[Path]:
    """Every MCAP file of the bag folder ``bag`` in piece order: the complete pieces and
    the one that was being written."""
    return sorted(list(bag.glob("*.mcap")) + open_piece(bag), key=piece_index)


def piece_metadata(file: Path) -> dict | None:
    """The rosbag2 metadata a complete MCAP piece carries (its ``rosbag2`` metadata
    record, as rosbags writes it), or None: the file is cut (no summary) or holds none."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    try:
        with file.open("rb") as f:
            reader = make_reader(f)
            if reader.get_summary() is None:
                return None
            for record in reader.iter_metadata():
                text = record.metadata.get("serialized_metadata") if record.name == "rosbag2" \
                    else None
                if text:
                    meta = yaml.load(text, Loader=_LOADER)
                    return meta if isinstance(meta, dict) and meta.get("files") else None
    except (McapError, OSError, EOFError, struct.error, ValueError, yaml.YAMLError):
        return None
    return None


def _end(info: dict) -> int:
    return info["starting_time"]["nanoseconds_since_epoch"] + info["duration"]["nanoseconds"]


def merge_metadata(pieces: list[dict]) -> dict:
    """One bag's rosbag2 metadata (the ``rosbag2_bagfile_information`` mapping) from its
    pieces' own, in piece order: files and paths concatenated, counts summed per topic,
    start and duration over every file that holds a message."""
    if not pieces:
        raise BagError("a bag needs at least one file")
    files = [f for p in pieces for f in p["files"]]
    topics: dict[tuple[str, str], dict] = {}
    for p in pieces:
        for t in p["topics_with_message_count"]:
            key = (t["topic_metadata"]["name"], t["topic_metadata"]["type"])
            if key in topics:
                topics[key]["message_count"] += t["message_count"]
            else:
                topics[key] = dict(t)
    timed = [f for f in files if f["message_count"]]
    start = min((f["starting_time"]["nanoseconds_since_epoch"] for f in timed),
                default=_NO_TIME)
    end = max((_end(f) for f in timed), default=start)
    return {**pieces[0],
            "relative_file_paths": [f["path"] for f in files],
            "files": files,
            "message_count": sum(f["message_count"] for f in files),
            "starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": end - start if timed else 0},
            "topics_with_message_count": list(topics.values())}


def write_metadata(bag: Path, info: dict) -> None:
    """Write ``bag/metadata.yaml`` (whole or not at all: a temporary file renamed)."""
    tmp = bag / f".{METADATA}.tmp"
    try:
        tmp.write_text(yaml.dump({"rosbag2_bagfile_information": info}, Dumper=_DUMPER,
                                 default_flow_style=False, sort_keys=False), "utf-8")
        tmp.replace(bag / METADATA)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise BagError(f"{bag}: cannot write {METADATA}: {first_line(exc)}") from None
