"""Scores a recorded bag offline, with the evaluator's accumulators. No ROS.

The evaluator node joins q (/master/joint_states), q_d,imp (/master/controller_state)
and, with ``telepresence``, tau_p (/master/human_torque) and tau_refl
(/master/tau_refl) by header stamp and feeds TrackingScore (4.23-4.24) and
TelepresenceScore (4.25-4.26) one complete sample at a time. :func:`score_bag` does
the same from the raw recorded messages: a part counts only when it has one finite
value per joint; a sample counts only when all its parts are in; samples are fed in
stamp order (the order in which they complete in the evaluator, since every stream
arrives in stamp order), up to the run's sample count, with t from the
/telerehab/start epoch. The numbers therefore equal the live final score to the last
bit.

A bag holds no parameters: they are given as a dict (flat evaluator parameter names)
or read from the ``params.yaml`` the launcher writes next to the bag folder
(``DIR/params.yaml`` for a bag in ``DIR/bag``; sections ``/**`` and ``evaluator``).
"""
from __future__ import annotations

import math
from pathlib import Path

import yaml

from telerehab_common.checks import InputError, finite_vector, stamp_ns
from telerehab_common.spec import ParamError, flatten, joint_vector, resolve
from telerehab_common.timing import SampleGrid

from .bag import Bag, BagError
from .config import EVAL_PARAMS
from .metrics import BAD, RunScore, SampleJoin, TelepresenceScore

__all__ = ["score_bag", "load_params", "OFFLINE_PARAMS", "STATE", "CONTROLLER_STATE",
           "HUMAN_TORQUE", "TAU_REFL", "START", "SCORE", "JOINT_KEYS"]

STATE = "/master/joint_states"
CONTROLLER_STATE = "/master/controller_state"
HUMAN_TORQUE = "/master/human_torque"
TAU_REFL = "/master/tau_refl"
START = "/telerehab/start"
SCORE = "/eval/score"

# keys of one joint in metrics.json "joints", in the launcher's order
JOINT_KEYS = ("name", "xi_max_deg", "xi_rmse_deg", "q_imp_max_deg", "q_imp_min_deg",
              "tp_max_nm", "tp_rmse_nm", "region_e_start_s", "region_f_start_s", "samples")

# The evaluator's parameters: scoring reads the same table.
OFFLINE_PARAMS = EVAL_PARAMS

_GLOBAL = "/**"
_EVALUATOR = "evaluator"


