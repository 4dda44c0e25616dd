"""The therapist node alone: the test plays the slave plant, the channel and the input device."""
from __future__ import annotations

import errno
import math
import os
import sys

import numpy as np
import pytest
from evdev import ecodes
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from harness import ChildProcess, NodeProcess, PeerNode, node_env
from telerehab_common.checks import set_stamp, stamp_ns
from telerehab_common.ros.qos import LATCHED_QOS, SAMPLE_QOS
from telerehab_common.timing import SampleGrid
from telerehab_msgs.msg import JointTorque, SiteMotion
from telerehab_plant.humans import IntegralTherapist
from telerehab_plant.evdev_input import pack_events

QUBE = ["-p", "testbed:=qube", "-p", "joint_names:=[joint1]", "-p", "period:=0.001"]
NAMES = ["joint1"]


def _therapist(domain_id, *extra):
    return NodeProcess("telerehab_plant", "therapist", domain_id, [*QUBE, *extra])


def _header(grid, k):
    h = Header()
    set_stamp(h.stamp, grid.stamp(k))
    return h


def _integral_peer(t: PeerNode):
    """The therapist's output and publishers of its inputs (start, q_s, q_desL)."""
    out = t.collect(JointTorque, "/slave/therapist_torque", SAMPLE_QOS)
    return (out, *t.connect((Header, "/telerehab/start", LATCHED_QOS),
                            (JointState, "/slave/joint_states", SAMPLE_QOS),
                            (SiteMotion, "/slave/reference", SAMPLE_QOS)))


def test_lockstep_integral_matches_the_in_process_law(domain_id):
    """tau_t of each sample equals -IntegralTherapist.update(where(t >= start, q_desL, q_s),
    q_s, dt) exactly, whatever order state and reference of a sample come in; bad input
    gives zero for that sample and is not integrated."""
    node = _therapist(domain_id, "-p", "gain:=[0.5]", "-p", "bilateral_start:=[0.05]")
    t = PeerNode(domain_id)
    try:
        out, start, js, ref = _integral_peer(t)
        grid = SampleGrid.of(7_000_000_000, 0.001)          # any epoch: times count from it
        epoch = Header()
        set_stamp(epoch.stamp, grid.epoch_ns)
        start.publish(epoch)

        n, bad_state, bad_ref = 120, {80}, {81, 95}
        q_s = [0.1 * math.sin(0.07 * k) for k in range(n)]
        q_desl = [None if k < 10 else 0.6 + 0.002 * k for k in range(n)]   # None: empty arrays

        def state(k):
            q = math.nan if k in bad_state else q_s[k]
            js.publish(JointState(header=_header(grid, k), name=NAMES, position=[q],
                                  velocity=[0.0], effort=[0.0]))

        def reference(k):
            desired = [] if q_desl[k] is None else [q_desl[k]] * (2 if k in bad_ref else 1)
            ref.publish(SiteMotion(header=_header(grid, k), name=NAMES if desired else [],
                                   desired_position=desired))

        for k in range(60):                   # state first, then the reference of the sample
            state(k)
            reference(k)
        for k in range(60, n, 10):            # a block of references, then its states
            for j in range(k, k + 10):
                reference(j)
            for j in range(k, k + 10):
                state(j)
        t.spin_until(lambda: len(out) >= n, 30, f"{n} therapist torques")

        law = IntegralTherapist(np.array([0.5]), np.zeros(1))
        expected, last = [], -1
        for k in range(n):
            if k in bad_state or k in bad_ref:
                expected.append(0.0)
                continue
            dt = grid.period * (1 if last < 0 else k - last)
            last = k
            q = np.array([q_s[k]])
            qd = q if q_desl[k] is None else np.array([q_desl[k]])
            expected.append(float(-law.update(np.where(grid.time(k) >= 0.05, qd, q), q, dt)[0]))
        assert [stamp_ns(m.header.stamp) for m in out] == [grid.stamp(k) for k in range(n)]
        assert all(m.role == "therapist" and list(m.name) == NAMES for m in out)
        got = [m.torque[0] for m in out]
        assert got == expected                                    # exact, sample by sample
        assert all(g == 0.0 for g in got[:50]) and all(g != 0.0 for g in got[50:80])
        assert node.proc.poll() is None
    finally:
        t.close()
        node.stop()
    assert "non-finite value" in node.output and "expected 1 values" in node.output
    assert "Traceback" not in node.output


