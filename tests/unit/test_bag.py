"""Bags without DDS: writing (BagSink), reading, repair, offline scoring (telerehab_eval.bag,
telerehab_eval.offline)."""
from __future__ import annotations

import errno
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer

from telerehab_common.timing import SampleGrid
from telerehab_eval.bag import Bag, BagError, BagSink, make_qos, make_typestore, repair
from telerehab_eval.metrics import TelepresenceScore, TrackingScore
from telerehab_eval.offline import JOINT_KEYS, OFFLINE_PARAMS, load_params, score_bag

TS = make_typestore()
T = TS.types
EPOCH_NS = 1_700_000_000_123_000_000
PERIOD_NS = 1_000_000
NAMES = ["elbow", "wrist"]
SAMPLE_QOS = make_qos("keep_last", 1000, "reliable", "transient_local")
JS = "sensor_msgs/msg/JointState"
CS = "telerehab_msgs/msg/ControllerState"
JT = "telerehab_msgs/msg/JointTorque"
HDR, SCORE = "std_msgs/msg/Header", "telerehab_msgs/msg/Score"


def _header(ns: int):
    sec, nsec = divmod(ns, 1_000_000_000)
    return T[HDR](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="")


def _arr(values):
    return np.asarray(values, dtype=np.float64)


def joint_state(ns, q):
    z = _arr([0.0] * len(q))
    return T[JS](header=_header(ns), name=list(NAMES), position=_arr(q), velocity=z, effort=z)


def controller_state(ns, q_imp):
    z = _arr([0.0] * len(q_imp))
    return T[CS](header=_header(ns), controller="arii", name=list(NAMES), position_desired=z,
                 velocity_desired=z, acceleration_desired=z, position_impedance=_arr(q_imp),
                 velocity_impedance=z, impedance_error=z, impedance_error_rate=z, sliding_error=z,
                 tau_net=z, command_unsaturated=z, command=z, adapting=True, saturated=False,
                 fault=False, fault_reason="", rejected=False, rejected_reason="", estimate_names=[], estimates=_arr([]))


def joint_torque(ns, role, tau):
    return T[JT](header=_header(ns), role=role, name=list(NAMES), torque=_arr(tau))


def final_score(ns):
    return T[SCORE](header=_header(ns), scenario="exo-tele", controller="arii", strategy="htr",
                    mode="lockstep", seed=7, duration_s=1.0, final=True, rejected_samples=0, unscored_samples=0, joints=[], regions=[])


def cdr(msg):
    return bytes(TS.serialize_cdr(msg, msg.__msgtype__))


