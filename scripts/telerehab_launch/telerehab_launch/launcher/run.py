"""A run's life cycle (``run_scenario``): its plan, the supervisor node (with the site
link), the node processes (or the nodes composed in this process), the priorities and the
host guard, supervision to the end, shutdown, and the report.

The nodes run on the run's own ROS_DOMAIN_ID with discovery kept on this host, in the
process layout of telerehab_launch.launcher.layout. The launcher is itself a small ROS node
(``telerehab_launcher``): the plant waits until it and every other node of the scenario are
in the graph before time starts. The launcher prints each node's output with a ``[node]``
prefix, fails fast naming a node that exits, and stops every process on Ctrl-C or at the
end.
"""
from __future__ import annotations

import os
import signal
import sys
import time

from telerehab_common.host_guard import HostGuard, guard_priority
from telerehab_common.identity import PUBLISHERS, topics_of
from telerehab_common.process import set_fifo_priority, set_normal_scheduler
from telerehab_common.ros.node_exit import NodeExit
from telerehab_common.spec import ParamError

from ..container import container_argv
from ..registry import NODES, node_class, ros_args
from .children import Child, cpu_seconds, executable, stop_children, wakeups
from .errors import RunError, say
from .handshake import finish_barrier, handshake
from .layout import process_groups
from .monitor import Monitor, Progress
from .plan import Plan, RunOptions, run_id
from .report import metrics, site_report

__all__ = ["run_scenario"]


def run_scenario(opts: RunOptions) -> dict:
    """Run one scenario to the end; returns the metrics dict (also written to metrics.json)."""
    run = _Run(opts)
    run.open()
    try:
        run.start_supervisor()
        run.start_nodes()
        run.raise_priorities()
        run.announce()
        run.supervise()
        run.finish()
    finally:             # (a KeyboardInterrupt, SIGINT or SIGTERM, goes to the caller
        run.close()      # once every node is stopped and the bag closed)
    return run.report()



