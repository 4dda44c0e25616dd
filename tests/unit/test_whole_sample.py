"""A whole sample handed to a core at once (the in-process engine's ``sample`` entries) is
taken as its parts one by one are: the same outputs, the same refusals, the same lines."""
from __future__ import annotations

import gc
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from telerehab_common.checks import InputError
from telerehab_common.core import Host
from telerehab_control.config import build_controller, build_synthesis
from telerehab_control.controller_core import ControllerCore
from telerehab_control.reference import Sample
from telerehab_control.synthesis_core import SynthesisCore
from telerehab_eval.evaluator_core import EvaluatorCore
from telerehab_launch.bilateral_sim import resolve_bilateral
from telerehab_launch.scenario import load
from telerehab_plant.therapist_config import therapist_config
from telerehab_plant.therapist_core import SAME_AS_STATE, TherapistCore

MS = 1_000_000
N = 12
BAD = {3: "state", 5: "torque", 8: "motion", 10: "both"}   # sample -> which part is refused


@pytest.fixture(scope="module")
def values():
    v = resolve_bilateral(load("qube-tele"))
    return {node: {**section, "period": 0.001} for node, section in v.items()}


def _bad(what: str) -> InputError:
    return InputError(f"{what}: non-finite value [nan]", "non-finite")


def _parts(k: int):
    """(q, qd, tau, motion) of sample k, with the part BAD names refused."""
    q, qd = np.array([0.01 * k]), np.array([0.1])
    tau = np.array([0.2 + 0.01 * k])
    motion = None if k < 2 else Sample(np.array([0.02 * k]), np.array([0.2]), np.zeros(1))
    which = BAD.get(k)
    if which in ("state", "both"):
        q = _bad("joint state")
    if which in ("torque", "both"):
        tau = _bad("human torque")
    if which == "motion":
        motion = _bad("/slave/reference")
    return q, qd, tau, motion


def _summary(outputs) -> list:
    return [(o.stamp_ns, o.rejected, None if o.step is None else o.step.command.tolist())
            for o in outputs]


@pytest.mark.parametrize("site", ["master", "slave"])
def test_controller_sample_is_its_parts(values, site):
    cv = values["master_controller" if site == "master" else "slave_controller"]
    runs = []
    for whole in (False, True):
        host = Host.collecting(lambda: 0)
        core = ControllerCore({**cv, "mode": "lockstep"}, build_controller(cv), host)
        core.start(0)
        if site == "master":
            core.reference([(k * MS, Sample(np.array([0.03 * k]), np.zeros(1), np.zeros(1)))
                            for k in range(N)])
        got = []
        for k in range(N):
            q, qd, tau, motion = _parts(k)
            net = _bad("tau_net") if k == 6 else np.array([0.1])
            extra = ({"motion": motion} if site == "slave" else
                     {"tau_net": net} if core.source == "topic" else {})
            if whole:
                got += core.sample(k * MS, q, qd, tau, **extra)
            else:
                if "motion" in extra:
                    got += core.site_motion(k * MS, motion)
                got += core.state(k * MS, q, qd) + core.human_torque(k * MS, tau)
                if "tau_net" in extra:
                    got += core.tau_net(k * MS, net)
        runs.append((_summary(got), host.lines))
    assert runs[0] == runs[1]
    assert any(r for _, r, _ in runs[0][0]) and any(c for _, _, c in runs[0][0])


def test_synthesis_sample_is_its_parts(values):
    sv = values["synthesis"]
    runs = []
    for whole in (False, True):
        host = Host.collecting(lambda: 0)
        core = SynthesisCore({**sv, "mode": "lockstep"}, build_synthesis(sv), host)
        core.start(0)
        got = []
        for k in range(N):
            _, _, tau, _ = _parts(k)
            refl = _bad("/master/tau_refl") if k == 7 else np.array([-0.1 * k])
            got += (core.sample(k * MS, tau, refl) if whole else
                    core.patient_torque(k * MS, tau) + core.reflected_torque(k * MS, refl))
        runs.append(([(ns, t.tolist()) for ns, t in got], host.lines))
    assert runs[0] == runs[1] and len(runs[0][0]) == N and len(runs[0][1]) == 3