class Run:
    """Synthetic samples of a bilateral run (2 joints) with a few unusable parts."""

    def __init__(self, n=1200, seed=3):
        rng = np.random.default_rng(seed)
        t = np.arange(n) * PERIOD_NS * 1e-9
        self.stamps = [EPOCH_NS + k * PERIOD_NS for k in range(n)]
        self.q_imp = np.stack([0.3 * np.sin(2.0 * t), 0.2 * np.sin(3.0 * t + 0.5)], axis=1)
        self.q = self.q_imp + rng.normal(0.0, 0.01, (n, 2))
        self.tau_p = rng.normal(0.0, 0.5, (n, 2))
        self.tau_refl = -self.tau_p + rng.normal(0.0, 0.05, (n, 2))
        self.bad_q = {n // 12}        # NaN position: the sample is unscored (counted)
        self.bad_refl = {n // 6}      # wrong length
        self.no_ctrl = {n // 4}       # controller state missing
        self.q[n // 12, 1] = np.nan

    def records(self, telepresence=True, start=True, score=True):
        """(topic, type, CDR, receive ns) in a receive order where the controller state
        of sample k arrives after the joint state of sample k + 1."""
        out = []
        t = EPOCH_NS
        if start:
            out.append(("/telerehab/start", HDR, cdr(_header(EPOCH_NS)), t))
        for k, ns in enumerate(self.stamps):
            out.append(("/master/joint_states", JS, cdr(joint_state(ns, self.q[k])), t + 1))
            if telepresence:
                tau_p = joint_torque(ns, "patient", self.tau_p[k])
                out.append(("/master/human_torque", JT, cdr(tau_p), t + 2))
                refl = self.tau_refl[k][:1] if k in self.bad_refl else self.tau_refl[k]
                tau_refl = joint_torque(ns, "reflected", refl)
                out.append(("/master/tau_refl", JT, cdr(tau_refl), t + 3))
            if k > 0 and k - 1 not in self.no_ctrl:
                out.append(("/master/controller_state", CS,
                            cdr(controller_state(self.stamps[k - 1], self.q_imp[k - 1])), t + 4))
            t += PERIOD_NS
        out.append(("/master/controller_state", CS,
                    cdr(controller_state(self.stamps[-1], self.q_imp[-1])), t))
        if score:
            out.append(("/eval/score", SCORE, cdr(final_score(t)), t + 1))
        return out

    def expected(self, params, telepresence=True):
        """The scores computed directly with the metric classes, in stamp order."""
        period = params["period"]
        expected = int(round(params["duration"] / period))
        unusable = set(self.bad_q) | (set(self.bad_refl) if telepresence else set())
        grid = SampleGrid.of(EPOCH_NS, period)
        track = TrackingScore(NAMES)
        tp = TelepresenceScore(NAMES, params["bilateral_start"],
                               params.get("region_f_threshold", math.radians(0.5)))
        last = None
        unscored = 0
        for k, ns in enumerate(self.stamps):
            if k in self.no_ctrl:        # never complete
                continue
            last = ns
            if k in unusable:            # complete, not scored, counted
                unscored += 1
            else:
                track.update(self.q[k], self.q_imp[k])
                if telepresence:
                    tp.update(grid.time(grid.tick(ns)), self.q_imp[k], self.tau_p[k],
                              self.tau_refl[k])
            if track.count + unscored >= expected:
                break
        tpr = tp.result() if telepresence else [{}] * 2
        joints = []
        for m, t in zip(track.result(), tpr):
            joints.append({"name": m.name, "xi_max_deg": m.xi_max_deg, "xi_rmse_deg": m.xi_rmse_deg,
                           "q_imp_max_deg": m.q_imp_max_deg, "q_imp_min_deg": m.q_imp_min_deg,
                           "tp_max_nm": t.get("tp_max_nm"), "tp_rmse_nm": t.get("tp_rmse_nm"),
                           "region_e_start_s": t.get("region_e_start_s"),
                           "region_f_start_s": t.get("region_f_start_s"), "samples": m.samples})
        return joints, grid.time(grid.tick(last) + 1)


def write_bag(path, records, storage=StoragePlugin.MCAP):
    """A bag written with rosbags directly (as another tool would)."""
    with Writer(path, version=9, storage_plugin=storage) as w:
        conns = {}
        for topic, msgtype, data, t in records:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=TS,
                                                offered_qos_profiles=[SAMPLE_QOS])
            w.write(conns[topic], t, data)
    return path


PARAMS = {"joint_names": NAMES, "period": 0.001, "duration": 1.0, "mode": "lockstep",
          "telepresence": True, "bilateral_start": [0.2, 0.4]}


def test_score_bag_equals_the_metric_classes(tmp_path):
    """score_bag of a telepresence bag equals TrackingScore/TelepresenceScore fed directly."""
    run = Run()
    bag = write_bag(tmp_path / "bag", run.records())
    got = score_bag(bag, PARAMS)
    joints, duration = run.expected(PARAMS)
    assert got["joints"] == joints
    assert [list(j) for j in got["joints"]] == [list(JOINT_KEYS)] * 2
    assert (got["unscored_samples"], got["rejected_samples"], got["warnings"]) == (2, 0, [])
    assert got["joints"][0]["samples"] + got["unscored_samples"] == 1000   # cut at duration / period
    assert got["joints"][0]["region_f_start_s"] is not None and got["joints"][0]["tp_max_nm"] > 0
    assert got["duration_s"] == duration
    run_info = {k: got[k] for k in ("scenario", "controller", "strategy", "mode", "seed")}
    assert run_info == {"scenario": "exo-tele", "controller": "arii", "strategy": "htr",
                        "mode": "lockstep", "seed": 7}


def test_score_bag_reads_params_yaml_next_to_the_bag(tmp_path):
    """Without params, the launcher's DIR/params.yaml (/** and evaluator sections) is used."""
    run = Run(n=400)
    # (no final score: its 1 s is not the 0.35 s of these parameters, which score refuses)
    bag = write_bag(tmp_path / "bag", run.records(score=False))
    doc = {"telerehab": {"ros__parameters": {"nodes": ["evaluator"]}},
           "/**": {"ros__parameters": {"joint_names": NAMES, "period": 0.001, "duration": 0.35,
                                        "bilateral_start": [0.1, 0.2]}},
           "evaluator": {"ros__parameters": {"telepresence": True, "scenario": "exo-tele"}},
           "master_plant": {"ros__parameters": {"seed": 1, "limits": {"torque_max": [1.0, 1.0]}}}}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(doc))
    params = load_params(bag)
    assert params["duration"] == 0.35 and params["telepresence"] is True
    assert "limits.torque_max" not in params
    assert score_bag(bag) == score_bag(bag, params)
    assert score_bag(bag)["joints"] == run.expected(params)[0]


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3],
                         ids=["mcap", "sqlite3"])
