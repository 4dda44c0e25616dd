"""``telerehab run`` and ``telerehab site``: a scenario's node set started, followed to its
end and reported, in modules of one job each (docs/design.md "Layout"):

- ``errors``: RunError, RunInputError and the launcher's one-line messages;
- ``layout``: the process layout (``--compose``) and the nodes the launcher adds;
- ``plan``: a run's plan before any process: options, parameters, output folder, domain;
- ``estimate``: its wall time and bag size, and the refusal of a run that will not fit;
- ``children``: the child processes, their output and their stop;
- ``monitor``: the launcher's ROS node, the clock follower and the progress line;
- ``handshake``: the start and finish handshakes of two sites (``telerehab site``);
- ``report``: the metrics (metrics.json, site.json, the figures) and the printed table;
- ``run``: the run's life cycle (``run_scenario``), which uses the others.

Each is imported on its own (``from telerehab_launch.launcher.run import run_scenario``):
the command line's parser needs only ``layout``, ``telerehab score`` only ``report``.
"""
