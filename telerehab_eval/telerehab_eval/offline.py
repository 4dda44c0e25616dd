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
from dataclasses import dataclass, field
from pathlib import Path

from telerehab_common.checks import InputError, finite_vector, stamp_ns
from telerehab_common.param_file import ParamFileError, read_param_file
from telerehab_common.spec import ParamError, flatten, joint_vector, resolve
from telerehab_common.timing import SampleGrid

from .bag import Bag, BagError
from .config import EVAL_PARAMS
from .regions import region_starts
from .metrics import BAD, RunScore, SampleJoin, TelepresenceScore, longest_run_s

__all__ = ["score_bag", "load_params", "run_folder", "check_match", "OFFLINE_PARAMS", "STATE", "CONTROLLER_STATE",
           "SLAVE_CONTROLLER_STATE", "HUMAN_TORQUE", "TAU_REFL", "START", "SCORE", "JOINT_KEYS"]

STATE = "/master/joint_states"
CONTROLLER_STATE = "/master/controller_state"
SLAVE_CONTROLLER_STATE = "/slave/controller_state"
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
    file = path if is_file else run_folder(path) / "params.yaml"
    try:
        doc = read_param_file(file)        # typed as rcl types it (1e-3 is a double)
    except ParamFileError as exc:
        raise BagError(str(exc)) from None
    except FileNotFoundError:
        raise BagError(f"{file}: no such parameter file (a bag holds no parameters: "
                       "give them, or keep the launcher's params.yaml next to the bag)") from None
    except OSError as exc:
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


def run_folder(bag: Path) -> Path:
    """The run folder of a bag: DIR of ``DIR/bag`` and of its file ``DIR/bag/bag.mcap``
    (a .mcap inside a rosbag2 folder, also one whose metadata.yaml a killed run never
    wrote: DIR holds params.yaml, DIR/bag does not); the folder of a lone .mcap file."""
    bag = Path(bag)
    if bag.suffix == ".mcap" and not bag.is_dir():
        folder = bag.parent
        inside = (folder / "metadata.yaml").exists() or (
            not (folder / "params.yaml").exists() and (folder.parent / "params.yaml").exists())
        return folder.parent if inside else folder
    return bag.parent


def check_match(path: Path, given: dict, names: list[str], score, period: float) -> None:
    """BagError naming the first way the parameters ``given`` are not the bag's run:
    another scenario than the evaluator's ``score`` in the bag, other joints than its
    /master/joint_states, another duration than its final score's. (A bag without a
    final score, of a killed run, is checked on scenario and joints only.)"""
    def refuse(what: str) -> None:
        raise BagError(f"{path}: the parameters are not this bag's run: {what}")
    if score is not None and given.get("scenario") and given["scenario"] != score.scenario:
        refuse(f"scenario '{given['scenario']}', the bag's is '{score.scenario}'")
    if "joint_names" in given and list(given["joint_names"]) != list(names):
        refuse(f"joints {list(given['joint_names'])}, the bag's {list(names)}")
    # (a final score covers the run to its last scored sample: unusable samples at the end
    # move it by a few periods)
    if "duration" in given and score is not None and score.final and \
            abs(score.duration_s - float(given["duration"])) > max(
                10 * period, 0.05 * float(given["duration"])):
        refuse(f"duration {float(given['duration']):g} s, the bag's run "
               f"{score.duration_s:g} s")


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
    topic_part = _topic_parts(bilateral)
    with bag:
        try:
            _check_topics(path, bag, list(topic_part) + ([START] if bilateral else []),
                          bilateral)
        except BagError:
            # a topic missing because the parameters are another scenario's (qube-tele's on
            # a qube-single bag): say that, as the other way round does
            _check_scenario(path, bag, given)
            raise
        names = _joint_names(path, bag, list(p["joint_names"]) if "joint_names" in given else None)
        recorded = _joint_names(path, bag, None) if "joint_names" in given else names
        rec = _read_samples(bag, topic_part, len(names))
    _check_one_run(path, rec.starts)
    stamps = sorted(rec.complete)
    grid = _sample_grid(path, p, rec.epoch_ns, stamps, bilateral)
    check_match(path, given, recorded, rec.final or rec.last_score, p["period"])
    expected = grid.steps(p["duration"])
    score = RunScore(names, _telepresence_score(p, names) if bilateral else None,
                     _region_starts(p, len(names)))
    last_ns = _feed(score, grid, stamps, rec.complete, expected)
    joints = _joint_results(score, len(names))
    return {
        **_run_info(rec.final if rec.final is not None else rec.last_score, p),
        "duration_s": grid.time(grid.tick(last_ns) + 1) if last_ns is not None else 0.0,
        "joints": joints,
        # per joint name, the same scores per region of Tables 5.1/5.6/5.11 (RegionScore)
        "regions": dict(zip(names, score.regions.result())),
        "rejected_samples": score.rejected,
        "unscored_samples": score.unscored,
        "saturated_s": _saturated_s(rec, grid, expected),
        "warnings": _warnings(joints, rec.duplicates),
    }