def test_foreign_bag_with_tracking_topics_only(tmp_path, storage):
    """A rosbags-written bag with only joint_states + controller_state scores with params."""
    run = Run(n=500)
    records = run.records(telepresence=False, start=False, score=False)
    bag = write_bag(tmp_path / "bag", records, storage)
    params = {"period": 0.001, "duration": 10.0}
    got = score_bag(bag, params)
    joints, _ = run.expected({**params, "bilateral_start": [0.0, 0.0]}, telepresence=False)
    assert got["joints"] == joints
    assert got["joints"][1]["tp_max_nm"] is None and got["joints"][1]["region_e_start_s"] is None
    assert got["joints"][0]["samples"] == 500 - 2
    assert got["scenario"] is None and got["mode"] == "lockstep"


def test_missing_topics_are_named(tmp_path):
    """Telepresence on, but the bag has no tau_refl and no start: one line naming both."""
    run = Run(n=50)
    records = [r for r in run.records(start=False) if r[0] != "/master/tau_refl"]
    bag = write_bag(tmp_path / "bag", records)
    with pytest.raises(BagError, match=r"no messages on /master/tau_refl, /telerehab/start") as err:
        score_bag(bag, PARAMS)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("make, pattern", [
    (lambda d: d / "nothing", "no such bag"),
    (lambda d: d, r"not a rosbag2 bag \(no metadata.yaml\)"),
    (lambda d: (d / "notes.txt", (d / "notes.txt").write_text("hello"))[0], "not a rosbag2 bag"),
    (lambda d: (d / "x.mcap", (d / "x.mcap").write_bytes(b""))[0], "empty file"),
    (lambda d: (d / "x.mcap", (d / "x.mcap").write_text("not an mcap file at all"))[0],
     "cannot read bag"),
], ids=["missing", "empty-folder", "text-file", "empty-mcap", "not-mcap"])
def test_bad_paths_are_one_line_errors(tmp_path, make, pattern):
    """Missing path, empty folder, text file, empty and non-MCAP .mcap: one-line BagError."""
    path = make(tmp_path)
    with pytest.raises(BagError, match=pattern) as err:
        score_bag(path, PARAMS)
    assert "\n" not in str(err.value)


def test_missing_params_yaml_is_a_bag_error(tmp_path):
    """No params given and no params.yaml next to the bag: one line saying so."""
    bag = write_bag(tmp_path / "bag", Run(n=10).records())
    with pytest.raises(BagError, match="params.yaml: no such parameter file"):
        score_bag(bag)


def _sink_bag(path, n=16000, compression="none"):
    with BagSink(path, TS, compression=compression) as sink:
        sink.add_topic("/master/joint_states", JS, [SAMPLE_QOS])
        for k in range(n):
            ns = EPOCH_NS + k * PERIOD_NS
            sink.write("/master/joint_states", JS, cdr(joint_state(ns, [k * 1e-3, 1.0])), ns)
            refl = joint_torque(ns, "reflected", [0.1, 0.2])
            sink.write("/master/tau_refl", JT, cdr(refl), ns + 1)
    return sink


