"""One case of tests/integration/test_intra_process.py in a process of its own (the local
path needs the DDS participant set up before rclpy.init): prints one JSON line.

    python intra_child.py order|depth|off|latched|remote_fed      (ROS_DOMAIN_ID from the environment)
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from telerehab_common.ros.intra import setup_process

TOPIC = "/master/joint_states"

# A plain rclpy process (no telerehab code): takes topic argv[1] (type argv[3], module.Class)
# raw with the graph's sample QoS until it has argv[2] messages, then prints each message's
# bytes as hex, one line each (argv[2] 0: each as it comes, until stopped). It keeps up with a lockstep graph, which no reader paces:
# rclpy's events executor and nothing else per message (the writer keeps the last 1000
# samples for a reader that lags, not more).
PLAIN_READER = r"""
import importlib, sys, rclpy
from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy, DurabilityPolicy
from rclpy.experimental import EventsExecutor
topic, want, kind = sys.argv[1], int(sys.argv[2]), sys.argv[3]
module, name = kind.rsplit(".", 1)
msg_type = getattr(importlib.import_module(module), name)
rclpy.init()
node = rclpy.create_node("plain_reader")
qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
got = []
def take(data):
    got.append(data)
    if not want:
        print(data.hex(), flush=True)
node.create_subscription(msg_type, topic, take, qos, raw=True)
print("ready", flush=True)
ex = EventsExecutor()
ex.add_node(node)
while not want or len(got) < want:
    ex.spin_once(timeout_sec=0.1)
print("\n".join(data.hex() for data in got), flush=True)
rclpy.shutdown()
"""


def _state(k: int):
    from sensor_msgs.msg import JointState
    js = JointState(name=["elbow", "wrist"], position=[0.1 * k, -0.2], velocity=[1.0, 2.0 * k],
                    effort=[0.0, 0.5])
    js.header.stamp.sec, js.header.stamp.nanosec = 1, k * 1000
    return js


class Graph:
    """Two nodes of this process on one WaitSetExecutor: a publisher of TOPIC and a node with
    a typed subscription and a raw one (as the recorder has)."""

    def __init__(self, intra: bool, depth_qos=None):
        import rclpy
        from sensor_msgs.msg import JointState

        from telerehab_common.ros.endpoints import publisher, subscription
        from telerehab_common.ros.executor import WaitSetExecutor
        from telerehab_common.ros.qos import SAMPLE_QOS

        rclpy.init()
        self.pub_node = rclpy.create_node("master_plant")
        self.sub_node = rclpy.create_node("master_controller")
        self.got: list = []
        self.raw: list[bytes] = []
        subscription(self.sub_node, JointState, TOPIC, self.got.append, depth_qos or SAMPLE_QOS)
        self.sub_node.create_subscription(JointState, TOPIC, lambda d, _i: self.raw.append(d),
                                          SAMPLE_QOS, raw=True)
        self.pub = publisher(self.pub_node, JointState, TOPIC, SAMPLE_QOS)
        self.ex = WaitSetExecutor(intra_process=intra)
        self.ex.add_node(self.pub_node)
        self.ex.add_node(self.sub_node)

    def spin_until(self, predicate, what: str, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise SystemExit(f"timed out waiting for {what}")
            self.ex.spin_once(timeout_sec=0.05)


def order() -> dict:
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from telerehab_common.wire import codec_for
    n = 40
    msgs = [_state(k) for k in range(n)]
    codec = codec_for(JointState)
    g = Graph(intra=True)
    g.spin_until(lambda: g.pub_node.count_subscribers(TOPIC) == 2, "the graph's readers")
    out = {"n": n, "local_readers_matched": g.pub.get_subscription_count(),
           "graph_subscribers": g.pub_node.count_subscribers(TOPIC)}
    for m in msgs[: n // 2]:
        g.pub.publish(m)
    g.spin_until(lambda: len(g.got) == n // 2, "the first half, locally")
    out["writes_before_reader"] = g.pub.outbox.dds_writes
    reader = subprocess.Popen(
        [sys.executable, "-c", PLAIN_READER, TOPIC, str(n), "sensor_msgs.msg.JointState"],
        stdout=subprocess.PIPE, text=True, env=dict(os.environ))
    g.spin_until(lambda: g.pub.get_subscription_count() == 1, "the reader elsewhere")
    for m in msgs[n // 2:]:
        g.pub.publish(m)
    g.spin_until(lambda: len(g.got) == n and len(g.raw) == n, "every local delivery")
    remote_out, _ = reader.communicate(timeout=60)
    remote = [bytes.fromhex(x) for x in remote_out.split() if x != "ready"]
    out.update(local=len(g.got), same_objects=all(a is b for a, b in zip(g.got, msgs)),
               raw_is_codec=g.raw == [codec.encode(m) for m in msgs], remote=len(remote),
               remote_is_codec=remote == [codec.encode(m) for m in msgs],
               remote_rclpy_equal=[deserialize_message(d, JointState) for d in remote] == msgs,
               dds_writes=g.pub.outbox.dds_writes, reader_rc=reader.returncode)
    return out


# A plain rclpy publisher in another process: once it has a reader, publishes argv[2]
# JointStates on argv[1] (transient-local, so all of them reach the reader) and stays until
# its stdin closes.
PLAIN_WRITER = r"""
import sys, rclpy
from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy, DurabilityPolicy
from sensor_msgs.msg import JointState
topic, n = sys.argv[1], int(sys.argv[2])
rclpy.init()
node = rclpy.create_node("plain_writer")
qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
pub = node.create_publisher(JointState, topic, qos)
while pub.get_subscription_count() == 0:
    rclpy.spin_once(node, timeout_sec=0.01)