def _abs_x(value):
    return pack_events([(ecodes.EV_ABS, ecodes.ABS_X, value), (ecodes.EV_SYN, ecodes.SYN_REPORT, 0)])


def _open_writer(fifo):
    """Writer end of the FIFO, or None while the node has not opened the read end."""
    try:
        return os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
    except OSError as exc:
        if exc.errno in (errno.ENXIO, errno.ENOENT):
            return None
        raise


def test_realtime_evdev_fifo_follows_the_axis_and_survives_losing_it(domain_id, tmp_path):
    """Raw ABS_X events on a FIFO drive tau_t (range, dead zone, sign, gain, clip); the
    writer closing is a lost device (zero torque, one line), a new writer resumes it."""
    fifo = tmp_path / "wheel"
    os.mkfifo(fifo)
    node = _therapist(domain_id, "-p", "mode:=realtime", "-p", "source:=evdev",
                      "-p", f"device:={fifo}", "-p", "axes:=[ABS_X]", "-p", "gain:=[2.0]",
                      "-p", "sign:=[-1]", "-p", "dead_zone:=0.1", "-p", "axis_min:=[-1000]",
                      "-p", "axis_max:=[1000]", "-p", "torque_max:=[1.5]",
                      "-p", "reconnect_period:=0.2")
    t = PeerNode(domain_id)
    writer = None
    try:
        out = []
        t.node.create_subscription(JointTorque, "/slave/therapist_torque", out.append, SAMPLE_QOS)
        js = t.node.create_publisher(JointState, "/slave/joint_states", SAMPLE_QOS)
        t.spin_until(lambda: js.get_subscription_count(), 30, "the therapist's subscription")
        grid = SampleGrid.of(0, 0.001)
        k = [0]

        def newest_torque():
            """Publish the next slave sample; the newest tau_t received so far."""
            js.publish(JointState(header=_header(grid, k[0]), name=NAMES, position=[0.0],
                                  velocity=[0.0], effort=[0.0]))
            k[0] += 1
            return out[-1].torque[0] if out else None

        def expect(raw):
            u = min(1.0, max(-1.0, raw / 1000.0))              # range [-1000, 1000] -> [-1, 1]
            d = 0.0 if abs(u) <= 0.1 else math.copysign((abs(u) - 0.1) / 0.9, u)
            return min(1.5, max(-1.5, -1.0 * 2.0 * d))

        def follows(raw):
            os.write(writer, _abs_x(raw))
            want = expect(raw)
            t.spin_until(lambda: newest_torque() is not None and math.isclose(
                out[-1].torque[0], want, rel_tol=1e-12, abs_tol=1e-15), 10, f"tau_t for ABS_X {raw}")

        def writer_end(what):
            got = []
            t.spin_until(lambda: got.append(_open_writer(fifo)) or got[-1] is not None, 30, what)
            return got[-1]

        writer = writer_end("the node to open the FIFO")
        for raw in (500, -300, 50, 1000, -1000):                # plain, dead zone, clipped
            follows(raw)
        assert expect(1000) == -1.5 and expect(50) == 0.0
        os.close(writer)
        writer = None
        t.spin_until(lambda: newest_torque() == 0.0 and "lost" in node.output, 10,
                     "zero torque after the writer closed")
        n = len(out)
        t.spin_until(lambda: newest_torque() is not None and len(out) > n + 20, 10, "more samples")
        assert all(m.torque[0] == 0.0 for m in out[n:])
        writer = writer_end("the node to reopen the FIFO")
        follows(-700)
        assert all(m.role == "therapist" for m in out)
        assert all(abs(m.torque[0]) <= 1.5 and math.isfinite(m.torque[0]) for m in out)
        assert node.proc.poll() is None
    finally:
        t.close()
        node.stop()                          # before the writer closes: no second "lost"
        if writer is not None:
            os.close(writer)
    lost = [line for line in node.lines if "lost" in line]
    assert len(lost) == 1 and str(fifo) in lost[0] and "end of file" in lost[0]
    assert sum("connected" in line for line in node.lines) == 2
    assert "non-deterministic" not in node.output and "Traceback" not in node.output