def test_bagsink_round_trip(tmp_path):
    """BagSink writes a bag whose metadata, QoS and decoded messages are as written."""
    sink = _sink_bag(tmp_path / "bag", n=300)
    assert sink.counts == {"/master/joint_states": 300, "/master/tau_refl": 300}
    with Bag(tmp_path / "bag") as bag:
        topics = bag.topics
        assert topics["/master/joint_states"].offered_qos == (SAMPLE_QOS,)
        assert bag.verify() == {"/master/joint_states": 300, "/master/tau_refl": 300}
        states = [m for topic, _, m in bag.messages(["/master/joint_states"])]
    assert [m.position[0] for m in states] == [k * 1e-3 for k in range(300)]
    with pytest.raises(BagError, match="exists already"):
        BagSink(tmp_path / "bag", TS)


def test_zstd_chunks_hold_the_same_messages_in_fewer_bytes(tmp_path):
    """compression zstd: every chunk of the MCAP file is zstd (the mcap library reads the
    bag, as Foxglove's reader does), rosbags reads the same messages as from an
    uncompressed bag, and the file is smaller."""
    from mcap.reader import make_reader
    plain, packed = _sink_bag(tmp_path / "plain", n=3000), tmp_path / "zstd"
    _sink_bag(packed, n=3000, compression="zstd")
    with (packed / "zstd.mcap").open("rb") as f:
        reader = make_reader(f)
        chunks = reader.get_summary().chunk_indexes
        assert chunks and {c.compression for c in chunks} == {"zstd"}
        assert sum(1 for _ in reader.iter_messages()) == plain.message_count
    with Bag(tmp_path / "plain") as a, Bag(packed) as b:
        assert b.verify() == a.verify()
        assert list(a.raw_messages()) == list(b.raw_messages())
    assert (packed / "zstd.mcap").stat().st_size < (tmp_path / "plain" / "plain.mcap").stat().st_size
    with pytest.raises(BagError, match="compression 'lz4' is not one of none, zstd"):
        BagSink(tmp_path / "other", TS, compression="lz4")


@pytest.mark.parametrize("compression", ["none", "zstd"])
@pytest.mark.parametrize("drop_metadata", [False, True])
def test_truncated_mcap_is_repaired(tmp_path, drop_metadata, compression):
    """An MCAP cut in half (and without metadata.yaml, as after SIGKILL) is rebuilt by repair
    up to its last complete chunk; metadata counts then equal the file's."""
    path = tmp_path / "bag"
    total = _sink_bag(path, compression=compression).message_count
    mcap = path / "bag.mcap"
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    if drop_metadata:
        (path / "metadata.yaml").unlink()
    with pytest.raises(BagError, match="repair") as err:
        Bag(path).open()
    assert "\n" not in str(err.value)
    result = repair(path)
    assert result.truncated and result.path == path
    assert 0 < result.message_count < total
    with Bag(path) as bag:
        counts = bag.verify()               # metadata == file, every message readable
        assert counts == result.counts
        assert sum(1 for _ in bag.messages()) == result.message_count
        assert bag.topics["/master/joint_states"].offered_qos == (SAMPLE_QOS,)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]   # no temporary folders left


def test_repair_of_a_complete_bag_keeps_everything(tmp_path):
    """repair into a new folder copies a complete bag unchanged in content."""
    path = tmp_path / "bag"
    _sink_bag(path, n=500)
    result = repair(path, tmp_path / "copy")
    assert not result.truncated and result.counts == {"/master/joint_states": 500,
                                                      "/master/tau_refl": 500}
    with Bag(path) as a, Bag(tmp_path / "copy") as b:
        assert list(a.raw_messages()) == list(b.raw_messages())