def _saturated_s(rec: _Recorded, grid: SampleGrid, expected: int) -> dict[str, float]:
    """Per site that recorded its controller states: the longest run of consecutive
    saturated commands within the run [s], as the sweep's lock-up criterion counts it."""
    end = grid.stamp(expected)
    return {site: longest_run_s([flags[ns] for ns in sorted(flags) if ns < end], grid.period)
            for site, flags in rec.saturated.items() if flags}


def _check_scenario(path: Path, bag: Bag, given: dict) -> None:
    """check_match's scenario line when the bag's scores name another scenario."""
    if not given.get("scenario") or SCORE not in bag.topics:
        return
    last = None
    for _topic, _t, msg in bag.messages([SCORE], fields={SCORE: ("scenario",)}):
        last = msg
    if last is not None and last.scenario and last.scenario != given["scenario"]:
        raise BagError(f"{path}: the parameters are not this bag's run: scenario "
                       f"'{given['scenario']}', the bag's is '{last.scenario}'")


def _topic_parts(bilateral: bool) -> dict[str, str]:
    """The sample part each scored topic carries (telepresence adds the two torques)."""
    topic_part = {STATE: "q", CONTROLLER_STATE: "q_imp"}
    if bilateral:
        topic_part.update({HUMAN_TORQUE: "tau_p", TAU_REFL: "tau_refl"})
    return topic_part


def _check_topics(path: Path, bag: Bag, needed: list[str], bilateral: bool) -> None:
    """BagError naming the needed topics that have no messages in the bag."""
    topics = bag.topics
    missing = [t for t in needed if t not in topics or topics[t].count == 0]
    if missing:
        why = (" (telepresence is on)"
               if bilateral and set(missing) - {STATE, CONTROLLER_STATE} else "")
        raise BagError(f"{path}: no messages on {', '.join(missing)}{why}")


def _joint_names(path: Path, bag: Bag, given: list[str] | None) -> list[str]:
    """The given joint names, else those of the first state message (BagError if none)."""
    if given is not None:
        names = given
    else:
        states = bag.messages([STATE])
        first = next(states, None)
        states.close()
        names = list(first[2].name) if first is not None else []
    if not names:
        raise BagError(f"{path}: no joint names (give joint_names; the first {STATE} "
                       "message has none)")
    return names


@dataclass
class _Recorded:
    """What the bag's messages give the score: the complete samples by stamp, the run
    starts (epoch, run id), the evaluator's scores and the repeated stamps."""

    complete: dict[int, dict] = field(default_factory=dict)
    epoch_ns: int | None = None
    starts: dict[tuple[int, str], None] = field(default_factory=dict)
    final: object = None
    last_score: object = None
    duplicates: int = 0
    saturated: dict[str, dict[int, bool]] = field(
        default_factory=lambda: {"master": {}, "slave": {}})   # controller_state.saturated


# the fields the score reads of each topic (the rest of a message is stepped over, never
# decoded: bag.fields); the start and score messages are decoded whole
_FIELDS = {STATE: ("header", "position"),
           CONTROLLER_STATE: ("header", "position_impedance", "saturated", "rejected"),
           SLAVE_CONTROLLER_STATE: ("header", "saturated"),
           HUMAN_TORQUE: ("header", "torque"), TAU_REFL: ("header", "torque")}