for k in range(n):
    js = JointState(name=["elbow"], position=[0.1 * k])
    js.header.stamp.nanosec = k
    pub.publish(js)
print("sent", flush=True)
sys.stdin.read()
rclpy.shutdown()
"""


def remote_fed() -> dict:
    """Which subscriptions every wait includes: none while every publisher of their topics
    is in this process, the topic's once a publisher elsewhere appears; what it sent before
    the executor noticed it arrives too, in order."""
    g = Graph(intra=True)
    g.ex.spin_once(timeout_sec=0.0)      # the first wait is a cold one: every entity
    before = g.ex.waited_topics()
    g.pub.publish(_state(0))
    g.spin_until(lambda: len(g.got) == 1, "the local sample")
    writer = subprocess.Popen([sys.executable, "-c", PLAIN_WRITER, TOPIC, "20"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                              env=dict(os.environ))
    try:
        # typed and raw are two subscriptions: each gets all 21, not necessarily together
        g.spin_until(lambda: len(g.got) == 21 and len(g.raw) == 21, "the writer's samples")
        g.spin_until(lambda: TOPIC in g.ex.waited_topics(), "the topic in every wait")
        after = g.ex.waited_topics()
    finally:
        writer.stdin.close()
        writer.wait(timeout=60)
    return {"before": before, "after": after,
            "remote_order": [m.header.stamp.nanosec for m in g.got[1:]], "raw": len(g.raw)}


def depth() -> dict:
    from telerehab_common.ros.qos import LOOP_QOS_REALTIME
    g = Graph(intra=True, depth_qos=LOOP_QOS_REALTIME)
    for k in range(5):
        g.pub.publish(_state(k))
    g.spin_until(lambda: len(g.raw) == 5, "the raw reader's five")
    return {"raw": len(g.raw), "got": [m.header.stamp.nanosec // 1000 for m in g.got]}


def off() -> dict:
    msgs = [_state(k) for k in range(10)]
    g = Graph(intra=False)
    g.spin_until(lambda: g.pub.get_subscription_count() == 2, "the local readers")
    for m in msgs:
        g.pub.publish(m)
    g.spin_until(lambda: len(g.got) == 10 and len(g.raw) == 10, "ten over DDS")
    return {"equal": g.got == msgs, "any_same_object": any(a is b for a, b in zip(g.got, msgs)),
            "local_deliveries": g.ex.local_deliveries}


def latched() -> dict:
    """A transient-local publisher that publishes once: a reader in another process that
    comes afterwards still gets it, with nothing published since. A latched topic of the
    loop is kept and written when the executor notices the reader; the run's start (an
    announcement) is written at once, so DDS hands it to the late reader also when the
    process runs no callbacks any more."""
    import rclpy
    from std_msgs.msg import Header

    from telerehab_common.ros.endpoints import publisher
    from telerehab_common.ros.executor import WaitSetExecutor
    from rclpy.serialization import deserialize_message

    from telerehab_common.ros.qos import LATCHED_QOS
    rclpy.init()
    node = rclpy.create_node("master_plant")
    kept = publisher(node, Header, "/test/latched", LATCHED_QOS)
    start = publisher(node, Header, "/telerehab/start", LATCHED_QOS)
    ex = WaitSetExecutor(intra_process=True)
    ex.add_node(node)
    msg = Header(frame_id="run-1")
    msg.stamp.sec = 7

    def reader(topic):
        return subprocess.Popen(
            [sys.executable, "-c", PLAIN_READER, topic, "1", "std_msgs.msg.Header"],
            stdout=subprocess.PIPE, text=True, env=dict(os.environ))

    def got(proc):
        out, _ = proc.communicate(timeout=60)
        return ([deserialize_message(bytes.fromhex(x), Header) for x in out.split()
                 if x != "ready"] == [msg]) and proc.returncode == 0

    kept.publish(msg)                        # nobody elsewhere yet: kept, not written
    start.publish(msg)                       # written at once
    res = {"kept_written_before": kept.outbox.dds_writes,
           "start_written_before": start.outbox.dds_writes}
    late = reader("/test/latched")
    deadline = time.monotonic() + 60
    while late.poll() is None and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)       # the executor, not a publish, notices the reader
    res["kept_got"] = got(late)
    res["start_got"] = got(reader("/telerehab/start"))   # no spin: DDS alone delivers it
    return res


if __name__ == "__main__":
    case = sys.argv[1]
    ok, why_not = setup_process(case != "off")
    assert ok == (case != "off"), why_not
    print(json.dumps({"order": order, "depth": depth, "off": off, "latched": latched,
                      "remote_fed": remote_fed}[case]()),
          flush=True)