def load_params(path: str | Path) -> dict:
    """The evaluator's parameters (flat names) from a ROS 2 parameter file: ``/**``
    overlaid with the ``evaluator`` section. ``path`` is the file, or a bag folder (then
    the ``params.yaml`` next to it is read)."""
    path = Path(path)
    is_file = path.suffix in (".yaml", ".yml") and not path.is_dir()
    file = path if is_file else path.parent / "params.yaml"
    try:
        doc = yaml.safe_load(file.read_text())
    except FileNotFoundError:
        raise BagError(f"{file}: no such parameter file (a bag holds no parameters: "
                       "give them, or keep the launcher's params.yaml next to the bag)") from None
    except (OSError, yaml.YAMLError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BagError(f"{file}: cannot read parameters: {first}") from None
    if not isinstance(doc, dict):
        raise BagError(f"{file}: not a ROS 2 parameter file (expected a mapping)")
    out: dict = {}
    for section in (_GLOBAL, _EVALUATOR):
        body = doc.get(section) or {}
        params = body.get("ros__parameters") if isinstance(body, dict) else None
        if body and not isinstance(params, dict):
            raise BagError(f"{file}: section '{section}' has no 'ros__parameters' mapping")
        out.update(flatten(params or {}))
    return out


def _resolve(params: dict) -> dict:
    known = {s.name for s in OFFLINE_PARAMS}
    return resolve(OFFLINE_PARAMS, {k: v for k, v in params.items() if k in known},
                   _EVALUATOR, strict=False)


def _none_if_nan(x):
    if x is None:
        return None
    x = float(x)
    return None if not math.isfinite(x) else x


# |xi~| or |q_d,imp| beyond this is no joint motion: a diverged controller or bad data
_PHYSICAL_DEG = 360.0


def _warnings(joints: list[dict], duplicates: int) -> list[str]:
    """What a reader of the scores must know: values no joint can reach, and samples
    recorded twice (two publishers on a topic, e.g. two runs on one domain)."""
    out = []
    for j in joints:
        for key in ("xi_max_deg", "q_imp_max_deg", "q_imp_min_deg"):
            x = j.get(key)
            if x is not None and abs(x) > _PHYSICAL_DEG:
                out.append(f"{j['name']}: {key} {x:.6g} is not physical (> {_PHYSICAL_DEG:g} "
                           "deg): the controller diverged or the recorded states are corrupt")
    if duplicates:
        out.append(f"{duplicates} messages repeat a stamp already recorded on their topic "
                   "(a second publisher: the bag may hold two runs); the first of each was scored")
    return out


def score_bag(path: str | Path, params: dict | None = None) -> dict:
    """Score the bag at ``path``; returns the dict the launcher writes as metrics.json
    (``scenario``, ``controller``, ``strategy``, ``mode``, ``seed``, ``duration_s``,
    ``joints``), with NaN and absent telepresence values as None.

    ``params``: the evaluator's parameters (flat names: joint_names, period, duration,
    mode, telepresence, bilateral_start, region_f_threshold, ...); None reads them from
    the params.yaml next to the bag folder. Joint names not given are those of the
    first /master/joint_states message. Raises BagError (bag or parameter file) or
    ParamError (a parameter value).
    """
    path = Path(path)
    bag = Bag(path)  # checks the path first: a missing bag is named as such
    given = dict(load_params(path) if params is None else params)
    p = _resolve(given)
    bilateral = p["telepresence"]
    parts = ("q", "q_imp") + (("tau_p", "tau_refl") if bilateral else ())
    topic_part = {STATE: "q", CONTROLLER_STATE: "q_imp"}
    if bilateral:
        topic_part.update({HUMAN_TORQUE: "tau_p", TAU_REFL: "tau_refl"})
    needed = list(topic_part) + ([START] if bilateral else [])

    with bag:
        topics = bag.topics
        missing = [t for t in needed if t not in topics or topics[t].count == 0]
        if missing:
            why = (" (telepresence is on)"
                   if bilateral and set(missing) - {STATE, CONTROLLER_STATE} else "")
            raise BagError(f"{path}: no messages on {', '.join(missing)}{why}")
        if "joint_names" in given:
            names = list(p["joint_names"])
        else:  # the names of the first state message
            states = bag.messages([STATE])
            first = next(states, None)
            states.close()
            names = list(first[2].name) if first is not None else []
        if not names:
            raise BagError(f"{path}: no joint names (give joint_names; the first {STATE} "
                           "message has none)")
        n = len(names)
        join = SampleJoin(parts)
        complete: dict[int, dict] = {}
        epoch_ns = None
        starts: dict[tuple[int, str], None] = {}
        final = None
        last_score = None
        for topic, _, msg in bag.messages(list(topic_part) + [START, SCORE]):
            if topic == START:
                starts[(stamp_ns(msg.stamp), msg.frame_id)] = None
                if epoch_ns is None:
                    epoch_ns = stamp_ns(msg.stamp)
                continue
            if topic == SCORE:
                last_score = msg
                if msg.final and final is None:
                    final = msg
                continue
            part = topic_part[topic]
            if part == "q":
                values, what = msg.position, f"{STATE} position"
            elif part == "q_imp":
                values, what = msg.position_impedance, f"{CONTROLLER_STATE} position_impedance"
            else:
                values, what = msg.torque, f"{topic} torque"
            try:
                vector = finite_vector(values, n, what)
            except InputError:
                vector = BAD  # the evaluator rejects it as well: the sample is not scored
            if part == "q_imp":
                vector = (vector, bool(getattr(msg, "rejected", False)))  # older bags: no field
            ns = stamp_ns(msg.header.stamp)
            got = join.add(ns, part, vector)
            if got is not None:
                complete[ns] = got

    if len(starts) > 1:
        runs = ", ".join(f"'{rid or '-'}' at {ep} ns" for ep, rid in starts)
        raise BagError(f"{path}: the bag holds {len(starts)} runs ({START}: {runs}); "
                       "two graphs shared a ROS domain, the scores would mix them")
    stamps = sorted(complete)
    if epoch_ns is None:
        if bilateral:
            raise BagError(f"{path}: no messages on {START} (the epoch of region E)")
        # tracking scores do not depend on time; the first complete sample is sample 0
        epoch_ns = stamps[0] if stamps else 0
    grid = SampleGrid.of(epoch_ns, p["period"])
    expected = grid.steps(p["duration"])
    telepresence = None
    if bilateral:
        try:
            e_start = joint_vector(p, "bilateral_start", n)
        except ParamError as exc:
            raise ParamError(f"{_EVALUATOR}.{exc}") from None
        telepresence = TelepresenceScore(names, e_start, p["region_f_threshold"])
    score = RunScore(names, telepresence)
    last_ns = None
    for ns in stamps:
        last_ns = ns
        score.update(grid.time(grid.tick(ns)), complete[ns])
        if expected and score.count >= expected:
            break  # the evaluator publishes its final score here

    tp = telepresence.result() if telepresence is not None else [{}] * n
    joints = []
    for m, t in zip(score.tracking.result(), tp):
        joints.append({
            "name": m.name, "xi_max_deg": _none_if_nan(m.xi_max_deg),
            "xi_rmse_deg": _none_if_nan(m.xi_rmse_deg),
            "q_imp_max_deg": _none_if_nan(m.q_imp_max_deg),
            "q_imp_min_deg": _none_if_nan(m.q_imp_min_deg),
            "tp_max_nm": _none_if_nan(t.get("tp_max_nm")),
            "tp_rmse_nm": _none_if_nan(t.get("tp_rmse_nm")),
            "region_e_start_s": _none_if_nan(t.get("region_e_start_s")),
            "region_f_start_s": _none_if_nan(t.get("region_f_start_s")),
            "samples": int(m.samples)})
    src = final if final is not None else last_score
    out = {
        "scenario": src.scenario if src is not None else (p["scenario"] or None),
        "controller": src.controller if src is not None else (p["controller"] or None),
        "strategy": src.strategy if src is not None else (p["strategy"] or None),
        "mode": src.mode if src is not None else p["mode"],
        "seed": int(src.seed) if src is not None else int(p["seed"]),
        "duration_s": grid.time(grid.tick(last_ns) + 1) if last_ns is not None else 0.0,
        "joints": joints,
        "rejected_samples": score.rejected,
        "unscored_samples": score.unscored,
        "warnings": _warnings(joints, join.duplicates),
    }
    return out