def _read_samples(bag: Bag, topic_part: dict[str, str], n: int) -> _Recorded:
    """Join the recorded parts by stamp, as the evaluator does, and note the starts and
    scores."""
    parts = tuple(topic_part.values())
    join = SampleJoin(parts)
    rec = _Recorded()
    for topic, _, msg in bag.messages(list(topic_part) + [START, SCORE, SLAVE_CONTROLLER_STATE],
                                      fields=_FIELDS):
        if topic in (CONTROLLER_STATE, SLAVE_CONTROLLER_STATE):
            site = "master" if topic == CONTROLLER_STATE else "slave"
            rec.saturated[site].setdefault(stamp_ns(msg.header.stamp), bool(msg.saturated))
            if topic == SLAVE_CONTROLLER_STATE:
                continue
        if topic == START:
            rec.starts[(stamp_ns(msg.stamp), msg.frame_id)] = None
            if rec.epoch_ns is None:
                rec.epoch_ns = stamp_ns(msg.stamp)
            continue
        if topic == SCORE:
            rec.last_score = msg
            if msg.final and rec.final is None:
                rec.final = msg
            continue
        part = topic_part[topic]
        value = _part_value(topic, part, msg, n)
        ns = stamp_ns(msg.header.stamp)
        got = join.add(ns, part, value)
        if got is not None:
            rec.complete[ns] = got
    rec.duplicates = join.duplicates
    return rec


def _part_value(topic: str, part: str, msg, n: int):
    """The value of one part: a finite vector of n joints or BAD; q_imp also carries the
    controller's rejected flag."""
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
    return vector


def _check_one_run(path: Path, starts: dict[tuple[int, str], None]) -> None:
    """BagError when the bag holds the starts of more than one run."""
    if len(starts) > 1:
        runs = ", ".join(f"'{rid or '-'}' at {ep} ns" for ep, rid in starts)
        raise BagError(f"{path}: the bag holds {len(starts)} runs ({START}: {runs}); "
                       "two graphs shared a ROS domain, the scores would mix them")


def _sample_grid(path: Path, p: dict, epoch_ns: int | None, stamps: list[int],
                 bilateral: bool) -> SampleGrid:
    """The run's sample grid: from the /telerehab/start epoch, or (tracking only) from
    the first complete sample."""
    if epoch_ns is None:
        if bilateral:
            raise BagError(f"{path}: no messages on {START} (the epoch of region E)")
        # tracking scores do not depend on time; the first complete sample is sample 0
        epoch_ns = stamps[0] if stamps else 0
    return SampleGrid.of(epoch_ns, p["period"])


def _telepresence_score(p: dict, names: list[str]) -> TelepresenceScore:
    """TelepresenceScore (4.25-4.26) with the evaluator's region E start and F threshold."""
    try:
        e_start = joint_vector(p, "bilateral_start", len(names))
    except ParamError as exc:
        raise ParamError(f"{_EVALUATOR}.{exc}") from None
    return TelepresenceScore(names, e_start, p["region_f_threshold"])


def _region_starts(p: dict, n: int):
    """The evaluator's region boundaries (regions.region_starts), named as its parameters."""
    try:
        return region_starts(p, n)
    except ParamError as exc:
        raise ParamError(f"{_EVALUATOR}.{exc}") from None


def _feed(score: RunScore, grid: SampleGrid, stamps: list[int], complete: dict[int, dict],
          expected: int) -> int | None:
    """Feed the complete samples in stamp order, up to the run's sample count; returns
    the stamp of the last one fed."""
    last_ns = None
    for ns in stamps:
        last_ns = ns
        score.update(grid.time(grid.tick(ns)), complete[ns])
        if expected and score.count >= expected:
            break  # the evaluator publishes its final score here
    return last_ns


def _joint_results(score: RunScore, n: int) -> list[dict]:
    """The scores of each joint, keyed as in metrics.json (JOINT_KEYS), NaN as None."""
    tp = score.telepresence.result() if score.telepresence is not None else [{}] * n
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
    return joints


def _run_info(src, p: dict) -> dict:
    """Scenario, controller, strategy, mode and seed: from the evaluator's final (else
    last) score in the bag, else from the parameters."""
    return {
        "scenario": src.scenario if src is not None else (p["scenario"] or None),
        "controller": src.controller if src is not None else (p["controller"] or None),
        "strategy": src.strategy if src is not None else (p["strategy"] or None),
        "mode": src.mode if src is not None else p["mode"],
        "seed": int(src.seed) if src is not None else int(p["seed"]),
    }
