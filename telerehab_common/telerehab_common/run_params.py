"""Parameters every telerehab node shares (set once under ``/**`` in a scenario). No ROS."""
from __future__ import annotations

from .spec import ParamSpec

__all__ = ["COMMON_PARAMS", "TESTBEDS", "MODES", "n_joints_of"]

TESTBEDS = ("qube", "exo")
MODES = ("lockstep", "realtime")

COMMON_PARAMS = (
    ParamSpec("testbed", "exo", "Testbed: 'qube' (1-DOF Quanser QUBE) or 'exo' (2-DOF "
              "elbow-wrist exoskeleton)", choices=TESTBEDS),
    ParamSpec("mode", "lockstep", "Time mode: 'lockstep' (plant owns a simulated /clock, "
              "deterministic) or 'realtime' (wall clock)", choices=MODES),
    ParamSpec("period", 0.001, "Control/plant sample period [s]", low=1e-4, high=0.1),
    ParamSpec("duration", 150.0, "Length of the run in simulated time [s]", low=1e-3, high=86400.0),
    ParamSpec("joint_names", ["elbow", "wrist"], "Joint names, in joint order (JointState.name)"),
    ParamSpec("bilateral_start", [100.0, 126.0], "Start of region E per joint, when bilateral "
              "operation becomes possible (therapist, torque synthesis, telepresence metrics) [s]",
              0.0, 1e9),
    # Graph identity (telerehab_common.identity): the launcher gives every run its own id.
    ParamSpec("run_id", "", "Id of the run this node belongs to; the master plant sends it with "
              "/telerehab/start and every node refuses a start of another run (empty: the "
              "first run seen)"),
    ParamSpec("graph_check", True, "Fault when a loop topic this node subscribes has a "
              "publisher other than its one node of docs/topics.md (a second graph or a stray "
              "tool on the domain); off only for tests that play a node's peers"),
    ParamSpec("executor", "waitset", "Executor of the node's process (telerehab_common."
              "executor): 'waitset' (one cached rcl wait set, the fastest here), 'single' "
              "(rclpy's SingleThreadedExecutor) or 'events' (rclpy's experimental "
              "EventsExecutor); docs/design.md \"Executors\"", choices=("waitset", "single", "events")),
    ParamSpec("intra_process", True, "Nodes of one process hand each other the loop topics' "
              "messages directly (telerehab_common.ros.intra, waitset executor only); DDS "
              "carries them only to readers in other processes, as wire-codec bytes. Off: "
              "every hop through DDS, for comparison; docs/design.md \"Intra-process "
              "delivery\""),
    # All nodes alike, the recorder and evaluator too: on a CPU-bound machine observers on
    # the normal scheduler starve and lose the record of the run (docs/results.md).
    ParamSpec("thread_priority", 50, "Realtime mode only: SCHED_FIFO priority of the node's "
              "threads, as ros2_control's controller_manager uses for its loop (0: the normal "
              "scheduler). If the OS refuses, one warning and the normal scheduler", 0, 99),
    ParamSpec("cpu_latency_us", 0, "Realtime mode only: the CPU wake-up latency [us] the "
              "node's process asks Linux for (PM QoS, /dev/cpu_dma_latency) while it runs; 0: "
              "idle CPUs poll instead of entering a sleep state, as cyclictest does (a loop "
              "that sleeps between samples then runs warm); -1: leave the system's setting. "
              "Without permission, one warning and nothing changes; docs/design.md "
              "\"Executors, layouts and the realtime loop\"", -1, 100000),
    ParamSpec("gc_freeze", True, "Before the loop starts, move everything the process built "
              "so far out of Python's cyclic garbage collector (gc.freeze) and leave it only "
              "the young generations: no full collection (20-65 ms measured) stalls a sample "
              "of the run; docs/design.md \"Garbage collection\""),
)


# The reference motion's timing (5.49)-(5.51): parameters of the ``reference`` node, and of
# the evaluator, which splits the run into the regions of Tables 5.1/5.6 with them
# (telerehab_eval/regions.py); one table for both.
REFERENCE_TIMING_PARAMS = (
    ParamSpec("oscillation_end", 48.0, "The oscillation stops at the last trough before this "
              "time (region A) [s]", 0.0, 1e9),
    ParamSpec("step_start", [60.0, 120.0], "Start of the first increment (region C) [s]",
              0.0, 1e9),
    ParamSpec("step_count", [4.0, 1.0], "Number of increments (whole number)", 0.0, 1000.0),
    ParamSpec("step_interval", [8.5, 8.5], "Time between increment starts [s]", 0.0, 1e9),
    ParamSpec("step_ramp", [4.0, 4.0], "Duration of each minimum-jerk increment (region C "
              "ends with the last) [s]", 1e-3, 1e9),
)


def n_joints_of(testbed: str) -> int:
    """Joint count of a testbed."""
    return 1 if testbed == "qube" else 2