def test_repair_in_a_read_only_folder_is_one_line(tmp_path, monkeypatch, capsys):
    """Issue #33 item 7: `repair` of a bag in a read-only folder was an OSError traceback.
    (Root writes anywhere, so the folder's refusal is played by mkdir; a repair in place
    writes inside the bag's folder only.)"""
    from telerehab_launch import cli
    path = tmp_path / "bag"
    _sink_bag(path, n=3000)
    mcap = path / "bag.mcap"
    cut = mcap.read_bytes()[:-100]
    mcap.write_bytes(cut)
    real = Path.mkdir

    def read_only(self, *args, **kwargs):
        if self.parent == path:
            raise PermissionError(13, "Permission denied", str(self))
        return real(self, *args, **kwargs)
    monkeypatch.setattr(Path, "mkdir", read_only)
    assert cli.main(["repair", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"telerehab: error: {path}: cannot repair it in place: cannot write into "
                   f"{path} (Permission denied); give --out DIR somewhere writable"]
    assert sorted(p.name for p in path.iterdir()) == ["bag.mcap", "metadata.yaml"]
    assert mcap.read_bytes() == cut


def test_repair_rejects_non_mcap(tmp_path):
    """repair of an empty folder or a text file: one-line BagError."""
    with pytest.raises(BagError, match="no .mcap file"):
        repair(tmp_path)
    (tmp_path / "x.mcap").write_text("hello")
    with pytest.raises(BagError, match="not an MCAP file"):
        repair(tmp_path / "x.mcap", tmp_path / "out")


def test_a_failed_repair_leaves_nothing_behind(tmp_path):
    """repair of an empty .mcap into --out: one line, and no stub bag at --out."""
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(BagError, match="not an MCAP file"):
        repair(tmp_path / "empty.mcap", tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.mcap"]


@pytest.mark.parametrize("into", [None, "out"])
def test_a_repair_that_keeps_nothing_says_so_and_changes_nothing(tmp_path, into):
    """An MCAP cut inside its first chunk has no complete message: repair says so plainly
    (no '0 messages' success), writes nothing and leaves the cut bag as it was."""
    path = tmp_path / "bag"
    _sink_bag(path, n=300)
    mcap = path / "bag.mcap"
    cut = mcap.read_bytes()[:3000]
    mcap.write_bytes(cut)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    with pytest.raises(BagError, match="no complete message to keep .*inside its first chunk"
                                       ".*nothing written"):
        repair(path, tmp_path / into if into else None)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before
    assert mcap.read_bytes() == cut


class _FullDiskWriter:
    """A rosbags-Writer stand-in whose write fails like a full disk."""

    def __init__(self):
        self.aborted = False
        self.writes = 0

    def open(self):
        pass

    def add_connection(self, topic, msgtype, **kwargs):
        return object()

    def write(self, conn, t_ns, data):
        self.writes += 1
        if self.writes > 3:
            raise OSError(errno.ENOSPC, "No space left on device")

    def close(self):
        raise AssertionError("a failed sink must not be closed as complete")

    def abort(self):
        self.aborted = True


def test_bagsink_write_error_is_a_clear_bag_error(tmp_path):
    """OSError(ENOSPC) from the writer: BagError naming it, writer aborted, sink stays failed."""
    writer = _FullDiskWriter()
    sink = BagSink(tmp_path / "bag", TS, writer=writer)
    data = cdr(joint_torque(EPOCH_NS, "patient", [0.0, 0.0]))
    for _ in range(3):
        sink.write("/master/human_torque", JT, data, EPOCH_NS)
    with pytest.raises(BagError, match=r"write failed on /master/human_torque: "
                                       r"No space left on device \(ENOSPC\)") as err:
        sink.write("/master/human_torque", JT, data, EPOCH_NS)
    assert "\n" not in str(err.value) and writer.aborted and sink.closed
    assert sink.counts == {"/master/human_torque": 3}
    with pytest.raises(BagError, match="ENOSPC"):
        sink.write("/master/human_torque", JT, data, EPOCH_NS)
    sink.close()                            # no-op after the failure


def test_score_bag_counts_the_longest_saturated_stretch_of_each_site(tmp_path):
    """saturated_s: per site with recorded controller states, the longest run of
    consecutive saturated commands within the run (count x period), as the sweep's
    lock-up criterion; samples past the run's duration do not count."""
    from telerehab_eval.metrics import longest_run_s
    assert longest_run_s([], 0.001) == 0.0
    assert longest_run_s([True, True, False, True, True, True], 0.5) == 1.5
    run = Run()
    flags = {k: (100 <= k < 350) or (500 <= k < 600) or k >= 1000 for k in range(len(run.stamps))}
    slave = []
    for k, ns in enumerate(run.stamps):
        msg = controller_state(ns, [0.0, 0.0])
        msg.saturated = flags[k]
        slave.append(("/slave/controller_state", CS, cdr(msg), EPOCH_NS + k * PERIOD_NS + 5))
    records = sorted(run.records() + slave, key=lambda r: r[3])
    got = score_bag(write_bag(tmp_path / "bag", records), PARAMS)
    assert got["saturated_s"] == {"master": 0.0, "slave": 250 * 0.001}
    assert "slave" not in score_bag(write_bag(tmp_path / "single", run.records()),
                                    PARAMS)["saturated_s"]
