"""Bags split into pieces as rosbag2 splits them (issue #34): written by BagSink, read,
scored, plotted and repaired as one bag; every piece a complete MCAP file on its own; a bag
being written told apart from one whose writer was killed. No DDS."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader

from test_bag import EPOCH_NS, JS, JT, PARAMS, SAMPLE_QOS, TS, Run, cdr, joint_state, joint_torque
from telerehab_eval.bag import Bag, BagError, BagSink, repair
from telerehab_eval.bag.lock import LOCK_NAME, writer_of
from telerehab_eval.offline import score_bag

MS = 1_000_000


def _write(path, records, **split):
    """``records`` (topic, type, CDR, t) into a BagSink at ``path``, each topic with the
    sample QoS; the sink (closed)."""
    with BagSink(path, TS, **split) as sink:
        for topic, msgtype, data, t in records:
            if (topic, msgtype) not in sink.connections:
                sink.add_topic(topic, msgtype, [SAMPLE_QOS])
            sink.write(topic, msgtype, data, t)
    return sink


def _states(n, t0=EPOCH_NS, step=MS):
    """n joint states and n reflected torques, received ``step`` apart."""
    out = []
    for k in range(n):
        ns = t0 + k * step
        out.append(("/master/joint_states", JS, cdr(joint_state(ns, [k * 1e-3, 1.0])), ns))
        out.append(("/master/tau_refl", JT, cdr(joint_torque(ns, "reflected", [0.1, 0.2])),
                    ns + 1))
    return out


def _meta(path: Path) -> dict:
    return yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def _piece_messages(file: Path) -> list[tuple[str, int, bytes]]:
    """The messages of one piece read alone with rosbags' reader (a bare .mcap file)."""
    with Reader(file) as r:
        return [(c.topic, t, bytes(d)) for c, t, d in r.messages()]


def _as_written(records):
    return sorted((topic, t, bytes(data)) for topic, _, data, t in records)


def test_split_by_duration_keeps_every_message_once_in_pieces_readable_alone(tmp_path):
    """max_duration_ns 200 ms over a 1.2 s run: pieces bag_0.mcap ... listed in order in one
    metadata.yaml with their own counts and times; each piece a complete MCAP file (summary,
    chunk and message indexes, a schema and channel for every topic seen so far) that
    rosbags reads alone; together they hold every message written, once."""
    records = Run().records()
    path = tmp_path / "bag"
    sink = _write(path, records, max_duration_ns=200 * MS)
    meta = _meta(path)
    names = [f"bag_{k}.mcap" for k in range(len(meta["files"]))]
    assert len(names) >= 5 and meta["relative_file_paths"] == names
    assert sorted(p.name for p in path.iterdir()) == sorted(names + ["metadata.yaml"])
    seen: list = []
    topics_so_far: set = set()
    for info in meta["files"]:
        file = path / info["path"]
        got = _piece_messages(file)
        assert got and len(got) == info["message_count"]
        times = [t for _, t, _ in got]
        assert max(times) - min(times) <= 200 * MS
        assert info["starting_time"]["nanoseconds_since_epoch"] == min(times)
        with file.open("rb") as f:          # the mcap library, as Foxglove reads a file
            summary = make_reader(f).get_summary()
        assert summary.chunk_indexes and all(c.message_index_offsets
                                             for c in summary.chunk_indexes)
        topics_so_far |= {topic for topic, _, _ in got}
        assert {c.topic for c in summary.channels.values()} >= topics_so_far
        assert {s.name for s in summary.schemas.values()} >= {JS, JT}
        seen += got
    assert sorted(seen) == _as_written(records)
    assert meta["message_count"] == len(records) == sink.message_count
    with Bag(path) as bag:
        assert bag.verify() == sink.counts
        assert sorted((t, n, bytes(d)) for t, _, n, d in bag.raw_messages()) == \
            _as_written(records)


def test_split_by_size_ends_a_piece_at_the_first_chunk_past_the_size(tmp_path):
    """max_size 300 kB: a piece ends once its file reached the size; the file grows by
    whole 1 MiB chunks, so each piece but the last is one chunk (and its summary) above
    the size; the last holds what is left; nothing is lost."""
    records = _states(12000)
    path = tmp_path / "bag"
    _write(path, records, max_size=300_000)
    meta = _meta(path)
    sizes = [(path / f).stat().st_size for f in meta["relative_file_paths"]]
    assert len(sizes) >= 3
    assert all(300_000 <= s < 300_000 + 2**20 + 100_000 for s in sizes[:-1])
    assert sorted(m for f in meta["relative_file_paths"]
                  for m in _piece_messages(path / f)) == _as_written(records)


