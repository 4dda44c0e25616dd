#!/usr/bin/env python3
"""Each piece of a recorded bag read on its own (issue #34): per file of the bag, its bytes,
the messages rosbags' reader gives for that file alone, and the messages Foxglove's MCAP
library (`mcap`, the Python reader of the MCAP project) gives for it, against the count in
the file's own summary; across the pieces, every stamp of every per-sample topic once,
their number against the plant's steps (the run's metrics.json beside the bag, if it is
there). With ``--zstd K`` each of the first K files is also written again alone through the
recorder's BagSink with zstd chunks: its bytes against the file's, and the copy's message
count by the MCAP library.

    python scripts/bag_pieces_check.py RUN/bag
    python scripts/bag_pieces_check.py RUN/bag --no-check --zstd 1

Run it with the venv's Python. The rewrite goes to a temporary folder it removes.
"""
from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from collections import Counter
from pathlib import Path

from mcap.reader import make_reader
from rosbags.rosbag2 import Reader

from telerehab_eval.bag import BagSink
from telerehab_eval.bag.pieces import pieces_of
from telerehab_eval.recorder_core import STAMPED_STREAMS, cdr_stamp

PER_SAMPLE = STAMPED_STREAMS - {"/clock"}


def check(bag: Path, steps: int | None) -> bool:
    """Print the table of ``bag``'s pieces; True when every check holds."""
    print(f"\n{bag}: | piece | MB | messages (rosbags) | messages (mcap) | summary count | "
          "read s |\n|---|---|---|---|---|---|")
    stamps: dict[str, Counter] = {}
    ok = True
    total = 0
    pieces = pieces_of(bag)
    if not pieces:
        raise SystemExit(f"{bag}: no .mcap file")
    for piece in pieces:
        t0 = time.monotonic()
        n_rosbags = 0
        with Reader(piece) as r:
            for conn, _, data in r.messages():
                n_rosbags += 1
                if conn.topic in PER_SAMPLE:
                    stamps.setdefault(conn.topic, Counter())[cdr_stamp(bytes(data))] += 1
        with open(piece, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            counted = summary.statistics.message_count if summary and summary.statistics else None
            n_mcap = sum(1 for _ in reader.iter_messages())
        size = piece.stat().st_size
        total += size
        ok &= n_rosbags == n_mcap == counted
        print(f"| {piece.name} | {size / 1e6:.1f} | {n_rosbags} | {n_mcap} | {counted} | "
              f"{time.monotonic() - t0:.1f} |")
    print(f"bag {total / 1e6:.1f} MB in {len(pieces)} files; each file's three counts "
          f"equal: {ok}")
    once = True
    for topic in sorted(stamps):
        c = stamps[topic]
        twice = sum(1 for v in c.values() if v > 1)
        if twice or (steps is not None and len(c) != steps):
            once = False
            print(f"  {topic}: {len(c)} stamps, {twice} more than once, plant steps {steps}")
    print(f"every stamp of the {len(stamps)} per-sample topics once across the files"
          f"{'' if steps is None else f', {steps} of each'}: {once}")
    return ok and once


def rewrite_zstd(piece: Path, into: Path) -> tuple[int, int]:
    """The messages of one file ``piece`` (read alone by rosbags) written again through the
    recorder's BagSink with zstd chunks, one file; (its bytes, the copy's messages by the
    MCAP library, which must be the piece's)."""
    out = into / piece.stem
    with Reader(piece) as r:
        sink = BagSink(out, compression="zstd")
        for c in r.connections:
            sink.add_topic(c.topic, c.msgtype,
                           list(getattr(c.ext, "offered_qos_profiles", []) or []))
        for conn, t_ns, data in r.messages():
            sink.write(conn.topic, conn.msgtype, bytes(data), t_ns)
        sink.close()
    files = list(out.glob("*.mcap"))
    with open(files[0], "rb") as f:
        n = sum(1 for _ in make_reader(f).iter_messages())
    return sum(f.stat().st_size for f in files), n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bag", type=Path, help="a recorded bag folder")
    ap.add_argument("--zstd", type=int, default=0, metavar="K",
                    help="also write each of the first K files again alone with zstd chunks")
    ap.add_argument("--check", action=argparse.BooleanOptionalAction, default=True,
                    help="read every file (--no-check: only the --zstd copies)")
    args = ap.parse_args()
    metrics = args.bag.parent / "metrics.json"
    steps = (json.loads(metrics.read_text()).get("run", {}).get("plant", {}).get("samples")
             if metrics.exists() else None)
    ok = check(args.bag, steps) if args.check else True
    if args.zstd:
        tmp = Path(tempfile.mkdtemp(prefix="bag-zstd-"))
        try:
            print(f"\n| piece | MB | zstd MB | zstd / none | messages (mcap, the copy) |\n"
                  "|---|---|---|---|---|")
            for piece in pieces_of(args.bag)[:args.zstd]:
                size, n = rewrite_zstd(piece, tmp)
                with open(piece, "rb") as f:
                    want = make_reader(f).get_summary().statistics.message_count
                ok &= n == want
                print(f"| {piece.name} | {piece.stat().st_size / 1e6:.1f} | {size / 1e6:.1f} | "
                      f"{size / piece.stat().st_size:.3f} | {n} of {want} |")
                shutil.rmtree(tmp / piece.stem, ignore_errors=True)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
