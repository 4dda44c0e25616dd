#!/usr/bin/env python3
"""What a split costs the recorder (issue #34): the messages of a recorded bag written again
through the recorder's BagSink, split into pieces of ``--messages`` messages; the CPU
(process time) of each piece's end (the piece completed, its file moved into the bag, the
next one opened with every topic), and of one message's write on average.

    python scripts/split_cost.py RUN/bag --compression zstd

Run it with the venv's Python. Writes into a temporary folder it removes.
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from telerehab_eval.bag import Bag, BagSink


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bag", type=Path, help="a recorded bag (its messages are written again)")
    ap.add_argument("--compression", default="none", choices=("none", "zstd"))
    ap.add_argument("--messages", type=int, default=10000, help="messages per piece")
    ap.add_argument("--pieces", type=int, default=6, help="pieces to end")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="split-cost-"))
    try:
        with Bag(args.bag) as bag:
            topics = bag.topics
            stream = bag.raw_messages()
            # the sink splits only when told to here: a duration no log time reaches
            sink = BagSink(tmp / "bag", compression=args.compression, max_duration_ns=2**62)
            for name, t in topics.items():
                sink.add_topic(name, t.msgtype, list(t.offered_qos))
            ends, writes, n = [], 0.0, 0
            for piece in range(args.pieces + 1):
                if piece:
                    t0 = time.process_time()
                    sink._next_piece()          # what write() does when a piece is due
                    ends.append(time.process_time() - t0)
                for _, (topic, msgtype, t_ns, data) in zip(range(args.messages), stream):
                    t0 = time.process_time()
                    sink.write(topic, msgtype, data, t_ns)
                    writes += time.process_time() - t0
                    n += 1
            sink.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"{len(topics)} topics, compression {args.compression}: the end of a piece "
          f"{' '.join(f'{e * 1e3:.0f}' for e in ends)} ms of CPU; a write "
          f"{writes / max(n, 1) * 1e6:.1f} us on average ({n} messages)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