class _Run:
    """One run of :func:`run_scenario`, in named steps: its plan (plan.Plan: the validated
    scenario, the output folder, the environment of the domain), the supervisor node (with
    the site link), the node processes (or nodes composed in this process), the priorities
    and the host guard, supervision to the end, shutdown, and the report."""

    def __init__(self, opts: RunOptions):
        self.plan = Plan(opts)
        self.opts = opts
        self.children: list[Child] = []
        self.composed: list = []
        self.monitor = self.link = self.guard = None
        self.finished = False
        self.cpu0 = self.cpu = None
        self.wake0 = self.wake = None       # the processes' wake-ups (children.wakeups)
        self.sim0 = self.sim1 = None        # simulated time at those two moments [s]
        self.subscribers: dict = {}

    # -- start ------------------------------------------------------------------
    def open(self) -> None:
        import rclpy

        from telerehab_common.ros.executor import make_executor
        from telerehab_common.ros.intra import setup_process
        plan = self.plan
        first = plan.values[plan.started[0]]
        # the nodes run in this process (layout 'all'): they hand each other their messages
        intra, why_not = setup_process(plan.layout == "all" and first.get("intra_process", True))
        if why_not:
            print(f"telerehab: {why_not}", file=sys.stderr, flush=True)
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=plan.domain)
        self.executor = make_executor(first.get("executor", "waitset"), context=self.context,
                                      intra_process=intra)
        self.progress = Progress(plan.duration, self.opts.progress and not self.opts.quiet)
        self.wall0 = time.monotonic()

    def start_supervisor(self) -> None:
        """The launcher's node: run progress, the graph guard, the site link (handshake)."""
        from telerehab_common.ros.graph_guard import GraphGuard
        plan = self.plan
        sc, site = plan.sc, plan.site
        self.monitor = Monitor(self.context, plan.mode, self.opts.launcher_node,
                               "slave_plant" if plan.slave else "master_plant",
                               run_id(self.opts), plan.values["master_plant"]["period"])
        if plan.values[plan.started[0]].get("graph_check", True):
            # the run's supervisor checks every topic of the map whose node is in the
            # scenario, also those no node reads (a stray there spoils the bag)
            GraphGuard(self.monitor.node, run_id(self.opts), topics=topics_of(sc.nodes))
        self.executor.add_node(self.monitor.node)
        if site is not None:
            from ..site import SiteLink, identity, site_banner
            self.link = SiteLink(self.monitor.node, site, identity(sc.name, plan.values), say)
            say(f"{site.role} site of {sc.name} ({plan.mode}) on ROS_DOMAIN_ID={plan.domain}, "
                f"{site_banner(site)}; waiting for the {site.peer_role} site "
                f"(up to {site.peer_timeout:g} s)")
            handshake(self.executor, self.link, site, sc.name)
            say(f"peer ok: the {site.peer_role} site agrees on {sc.name} "
                f"(parameters {self.link.ident['params_hash']}); starting "
                f"{', '.join(plan.started)}")

    def start_nodes(self) -> None:
        """Layout 'all': every node in this process; otherwise one child process per
        process group (a node alone, or a site container)."""
        from telerehab_common.ros.graph_guard import install_graph_guard
        plan = self.plan
        if plan.layout == "all":
            for name in plan.started:
                try:
                    node = node_class(name)(name, context=self.context,
                                            cli_args=ros_args(name, plan.params_file, plan.mode))
                except ParamError as exc:
                    raise RunError(f"node {name}: {exc}") from None
                self.composed.append(node)
                install_graph_guard(node)
                self.executor.add_node(node)
        channel_site = plan.site.channel if plan.site is not None else "master"
        for proc_name, names in process_groups(plan.started, plan.layout, channel_site):
            if len(names) == 1 and proc_name == names[0]:
                argv = ([executable(NODES[proc_name])]
                        + ros_args(proc_name, plan.params_file, plan.mode))
                child_env = plan.env
            else:
                argv = container_argv(names, plan.params_file, plan.mode,
                                      plan.values[names[0]].get("intra_process", True))
                child_env = dict(plan.env,
                                 RCUTILS_CONSOLE_OUTPUT_FORMAT="[{severity}] [{name}] {message}")
            self.children.append(Child(proc_name, argv, child_env,
                                       plan.out / "logs" / f"{proc_name}.log",
                                       echo=not self.opts.quiet, members=names))

    def raise_priorities(self) -> None:
        """Realtime: the host guard above the nodes, and this process's own priority where
        it runs a heartbeat (site) or the loop itself (layout 'all')."""
        plan = self.plan
        prio = max((plan.values[n]["thread_priority"] for n in plan.started), default=0)
        if plan.mode != "realtime" or not prio:
            return
        # before the nodes reach SCHED_FIFO: a process above them that demotes them and
        # ends the run when they hold the cores (telerehab_common.host_guard)
        children = self.children
        pids = ((lambda: [os.getpid()]) if plan.layout == "all"
                else (lambda: [c.proc.pid for c in children]))
        self.guard = HostGuard(pids, priority=guard_priority(prio)).start()
        if self.guard.warning:
            say(f"warning: {self.guard.warning}")
        if (plan.site is not None and plan.layout != "all") or self.composed:
            # the site's heartbeat must not starve behind its own SCHED_FIFO nodes (set after
            # the children were forked, so that they do not inherit it); one process: the
            # launcher's own threads run the loop
            reason = set_fifo_priority(prio)
            if reason:
                print(f"telerehab: warning: {reason}", file=sys.stderr, flush=True)

    def announce(self) -> None:
        plan = self.plan
        if not self.opts.quiet:
            where = ("one process" if plan.layout == "all"
                     else f"{len(self.children)} processes")
            # one write for both lines: a signal between print's text and its newline would
            # leave the interruption's line glued to this one
            sys.stderr.write(f"telerehab: {plan.sc.name} ({plan.controller}, {plan.mode}, seed "
                             f"{plan.seed}, {plan.duration:g} s) on ROS_DOMAIN_ID={plan.domain}, "
                             f"{where}; output in {plan.out}\n"
                             f"telerehab: {plan.estimate.line()}\n")
            sys.stderr.flush()

    # -- to the end -------------------------------------------------------------
    def supervise(self) -> None:
        """Spin until the run is over; a dead process, a node's fault, a tripped host
        guard or a stall ends it with one line."""
        from telerehab_common.ros.graph_guard import is_graph_fault
        monitor, opts, guard = self.monitor, self.opts, self.guard
        while True:
            if guard is not None and guard.tripped:
                for c in self.children:     # the plants first: zero torque before anything else
                    if c.has_plant:
                        c.signal(signal.SIGINT)
                at = ("" if monitor.started_wall is None else
                      f" ({guard.tripped_at - monitor.started_wall:.1f} s after the start)")
                raise RunError(guard.reason + at)
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except NodeExit as done:
                if done.code:
                    if is_graph_fault(done):
                        self._hand_over()
                    raise RunError(f"node failed: {done.reason}") from None
            for c in self.children:
                rc = c.proc.poll()
                if rc is not None:
                    c.thread.join(timeout=1.0)  # let the output thread drain the last lines
                    raise RunError(c.exit_reason(rc))
            if monitor.started_wall is not None:
                if self.cpu0 is None:
                    self.cpu0, self.wake0 = cpu_seconds(self.children), wakeups(self.children)
                    self.sim0 = monitor.sim_time
                elif self.cpu is None and monitor.plant_stats is not None:
                    self._counters()            # the plant's last sample: the run's end
                self.progress.update(monitor.sim_time, time.monotonic() - monitor.started_wall,
                                     monitor.rtf)
            if self._over():
                return
            if monitor.started_wall is None:
                if time.monotonic() - self.wall0 > opts.stall_timeout + 60.0:
                    raise RunError("the run did not start "
                                   "(plant never published /telerehab/start)")
            elif time.monotonic() - monitor.last_progress > opts.stall_timeout:
                raise RunError(f"no progress for {opts.stall_timeout:g} s at t = "
                               f"{monitor.sim_time:.2f} s simulated")

    def _counters(self) -> None:
        """The processes' CPU and wake-ups at the end of the run's samples (the start's were
        taken at its first progress): what the shutdown after it costs is not the run's."""
        self.cpu, self.wake = cpu_seconds(self.children), wakeups(self.children)
        stats = self.monitor.plant_stats or {}
        self.sim1 = float(stats.get("sim_time_s", self.monitor.sim_time))

    def _hand_over(self) -> None:
        """This supervisor found a graph fault: the nodes hand the run's start to the other
        graph before they stop (graph_guard.hand_over_start), so that it stops too. Once
        time runs only: a node still starting has published no start (and would not take
        the signal yet)."""
        from telerehab_common.ros.graph_guard import HAND_OVER_SIGNAL, hand_over_start
        if self.monitor.started_wall is None:
            return
        for c in self.children:
            c.signal(HAND_OVER_SIGNAL)
        if self.composed:
            hand_over_start(self.composed)

    def _over(self) -> bool:
        """The slave site: its plant finished; otherwise the final score is in (and the
        plant finished, or has been silent for 5 s)."""
        monitor = self.monitor
        if self.plan.slave:
            return monitor.plant_stats is not None
        if monitor.score is not None and (
                monitor.plant_stats is not None or time.monotonic() - monitor.last_progress > 5.0):
            return True
        if (monitor.score is None and monitor.plant_stats is not None
                and time.monotonic() - monitor.last_progress > 15.0):
            raise RunError("the plant finished but the evaluator published no final score "
                           "(it did not receive every sample)")
        return False

    def finish(self) -> None:
        self.progress.update(self.plan.duration, time.monotonic() - self.monitor.started_wall,
                             self.monitor.rtf)
        if self.link is not None:
            finish_barrier(self.executor, self.link, self.plan.site)
        if self.cpu is None:
            self._counters()
        self.subscribers = {t: self.monitor.node.count_subscribers(t)   # (scripts/benchmark.py)
                            for t in topics_of(self.plan.sc.nodes, PUBLISHERS)}
        self.finished = True

    def close(self) -> None:
        import rclpy
        set_normal_scheduler()         # (site/compose realtime raised this process itself)
        self.progress.close()
        # (a tripped guard keeps them demoted)
        stop_children(self.children, fault=not self.finished,
                      started=self.monitor is not None and self.monitor.started_wall is not None)
        if self.guard is not None:
            self.guard.stop()
        for node in self.composed:
            self.executor.remove_node(node)
            node.destroy_node()
        if self.monitor is not None:
            self.monitor.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)

    # -- the result -------------------------------------------------------------
    def report(self) -> dict:
        if self.plan.slave:
            return site_report(self.plan, self.monitor, self.link)
        span = None
        if self.sim0 is not None and self.sim1 is not None:   # the samples between the two
            span = round((self.sim1 - self.sim0) / self.plan.values["master_plant"]["period"])
        return metrics(self.plan, self.monitor, self.link, self.cpu0, self.cpu,
                       self.subscribers, (self.wake0, self.wake), span)
