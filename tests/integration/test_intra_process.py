"""Intra-process delivery (telerehab_common.ros.intra) on real DDS: the local path, what
leaves the process, and a graph with the path on and off."""
from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

from telerehab_eval.bag import Bag

from harness import ChildProcess, node_env, read_in_other_process, telerehab
from intra_child import PLAIN_READER


def _child(case: str, domain_id: int) -> dict:
    """Run ``case`` of tests/integration/intra_child.py (the local path needs a process whose
    DDS participant was set up for it before rclpy.init: not this one) and return its JSON."""
    out = subprocess.run([sys.executable, str(Path(__file__).with_name("intra_child.py")), case],
                         env=node_env(domain_id), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    return json.loads(out.stdout.splitlines()[-1])


def test_local_path_in_order_once_and_a_reader_elsewhere_gets_every_sample(domain_id):
    """In one process the subscriptions get the published objects themselves, in publish
    order, once each (the raw one the codec's bytes); DDS is written only once a reader is
    in another process, which still gets the samples published before it came (the
    transient-local history the publisher kept), as the codec's bytes, which rclpy reads."""
    r = _child("order", domain_id)
    assert r["local_readers_matched"] == 0           # the participant ignores its own readers
    assert r["graph_subscribers"] == 2               # the graph still lists them
    assert r["writes_before_reader"] == 0            # nobody elsewhere: nothing written
    assert r["local"] == r["n"] and r["same_objects"] and r["raw_is_codec"]
    assert r["remote_is_codec"] and r["remote_rclpy_equal"] and r["remote"] == r["n"]
    assert r["dds_writes"] == r["n"]


def test_a_latched_sample_published_once_reaches_a_reader_that_comes_later(domain_id):
    """A latched loop topic published once: a reader in another process that matches
    afterwards still gets it (the executor asks for readers elsewhere; no publish does).
    The run's start is written to DDS at once, and reaches a late reader with no callback
    run since (a second graph on the domain gets it while this one stops)."""
    r = _child("latched", domain_id)
    assert r == {"kept_written_before": 0, "start_written_before": 1, "kept_got": True,
                 "start_got": True}


def test_a_wait_includes_only_subscriptions_a_publisher_elsewhere_feeds(domain_id):
    """With the local path on, a subscription whose publishers are all in the process is
    left out of the per-sample wait (its messages come from publish_local); once a
    publisher in another process appears it is waited on, and the samples that publisher
    sent before the executor noticed it arrive all the same, in order, typed and raw."""
    r = _child("remote_fed", domain_id)
    assert r["before"] == []
    assert r["after"] == ["/master/joint_states", "/master/joint_states"]
    assert r["remote_order"] == list(range(20)) and r["raw"] == 21


def test_local_queue_keeps_the_subscriptions_depth(domain_id):
    """A keep-last 2 subscription (the realtime loop's) gets the newest two of a burst."""
    r = _child("depth", domain_id)
    assert r["raw"] == 5 and r["got"] == [3, 4]


def test_path_off_every_hop_goes_through_dds(domain_id):
    """intra_process off: the same deliveries come over DDS (equal, not the same objects)."""
    r = _child("off", domain_id)
    assert r["equal"] and not r["any_same_object"] and r["local_deliveries"] == 0


_HEX = re.compile(r"(?:[0-9a-f]{2})+")
SHORT = ["/**.duration:=3.0", "/**.bilateral_start:=[2.0]", "reference.oscillation_end:=1.0",
         "reference.step_start:=[1.5]", "reference.step_count:=[1.0]",
         "reference.step_interval:=[1.0]", "reference.step_ramp:=[0.3]",
         "master_controller.adaptation_end:=1.0", "slave_controller.adaptation_end:=1.0"]


def _site_run(tmp_path, domain_id, name: str, intra: bool, reader_topics=(), extra=(),
              samples: int = 3000):
    out = tmp_path / name
    cmd = ["run", "qube-tele", "--compose", "site", "--out", str(out), "--domain-id",
           str(domain_id), "--quiet", "--no-progress", "--no-plot",
           "--set", f"/**.intra_process:={'true' if intra else 'false'}", *extra]
    for s in SHORT:
        cmd += ["--set", s]
    readers = [ChildProcess([sys.executable, "-c", PLAIN_READER, t, str(samples), kind],
                            node_env(domain_id)) for t, kind in reader_topics]
    try:
        for r in readers:       # subscribed before the graph starts
            _wait_for_line(r, "ready")
        res = telerehab(*cmd, timeout=600)
        assert res.returncode == 0, res.stderr[-3000:]
        for r, (topic, _kind) in zip(readers, reader_topics):
            if samples:
                assert r.proc.wait(timeout=60) == 0, r.output[-2000:]
            else:     # each as it comes: until it has what the bag has
                n = len(_bag_bytes(out / "bag", topic))
                deadline = time.monotonic() + 60
                while (got := sum(1 for x in r.lines if _HEX.fullmatch(x))) < n:
                    assert time.monotonic() < deadline, f"{got} of {n}: {r.output[-500:]}"
                    time.sleep(0.01)
    finally:
        for r in readers:
            r.stop()
    metrics = json.loads((out / "metrics.json").read_text())
    # the hex lines (a reader stopped with SIGINT ends with KeyboardInterrupt's lines)
    return metrics, out, [[bytes.fromhex(x) for x in r.lines if _HEX.fullmatch(x)]
                          for r in readers]


def _wait_for_line(child: ChildProcess, line: str, timeout: float = 60.0) -> None:
    """Poll the child's output for ``line`` (it has printed it, or died: fail)."""
    deadline = time.monotonic() + timeout
    while line not in child.lines:
        assert child.proc.poll() is None and time.monotonic() < deadline, child.output
        time.sleep(0.01)


def _bag_bytes(bag, topic: str) -> list[bytes]:
    with Bag(bag) as b:
        return [bytes(data) for _t, _type, _ns, data in b.raw_messages([topic])]


def test_graph_same_digits_with_the_path_on_and_off(tmp_path, domain_id):
    """qube-tele, one process per site, lockstep: the metrics are the same to the last digit
    with the local path on and off; the bag holds every sample of every loop topic (the
    slave's through its record relay) and scores as the run did, region by region."""
    on, out_on, _ = _site_run(tmp_path, domain_id, "on", True)
    off, _out_off, _ = _site_run(tmp_path, domain_id, "off", False)
    assert on["joints"] == off["joints"]
    assert on["joints"][0]["samples"] == 3000
    seen = read_in_other_process(out_on / "bag")
    assert seen["counts"] == seen["meta"]
    # each site's topics came through its record relay (layout site) to the recorder's own
    # process, every sample
    slave = ("/slave/joint_states", "/slave/human_torque", "/slave/command",
             "/slave/controller_state", "/slave/therapist_torque")
    master = ("/master/joint_states", "/master/human_torque", "/master/command",
              "/master/controller_state", "/master/tau_net", "/master/tau_refl",
              "/slave/reference")
    assert {t: seen["counts"][t] for t in slave + master} == dict.fromkeys(slave + master, 3000)
    recorder_log = (out_on / "logs" / "recorder.log").read_text()
    assert "recorded" in recorder_log and "refused" not in recorder_log
    assert "relaying 5 topics" in (out_on / "logs" / "slave_site.log").read_text()
    assert "master_record_relay] relaying" in (out_on / "logs" / "master_site.log").read_text()
    res = telerehab("score", str(out_on / "bag"), "--json")
    assert res.returncode == 0, res.stderr
    offline = json.loads(res.stdout)
    assert offline["joints"] == on["joints"]
    # the live per-region scores (the final Score's regions) are the bag's, region by region
    assert offline["regions"] == on["regions"] and set(on["regions"]["joint1"]) == set("ABCDEF")


def test_plain_readers_elsewhere_see_every_sample_byte_for_byte(tmp_path, domain_id):
    """With the path on, a plain rclpy reader in another process gets every sample of the
    master's loop topics, byte for byte what the recorder wrote. A reader that lags loses
    what its writer's keep-last 1000 no longer holds, as with DDS alone; lockstep paces by
    no reader, so this runs in realtime at 10 ms (300 samples), which leaves the readers
    the CPU to keep up."""
    metrics, out, (states,) = _site_run(
        tmp_path, domain_id, "rt", True, [("/master/joint_states", "sensor_msgs.msg.JointState")],
        extra=("--mode", "realtime", "--rt-priority", "0", "--set", "/**.period:=0.01"),
        samples=0)
    recorded = _bag_bytes(out / "bag", "/master/joint_states")
    assert len(recorded) == metrics["run"]["plant"]["samples"] > 0
    assert states == recorded