def test_no_split_is_the_one_file_of_before(tmp_path):
    """0 and 0 (the default): one file named after the folder, as rosbags writes it."""
    _write(tmp_path / "bag", _states(10))
    assert sorted(p.name for p in (tmp_path / "bag").iterdir()) == ["bag.mcap", "metadata.yaml"]
    assert _meta(tmp_path / "bag")["relative_file_paths"] == ["bag.mcap"]


def test_a_topic_that_appears_late_is_in_the_pieces_from_then_on(tmp_path):
    """Every topic is added to each new piece; a topic first written in piece 2 is not in
    pieces 0 and 1 and is in the bag's metadata with its count."""
    early = _states(300)
    late = [("/master/human_torque", JT, cdr(joint_torque(t, "patient", [0.0, 0.0])), t + 2)
            for topic, _, _, t in early[300:] if topic == "/master/joint_states"]
    path = tmp_path / "bag"
    _write(path, sorted(early + late, key=lambda r: r[3]), max_duration_ns=100 * MS)
    meta = _meta(path)
    channels = []
    for f in meta["relative_file_paths"]:
        with (path / f).open("rb") as fh:
            channels.append({c.topic for c in make_reader(fh).get_summary().channels.values()})
    assert "/master/human_torque" not in channels[0] and "/master/human_torque" in channels[-1]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    assert counts == {"/master/joint_states": 300, "/master/tau_refl": 300,
                      "/master/human_torque": 150}


def test_score_and_plots_of_a_split_bag_are_those_of_the_whole(tmp_path):
    """score_bag and the plots' data of a bag split in pieces equal those of the same
    messages in one file."""
    from telerehab_eval.plots import load_run
    records = Run().records()
    whole, split = tmp_path / "whole", tmp_path / "split"
    _write(whole, records)
    _write(split, records, max_duration_ns=150 * MS)
    assert len(_meta(split)["files"]) > 5
    assert score_bag(split, PARAMS) == score_bag(whole, PARAMS)
    a, b = load_run(whole, PARAMS), load_run(split, PARAMS)
    for series in ("state", "control", "tau_p", "tau_refl", "tp"):
        sa, sb = getattr(a, series), getattr(b, series)
        assert (sa.t == sb.t).all() and sa.values.keys() == sb.values.keys()
        for key in sa.values:
            assert ((sa.values[key] == sb.values[key]) | (sa.values[key] != sa.values[key])).all()


def _killed_split_bag(path: Path, records, cut: int = 5000) -> int:
    """A split bag as a SIGKILL leaves it: complete pieces, the open piece in its folder
    cut ``cut`` bytes short, no metadata.yaml. Returns the messages of the complete
    pieces."""
    sink = BagSink(path, TS, max_duration_ns=10_000 * MS)
    for topic, msgtype, data, t in records:
        sink.write(topic, msgtype, data, t)
    sink.flush()
    done = sum(p["message_count"] for p in sink.pieces)
    sink.abort()
    (cut_file,) = path.glob("bag_*/bag_*.mcap")
    cut_file.write_bytes(cut_file.read_bytes()[:-cut])
    (path / LOCK_NAME).write_text("4242\n")         # left by the killed writer, not held
    return done


def test_repair_of_a_killed_split_bag_keeps_its_pieces_and_lists_every_one(tmp_path):
    """No metadata.yaml, the open piece cut: repair keeps the complete pieces byte for
    byte, rebuilds the cut one up to its last complete chunk into bag_N.mcap, and writes
    metadata.yaml listing every piece; what it keeps is what was written, once."""
    records = _states(30000)       # 30 s: pieces of 10 s, about 3 chunks each
    path = tmp_path / "bag"
    done = _killed_split_bag(path, records)
    complete = {p.name: p.read_bytes() for p in path.glob("*.mcap")}
    assert len(complete) >= 2
    with pytest.raises(BagError, match="nobody is writing it .*repair it first"):
        Bag(path).open()
    result = repair(path)
    meta = _meta(path)
    assert meta["relative_file_paths"] == [f"bag_{k}.mcap" for k in range(len(complete) + 1)]
    assert result.files == tuple(meta["relative_file_paths"]) and result.truncated
    assert {n: (path / n).read_bytes() for n in complete} == complete
    assert sorted(p.name for p in path.iterdir()) == sorted(meta["relative_file_paths"]
                                                            + ["metadata.yaml"])
    with Bag(path) as bag:
        counts = bag.verify()
        kept = sorted((t, n, bytes(d)) for t, _, n, d in bag.raw_messages())
    assert counts == result.counts and done < sum(counts.values()) < len(records)
    assert set(kept) <= set(_as_written(records)) and len(set(kept)) == len(kept)