def test_therapist_sample_is_its_parts(values):
    tv = values["therapist"]
    runs = []
    for whole in (False, True):
        host = Host.collecting(lambda: 0)
        cfg = therapist_config(tv)
        core = TherapistCore({**tv, "mode": "lockstep"}, cfg, cfg.integral(), host)
        core.start(0)
        got = []
        for k in range(N):
            q, _, _, motion = _parts(k)
            q_desl = (SAME_AS_STATE if motion is None else motion
                      if isinstance(motion, InputError) else motion.position)
            if whole:
                got += core.sample(k * MS, q_desl, q)
            else:
                got += core.reference(k * MS, q_desl) + core.state(k * MS, q)
        runs.append(([(ns, t.tolist()) for ns, t in got], host.lines))
    assert runs[0] == runs[1] and len(runs[0][0]) == N and runs[0][1]


def test_evaluator_sample_is_its_parts(values):
    ev = values["evaluator"]
    runs = []
    for whole in (False, True):
        host = Host.collecting(lambda: 0)
        core = EvaluatorCore({**ev, "duration": N * 1e-3}, host)
        core.start(0)
        done = []
        for k in range(N):
            q, _, tau, _ = _parts(k)
            parts = {"q": q, "q_imp": (np.array([0.01 * k]), k == 4), "tau_p": tau,
                     "tau_refl": np.array([-0.2])}
            if whole:
                done.append(core.sample(k * MS, parts))
            else:
                done.append([core.part(k * MS, p, v) for p, v in parts.items()][-1])
        runs.append((done, core.joints(), core.refused, core.score.rejected, host.lines))
    assert runs[0] == runs[1]
    assert runs[0][0][-1] and runs[0][2] == 4 and runs[0][3] == 1     # 3, 5, 10 (two parts)


def test_the_collector_is_frozen_for_a_run_and_given_back():
    from telerehab_common.process import collector_frozen
    before = gc.get_freeze_count()

    @collector_frozen()
    def run():
        return gc.get_freeze_count()

    assert run() > before and gc.get_freeze_count() == before


def test_a_frozen_process_keeps_its_frozen_heap():
    child = textwrap.dedent("""
        import gc
        from telerehab_common.process import collector_frozen, freeze_garbage_collector
        frozen = freeze_garbage_collector()
        with collector_frozen():
            inside = gc.get_freeze_count()
        print(frozen == inside == gc.get_freeze_count())
    """)
    out = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True,
                         check=True, timeout=60).stdout.split()
    assert out == ["True"]


def _emits(emits) -> list:
    return [(e.kind, e.prefix, e.stamp_ns, None if e.output is None else
             (e.output.stamp_ns, e.output.sent_ns, repr(e.output.item))) for e in emits]


@pytest.mark.parametrize("feedback,passivity", [(False, "none"), (True, "none"),
                                                (False, "tdpa")])
def test_channel_master_sample_is_its_parts(values, feedback, passivity):
    from telerehab_channel.channel_core import ChannelCore
    from telerehab_channel.config import build_streams
    cv = {**values["channel"], "feedback": feedback, "passivity": passivity,
          "mode": "lockstep", "duration": N * 1e-3, "m2s.mean": 0.003, "s2m.mean": 0.003}
    runs = []
    for whole in (False, True):
        host = Host.collecting(lambda: 0)
        core = ChannelCore(dict(cv), build_streams(cv), host)
        got = _emits(core.start(0))
        for k in range(N):
            q, qd, tau, motion = _parts(k)
            state = q if isinstance(q, InputError) else (q, qd)
            control = motion if isinstance(motion, InputError) else np.array([0.03 * k])
            if whole:
                got += _emits(core.master_port(k * MS, None if state is q else qd))
                got += _emits(core.master_sample(k * MS, state, control, tau))
            else:
                got += _emits(core.master_state(k * MS, state))
                got += _emits(core.master_torque(k * MS, tau) + core.master_control(k * MS, control))
            got += _emits(core.slave_torque(k * MS, np.array([0.05])))
        runs.append((got, host.lines))
    assert runs[0] == runs[1]
    assert any(kind == "output" and prefix == "m2s" and out[2] != "None"
               for kind, prefix, _, out in runs[0][0]) and runs[0][1]
