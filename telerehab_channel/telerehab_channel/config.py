"""Parameter table of the channel node and the factory of its two streams. No ROS.

Each stream has its own delay law, loss model and reordering policy under its prefix:
``m2s`` (master -> slave, T1: the master's motion) and ``s2m`` (slave -> master, T2: the
slave's measured therapist torque). The delay and loss parameters can be changed while the
node runs (``RECONFIGURABLE``, checked by :func:`reconfigured`); ChannelCore rebuilds a
stream's model with :func:`build_stream` and the stream's own generators. A configuration
error is a one-line ``ParamError``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from telerehab_common.run_params import COMMON_PARAMS, n_joints_of
from telerehab_common.spec import ParamError, ParamSpec, check_topic, check_value

from .passivity import PASSIVITY_MODES, PASSIVITY_PORTS
from .laws import (DELAY_KINDS, LOSS_MODELS, POLICIES, BoundedDelay, ChannelConfigError, LossModel,
                   make_delay_law, make_loss_model)

__all__ = ["CHANNEL_PARAMS", "RECONFIGURABLE", "STREAMS", "TOPICS", "StreamModel",
           "build_streams", "build_stream", "reconfigured", "stream_rngs"]

STREAMS = {"m2s": "master_to_slave", "s2m": "slave_to_master"}   # prefix -> ChannelStats.stream

TOPICS = {
    "master_joint_states": "/master/joint_states",
    "master_controller_state": "/master/controller_state",
    "slave_reference": "/slave/reference",
    "slave_human_torque": "/slave/human_torque",
    "master_tau_refl": "/master/tau_refl",
    "stats": "/channel/stats",
    "master_human_torque": "/master/human_torque",
    "slave_feedback_torque": "/slave/feedback_torque",
}

_MAX_DELAY = 60.0


def _stream_specs(prefix: str, what: str) -> tuple[ParamSpec, ...]:
    def spec(key, default, text, low=None, high=None, choices=None, read_only=False):
        return ParamSpec(f"{prefix}.{key}", default, f"{what}: {text}", low, high, choices,
                         read_only=read_only)

    return (
        spec("kind", "constant", "delay law: constant (mean), uniform (mean +- jitter), normal "
             "(mean, std jitter; negative draws clipped to 0) or trace (trace_file)",
             choices=DELAY_KINDS),
        spec("mean", 0.1, "mean delay [s]", 0.0, _MAX_DELAY),
        spec("jitter", 0.0, "half width (uniform) or standard deviation (normal) of the delay "
             "[s]", 0.0, _MAX_DELAY),
        spec("maximum", 2.0, "upper bound of the delay; larger draws are clipped and counted "
             "[s]", 0.0, _MAX_DELAY),
        spec("trace_file", "", "delay trace of kind 'trace': rows 'time_s delay_s', time since "
             "the epoch, '#' comments, linear in between (empty: none)"),
        spec("loss", "none", "loss model: none, bernoulli (loss_rate) or gilbert_elliott "
             "(p_good_to_bad, p_bad_to_good, loss_good, loss_bad)", choices=LOSS_MODELS),
        spec("loss_rate", 0.0, "Bernoulli loss probability per sample", 0.0, 1.0),
        spec("p_good_to_bad", 0.01, "Gilbert-Elliott probability per sample of going good -> "
             "bad", 0.0, 1.0),
        spec("p_bad_to_good", 0.25, "Gilbert-Elliott probability per sample of going bad -> "
             "good", 0.0, 1.0),
        spec("loss_good", 0.0, "Gilbert-Elliott loss probability in the good state", 0.0, 1.0),
        spec("loss_bad", 1.0, "Gilbert-Elliott loss probability in the bad state", 0.0, 1.0),
        spec("policy", "stamp_order", "reordering: stamp_order (a sample waits for older ones) "
             "or drop_late (a sample overtaken by a newer one is dropped); fixed at start",
             choices=POLICIES, read_only=True),
    )


CHANNEL_PARAMS = COMMON_PARAMS + (
    ParamSpec("seed", 0, "Seed of the delay and loss generators (each stream gets its own)",
              low=0, high=2**31 - 1),
    ParamSpec("future_horizon", 1.0, "A master sample stamped more than this ahead of the "
              "node's clock is refused as from the future [s]", 1e-3, 3600.0),
    ParamSpec("stats_period", 1.0, "/channel/stats is published every this many seconds "
              "(simulated in lockstep, wall in realtime) and once at the end [s]", 1e-3, 3600.0),
    ParamSpec("tick_period", 0.0005, "Realtime: the release timer fires at the next due "
              "release, at most once per this period (closer releases are coalesced) [s]",
              1e-5, 0.1),
    ParamSpec("passivity", "none", "Time-domain passivity of the channel (beyond the thesis, "
              "docs/design.md): 'none' or 'tdpa' (each port's observer and controller keep the "
              "energy it lets out within what entered at the other port and arrived); fixed "
              "at start", choices=PASSIVITY_MODES, read_only=True),
    ParamSpec("passivity_reserve", 0.0, "With tdpa: energy each port may let out beyond what "
              "entered at the other port and arrived (0 = strictly passive) [J]; fixed at start",
              0.0, 100.0, read_only=True),
    ParamSpec("passivity_ports", "both", "With tdpa: the ports whose controller acts: 'both', "
              "'s2m' (the reflected torque at the master only) or 'm2s' (the motion at the "
              "slave only); both observers run; fixed at start", choices=PASSIVITY_PORTS,
              read_only=True),
    ParamSpec("feedback", False, "Force feedback for the therapist (beyond the thesis): the "
              "master's measured patient torque tau_p rides with its sample over m2s and is "
              "published on topics.slave_feedback_torque with each m2s output; fixed at start",
              read_only=True),
    ParamSpec("feedback_gain", 1.0, "The torque published for the therapist to feel is "
              "feedback_gain * tau_p as it arrived (zero before anything arrived)", 0.0, 10.0),
    *(ParamSpec(f"topics.{key}", name, f"Topic name (default {name})")
      for key, name in TOPICS.items()),
    *_stream_specs("m2s", "master -> slave (T1)"),
    *_stream_specs("s2m", "slave -> master (T2)"),
)

RECONFIGURABLE = frozenset(s.name for s in CHANNEL_PARAMS if not s.read_only)

_SPECS = {s.name: s for s in CHANNEL_PARAMS}


def reconfigured(changes, owner: str = "") -> dict:
    """The checked values of the RECONFIGURABLE parameters among ``changes`` ((name, value)
    pairs; other names are passed over, an integer for a float is converted); ParamError
    for the first bad value."""
    checked = {}
    for name, value in changes:
        if name not in RECONFIGURABLE:
            continue
        spec = _SPECS[name]
        if spec.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        checked[name] = check_value(spec, value, owner)
    return checked




@dataclass
class StreamModel:
    """The delay law, loss model and policy of one stream, with the generators they draw from."""

    prefix: str
    name: str                  # ChannelStats.stream
    law: BoundedDelay
    loss: LossModel
    policy: str
    rngs: tuple                # (delay generator, loss generator), kept when the model is rebuilt
    description: str


def stream_rngs(seed: int) -> dict[str, tuple[np.random.Generator, np.random.Generator]]:
    """Per stream, a delay and a loss generator, all independent children of ``seed``."""
    streams = np.random.SeedSequence(int(seed)).spawn(len(STREAMS))
    return {prefix: tuple(np.random.default_rng(s) for s in seq.spawn(2))
            for prefix, seq in zip(STREAMS, streams)}


def _describe(values: dict, prefix: str) -> str:
    def v(key):
        return values[f"{prefix}.{key}"]

    kind = v("kind")
    ms = 1e3
    if kind == "constant":
        law = f"constant {v('mean') * ms:g} ms"
    elif kind == "uniform":
        law = f"uniform {v('mean') * ms:g} +- {v('jitter') * ms:g} ms"
    elif kind == "normal":
        law = f"normal {v('mean') * ms:g} ms, std {v('jitter') * ms:g} ms"
    else:
        law = f"trace {v('trace_file')}"
    loss = v("loss")
    if loss == "bernoulli":
        loss = f"bernoulli {v('loss_rate'):g}"
    elif loss == "gilbert_elliott":
        loss = (f"gilbert_elliott (good->bad {v('p_good_to_bad'):g}, bad->good "
                f"{v('p_bad_to_good'):g}, loss {v('loss_good'):g}/{v('loss_bad'):g})")
    return f"{law} (max {v('maximum') * ms:g} ms), loss {loss}, {v('policy')}"


def build_stream(values: dict, prefix: str, rngs: tuple) -> StreamModel:
    """The model of stream ``prefix`` from resolved CHANNEL_PARAMS values, or ParamError."""
    def v(key):
        return values[f"{prefix}.{key}"]

    try:
        law = make_delay_law(v("kind"), mean=v("mean"), jitter=v("jitter"), maximum=v("maximum"),
                             trace_file=v("trace_file") or None, rng=rngs[0])
        loss = make_loss_model(v("loss"), rate=v("loss_rate"), p_good_to_bad=v("p_good_to_bad"),
                               p_bad_to_good=v("p_bad_to_good"), loss_good=v("loss_good"),
                               loss_bad=v("loss_bad"), rng=rngs[1])
    except ChannelConfigError as exc:
        raise ParamError(f"{prefix}: {exc}") from None
    if v("policy") not in POLICIES:
        raise ParamError(f"{prefix}.policy: '{v('policy')}' is not one of {', '.join(POLICIES)}")
    return StreamModel(prefix, STREAMS[prefix], law, loss, v("policy"), rngs,
                       _describe(values, prefix))


def build_streams(values: dict) -> dict[str, StreamModel]:
    """Both stream models ({'m2s': ..., 's2m': ...}) from resolved CHANNEL_PARAMS values.

    Also checks the joint names against the testbed and the topic names; raises ParamError
    (one line) for a bad value, a missing or malformed trace file included.
    """
    n = n_joints_of(values["testbed"])
    if len(values["joint_names"]) != n:
        raise ParamError(f"joint_names: testbed '{values['testbed']}' has {n} joint(s), "
                         f"got {len(values['joint_names'])} names")
    for key in TOPICS:
        check_topic(values[f"topics.{key}"], f"topics.{key}")
    rngs = stream_rngs(values["seed"])
    return {prefix: build_stream(values, prefix, rngs[prefix]) for prefix in STREAMS}