def test_repair_writes_a_lost_metadata_yaml_listing_every_piece(tmp_path, capsys):
    """A complete split bag without its metadata.yaml: repair (in place, or into --out)
    writes it again as the writer did, every piece kept as it is; the CLI counts the
    files."""
    from telerehab_launch import cli
    path = tmp_path / "bag"
    _write(path, _states(3000), max_duration_ns=500 * MS)
    before = _meta(path)
    (path / "metadata.yaml").unlink()
    repair(path, tmp_path / "copy")
    result = repair(path)
    assert not result.truncated and _meta(path) == before
    assert _meta(tmp_path / "copy") == before
    with Bag(tmp_path / "copy") as a, Bag(path) as b:
        assert a.verify() == b.verify() == result.counts
    (path / "metadata.yaml").unlink()
    assert cli.main(["repair", str(path)]) == 0
    assert capsys.readouterr().out == (f"{path}: 6000 messages on 2 topics in "
                                       f"{len(before['files'])} files\n")


def test_a_bag_being_written_is_not_called_broken(tmp_path):
    """Issue #33 item 15: a reader a second after a SIGKILL of a run said `repair it first`
    while the recorder was still closing the bag. While a writer holds the bag, score,
    plot and repair say so and leave it alone; once it closed the bag, it reads."""
    from telerehab_eval.plots import load_run
    path = tmp_path / "bag"
    sink = BagSink(path, TS, max_duration_ns=200 * MS)
    for topic, msgtype, data, t in Run().records():
        sink.write(topic, msgtype, data, t)
    assert writer_of(path) == os.getpid()
    line = f"{path}: process {os.getpid()} is still writing this bag"
    for read in (lambda: score_bag(path, PARAMS), lambda: load_run(path, PARAMS),
                 lambda: repair(path), lambda: Bag(path / "bag_0.mcap").open()):
        with pytest.raises(BagError, match=line) as err:
            read()
        assert "repair" not in str(err.value)
    sink.close()
    assert writer_of(path) is None and not (path / LOCK_NAME).exists()
    assert score_bag(path, PARAMS)["joints"]


def test_score_of_a_bag_being_written_is_one_line_and_exit_2(tmp_path, capsys):
    """The CLI: `telerehab score` of a bag a live process writes."""
    from telerehab_launch import cli
    path = tmp_path / "bag"
    with BagSink(path, TS) as sink:
        sink.write(*_states(1)[0])
        assert cli.main(["score", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"telerehab: error: {path}: process {os.getpid()} is still writing this bag "
                   "(a run records into it or is closing it); wait until it has finished"]


_WRITER = textwrap.dedent("""
    import sys, time
    from telerehab_eval.bag import BagSink
    sink = BagSink(sys.argv[1], max_duration_ns=100_000)
    header = bytes([0, 1, 0, 0]) + bytes(8) + bytes([1, 0, 0, 0, 0])   # CDR, empty frame_id
    for k in range(2000):
        sink.write("/x", "std_msgs/msg/Header", header, k * 1000)
    sink.flush()
    print("writing", flush=True)
    time.sleep(600)
""")


def test_a_killed_writer_leaves_a_bag_to_repair(tmp_path):
    """A writer in another process: while it lives its bag is being written; SIGKILL drops
    its lock, and the same bag is then one to repair."""
    path = tmp_path / "bag"
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "writing", proc.stderr.read()
        assert writer_of(path) == proc.pid
        with pytest.raises(BagError, match=f"process {proc.pid} is still writing"):
            Bag(path).open()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    assert writer_of(path) is None
    with pytest.raises(BagError, match="repair it first"):
        Bag(path).open()
    assert repair(path).message_count > 0
