"""The nodes' per-sample cores hold the same memory whatever the number of samples (issue
#34: an hour-long session). Measured per sample, never per second: the containers the cores
of a lockstep bilateral run hold (the in-process engine feeds the plants, ControllerCore,
SynthesisCore, ChannelCore, TherapistCore and EvaluatorCore every sample, as the nodes
do), counted at sample N and at sample 4N; and the evaluator fed a realtime run in which
the controller skips samples."""
from __future__ import annotations

from collections import Counter, deque

import numpy as np

from telerehab_channel.channel_core import ChannelCore
from telerehab_common.core import Host
from telerehab_common.spec import resolve
from telerehab_control.controller_core import ControllerCore
from telerehab_control.synthesis_core import SynthesisCore
from telerehab_eval.config import EVAL_PARAMS
from telerehab_eval.evaluator_core import EvaluatorCore
from telerehab_launch.bilateral_sim import simulate_bilateral
from telerehab_launch.scenario import load, parse_set
from telerehab_plant.plant_core import PlantCore
from telerehab_plant.therapist_core import TherapistCore

CORES = (PlantCore, ControllerCore, SynthesisCore, ChannelCore, TherapistCore, EvaluatorCore)
# a multiple of the reference's chunk (100 samples at 1 ms), and the run goes on past 4N
# by more than the reference's horizon (1 s): both counts see the same samples in flight
N = 1000
AFTER = 1500


def _entries(cores: list) -> Counter:
    """Entries of every container (dict, list, set, deque, tuple) the cores hold, through
    the attributes of the project's objects and the items of containers, by attribute
    path (the entries of containers inside containers are added up under one path)."""
    out: Counter = Counter()
    seen: set[int] = set()
    todo = [(f"{type(c).__name__}#{i}", c) for i, c in enumerate(cores)]
    while todo:
        path, obj = todo.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, (dict, list, set, frozenset, deque, tuple)):
            out[path] += len(obj)
            items = obj.values() if isinstance(obj, dict) else obj
            todo += [(path + "[]", v) for v in items]
        elif type(obj).__module__.startswith("telerehab"):
            fields = dict(vars(obj)) if hasattr(obj, "__dict__") else {}
            fields.update((s, getattr(obj, s)) for s in getattr(type(obj), "__slots__", ())
                          if hasattr(obj, s))
            todo += [(f"{path}.{k}", v) for k, v in fields.items()]
    return out


def _grown(scenario: str, monkeypatch) -> dict[str, int]:
    """Per attribute path, the entries the cores of a lockstep run of ``scenario`` hold at
    its 4N-th scored sample beyond those at its N-th (only what grew)."""
    sc = load(scenario)
    period = sc.get("master_plant", "period")
    sc.set(*parse_set(f"/**.duration:={(4 * N + AFTER) * period}"))
    cores, counts = [], {}
    for cls in CORES:
        def init(self, *args, _init=cls.__init__, **kwargs):
            cores.append(self)
            _init(self, *args, **kwargs)
        monkeypatch.setattr(cls, "__init__", init)
    score = EvaluatorCore._score

    def scored(self, ns, got):
        score(self, ns, got)
        if self.score.count in (N, 4 * N):
            counts[self.score.count] = _entries(cores)

    monkeypatch.setattr(EvaluatorCore, "_score", scored)
    simulate_bilateral(sc)
    return {path: n - counts[N][path] for path, n in counts[4 * N].items()
            if n > counts[N][path]}


def test_the_cores_of_a_lockstep_bilateral_run_do_not_grow_with_its_samples(monkeypatch):
    """Between sample N and 4N no container of the cores grows: what is kept per sample
    is one entry per sample somewhere. Before issue #34 the evaluator's sample join kept
    every scored stamp (3N entries more at 4N)."""
    grown = _grown("qube-tele", monkeypatch)
    assert not grown, f"entries added between sample {N} and {4 * N}: {grown}"


def _evaluator() -> EvaluatorCore:
    values = resolve(EVAL_PARAMS, {"joint_names": ["j"], "period": 0.002, "duration": 3600.0,
                                   "telepresence": True, "bilateral_start": [1.0]})
    return EvaluatorCore(values, Host.collecting(lambda: 0))


def test_the_evaluator_forgets_the_samples_a_realtime_controller_skipped():
    """In realtime the controller answers only the newest complete sample: the q, tau_p and
    tau_refl of the samples it skipped never complete; and the channel stamps tau_refl on
    the wall clock, ahead of a plant whose schedule slipped (here by 50 samples). The join
    holds the same at sample 1000 and 4000, and every answered sample is scored."""
    core = _evaluator()
    core.start(0)
    held = {}
    x = np.zeros(1)
    slip = 50
    for k in range(4000):
        ns = k * 2_000_000
        core.part(ns + slip * 2_000_000, "tau_refl", x)
        if k < slip:
            core.part(ns, "tau_refl", x)
        for part in ("q", "tau_p"):
            core.part(ns, part, x)
        if k % 3 == 0:                    # two of three samples skipped
            core.part(ns, "q_imp", (x, False))
        if k + 1 in (1000, 4000):
            held[k + 1] = (len(core.join.pending), len(core.join._open), len(core.join.done),
                           len(core.complete))
    assert held[1000] == held[4000]
    assert core.score.count == len(range(0, 4000, 3))