def test_realtime_joy_axis_and_timeout(domain_id):
    """Joy.axes[index] drives tau_t through the same mapping; no Joy for joy_timeout is
    zero torque and one line, and the torque returns with the messages."""
    from sensor_msgs.msg import Joy

    node = _therapist(domain_id, "-p", "mode:=realtime", "-p", "source:=joy",
                      "-p", "joy_axes:=[2]", "-p", "gain:=[1.0]", "-p", "sign:=[1]",
                      "-p", "dead_zone:=0.2", "-p", "joy_timeout:=0.3")
    t = PeerNode(domain_id)
    try:
        out = []
        t.node.create_subscription(JointTorque, "/slave/therapist_torque", out.append, SAMPLE_QOS)
        js = t.node.create_publisher(JointState, "/slave/joint_states", SAMPLE_QOS)
        joy = t.node.create_publisher(Joy, "/joy", 10)
        t.spin_until(lambda: js.get_subscription_count() and joy.get_subscription_count(), 30,
                     "the therapist's subscriptions")
        grid = SampleGrid.of(0, 0.001)
        k = [0]

        def step(axis=None):
            """Publish a Joy message (unless None) and the next slave sample; newest tau_t."""
            if axis is not None:
                joy.publish(Joy(axes=[0.9, -0.9, axis]))
            js.publish(JointState(header=_header(grid, k[0]), name=NAMES, position=[0.0],
                                  velocity=[0.0], effort=[0.0]))
            k[0] += 1
            return out[-1].torque[0] if out else None

        want = (float(np.float32(0.6)) - 0.2) / 0.8    # Joy axes are float32; dead zone 0.2
        t.spin_until(lambda: step(0.6) is not None and math.isclose(out[-1].torque[0], want),
                     10, "tau_t from Joy.axes[2]")
        t.spin_until(lambda: step(0.1) == 0.0, 10, "the dead zone")
        t.spin_until(lambda: step(-0.6) is not None and math.isclose(out[-1].torque[0], -want),
                     10, "negative tau_t")
        t.spin_until(lambda: step() == 0.0 and "no Joy message" in node.output, 10,
                     "the Joy timeout")
        t.spin_until(lambda: step(0.6) is not None and math.isclose(out[-1].torque[0], want),
                     10, "tau_t after Joy resumed")
        assert node.proc.poll() is None
    finally:
        t.close()
        node.stop()
    assert sum("no Joy message" in line for line in node.lines) == 1
    assert "are back" in node.output and "Traceback" not in node.output


def test_realtime_integral_uses_the_newest_reference(domain_id):
    """realtime: one tau_t per slave sample; once q_desL is in, each sample adds
    -K_t (q_desL - q_s) dt with dt = period x tick difference (4.19); clipped at torque_max."""
    node = _therapist(domain_id, "-p", "mode:=realtime", "-p", "gain:=[0.5]",
                      "-p", "bilateral_start:=[0.0]", "-p", "torque_max:=[0.01]")
    t = PeerNode(domain_id)
    try:
        out, start, js, ref = _integral_peer(t)
        grid = SampleGrid.of(0, 0.001)
        start.publish(Header())
        k = [0]

        def step(ticks):
            ref.publish(SiteMotion(header=_header(grid, k[0]), name=NAMES, desired_position=[0.4]))
            js.publish(JointState(header=_header(grid, k[0]), name=NAMES, position=[0.1],
                                  velocity=[0.0], effort=[0.0]))
            k[0] += ticks
            return len(out) >= 12

        t.spin_until(lambda: step(1) and out[-1].torque[0] != 0.0, 10, "a non-zero tau_t")
        n = len(out)
        t.spin_until(lambda: step(3) and len(out) > n + 5, 10, "samples three ticks apart")
        per_tick = -0.5 * (0.4 - 0.1) * grid.period
        for a, b in zip(out[n:], out[n + 1:]):
            ticks = grid.tick(stamp_ns(b.header.stamp)) - grid.tick(stamp_ns(a.header.stamp))
            assert b.torque[0] - a.torque[0] == pytest.approx(ticks * per_tick, rel=1e-9)
        t.spin_until(lambda: step(3) and out[-1].torque[0] == -0.01, 10, "the clip")
        assert all(abs(m.torque[0]) <= 0.01 for m in out)
    finally:
        t.close()
        node.stop()
    assert "Traceback" not in node.output


# a Joy publisher in its own process: node name, axis value, messages every 10 ms until killed
JOY_PUBLISHER = r"""
import sys
import rclpy
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import Joy
rclpy.init()
node = rclpy.create_node(sys.argv[1])
pub = node.create_publisher(Joy, "/joy", 10)
value = float(sys.argv[2])
node.create_timer(0.01, lambda: pub.publish(Joy(axes=[value])))
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
finally:
    node.destroy_node()
    rclpy.try_shutdown()
"""


def _joy_publisher(domain_id, name, value):
    return ChildProcess([sys.executable, "-c", JOY_PUBLISHER, name, repr(value)],
                        node_env(domain_id))


def _joy_therapist(domain_id, graph_check):
    return NodeProcess("telerehab_plant", "therapist", domain_id,
                       [*QUBE, "-p", "mode:=realtime", "-p", "source:=joy",
                        "-p", "joy_axes:=[0]", "-p", "gain:=[2.0]", "-p", "sign:=[1]",
                        "-p", "dead_zone:=0.0", "-p", "joy_timeout:=5.0"],
                       graph_check=graph_check)


def _slave_samples(t: PeerNode):
    """The therapist's torques and a function that publishes the next slave sample."""
    out = t.collect(JointTorque, "/slave/therapist_torque", SAMPLE_QOS)
    js, = t.connect((JointState, "/slave/joint_states", SAMPLE_QOS))
    grid, k = SampleGrid.of(0, 0.001), [0]

    def step():
        js.publish(JointState(header=_header(grid, k[0]), name=NAMES, position=[0.0],
                              velocity=[0.0], effort=[0.0]))
        k[0] += 1
        return out[-1].torque[0] if out else None
    return out, step


def test_a_second_joy_publisher_is_a_graph_fault_naming_it(domain_id):
    """Issue #33 item 1: with joy_node publishing +0.5 and a second process publishing -0.5
    on /joy, tau_t flipped between them with no fault. Now no torque of the second one ever
    comes out (a message is taken only while one publisher is matched) and the therapist
    ends on a graph fault naming the second publisher."""
    node = _joy_therapist(domain_id, graph_check=True)
    t = PeerNode(domain_id, name="slave_plant")       # plays the one expected publisher
    good = _joy_publisher(domain_id, "joy_node", 0.5)
    rogue = None
    try:
        out, step = _slave_samples(t)
        t.spin_until(lambda: step() == 1.0, 30, "tau_t of joy_node's +0.5 (gain 2)")
        n = len(out)
        rogue = _joy_publisher(domain_id, "rogue_joy", -0.5)
        t.spin_until(lambda: step() is not None and node.proc.poll() is not None, 60,
                     "the therapist to end on the second publisher")
        assert all(m.torque[0] in (1.0, 0.0) for m in out[n:])   # never the rogue's -1.0
    finally:
        t.close()
        good.stop()
        if rogue is not None:
            rogue.stop()
        node.stop()
    assert node.proc.returncode == 1, node.output[-2000:]
    fault = [line for line in node.lines if "graph fault" in line]
    assert fault and "/joy" in fault[0] and "rogue_joy" in fault[0], node.output[-2000:]
    assert "Traceback" not in node.output


def test_a_joy_axis_outside_its_range_gives_zero_torque_and_a_line(domain_id):
    """Issue #33 item 2: Joy.axes = [1e30] gave the full gain (2 N m) silently; it is no
    deflection: zero torque, a rate-limited line."""
    node = _joy_therapist(domain_id, graph_check=False)
    t = PeerNode(domain_id)
    joy = _joy_publisher(domain_id, "joy_node", 1e30)
    try:
        out, step = _slave_samples(t)
        t.spin_until(lambda: step() is not None and "not a deflection" in node.output, 30,
                     "the refused axis")
        n = len(out)
        t.spin_until(lambda: step() is not None and len(out) > n + 200, 30, "more samples")
        assert all(m.torque[0] == 0.0 for m in out)
        assert node.proc.poll() is None
    finally:
        t.close()
        joy.stop()
        node.stop()
    said = [line for line in node.lines if "not a deflection" in line]
    assert said and "axis 0 = 1e+30" in said[0] and "zero torque" in said[0]
    assert len(said) < 50     # rate-limited: 100 messages a second, one line a second
    assert "Traceback" not in node.output
