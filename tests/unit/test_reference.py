"""Reference trajectory of sections 5.4-5.5 (reference.py) with the JointProfile defaults.

Defaults: q_d = (pi/4) sin(pi/4 t - pi/2) + pi/4 (period 8 s) for whole periods inside
48 s, hold at the trough (0 rad), then four 22.5 deg minimum-jerk increments of 4 s,
starting at 60 s and 8.5 s apart.
"""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from telerehab_control.reference import JointProfile, Trajectory

DEG = math.pi / 180.0
PROFILE = JointProfile()
TRAJ = Trajectory([PROFILE])
STEP_STARTS = [60.0 + 8.5 * k for k in range(4)]
STEP_ENDS = [t + 4.0 for t in STEP_STARTS]


def q(t):
    return TRAJ.sample(t).position[0]


def qd(t):
    return TRAJ.sample(t).velocity[0]


def qdd(t):
    return TRAJ.sample(t).acceleration[0]


def test_defaults_are_the_thesis_profile():
    assert PROFILE.amplitude == pytest.approx(math.pi / 4)
    assert PROFILE.frequency == pytest.approx(math.pi / 4)
    assert PROFILE.offset == pytest.approx(math.pi / 4)
    assert PROFILE.step_size == pytest.approx(22.5 * DEG)


def test_start_at_zero_at_rest():
    s = TRAJ.sample(0.0)
    assert s.position[0] == pytest.approx(0.0, abs=1e-15)          # offset - amplitude
    assert s.velocity[0] == pytest.approx(0.0, abs=1e-15)
    assert s.acceleration[0] == pytest.approx((math.pi / 4) ** 3, rel=1e-12)   # A w^2


def test_peaks_and_troughs_of_the_oscillation():
    for k in range(6):
        assert q(8.0 * k + 4.0) == pytest.approx(90 * DEG, abs=1e-12)
        assert q(8.0 * k) == pytest.approx(0.0, abs=1e-12)
        assert q(8.0 * k + 2.0) == pytest.approx(45 * DEG, abs=1e-12)
    assert max(q(t) for t in np.linspace(0, 48, 4801)) <= 90 * DEG + 1e-12


def test_oscillation_stops_after_whole_periods():
    assert PROFILE.oscillation_stop == pytest.approx(48.0, abs=1e-12)
    assert JointProfile(oscillation_end=50.0).oscillation_stop == pytest.approx(48.0)
    assert JointProfile(oscillation_end=47.9).oscillation_stop == pytest.approx(40.0)
    # period 7 s -> 6 whole periods in 48 s
    assert JointProfile(frequency=2 * math.pi / 7).oscillation_stop == pytest.approx(42.0)


def test_hold_at_the_trough_until_the_first_step():
    for t in np.linspace(48.0, 60.0, 121):
        assert q(t) == pytest.approx(0.0, abs=1e-12)
        assert qd(t) == pytest.approx(0.0, abs=1e-12)


def test_continuity_at_oscillation_stop():
    t0, e = PROFILE.oscillation_stop, 1e-7
    assert abs(q(t0 - e) - q(t0 + e)) < 1e-9
    assert abs(qd(t0 - e) - qd(t0 + e)) < 1e-6
    # (the acceleration jumps from A w^2 to 0 there; the tests below do not differentiate
    # across that instant)
    assert qdd(t0 - e) == pytest.approx((math.pi / 4) ** 3, rel=1e-6)
    assert qdd(t0 + e) == 0.0


@pytest.mark.parametrize("edge", STEP_STARTS + STEP_ENDS)
def test_continuity_around_minimum_jerk_steps(edge):
    e = 1e-7
    assert abs(q(edge - e) - q(edge + e)) < 1e-9
    assert abs(qd(edge - e) - qd(edge + e)) < 1e-8
    assert abs(qdd(edge - e) - qdd(edge + e)) < 1e-5


def test_step_levels_and_final_value():
    for k, (t_start, t_end) in enumerate(zip(STEP_STARTS, STEP_ENDS)):
        assert q(t_start) == pytest.approx(22.5 * DEG * k, abs=1e-12)
        assert q(t_end) == pytest.approx(22.5 * DEG * (k + 1), abs=1e-12)
        mid = 0.5 * (t_start + t_end)
        assert q(mid) == pytest.approx(22.5 * DEG * (k + 0.5), abs=1e-12)
        # peak velocity of the min-jerk ramp: 1.875 * step / duration
        assert qd(mid) == pytest.approx(1.875 * 22.5 * DEG / 4.0, rel=1e-12)
    for t in (STEP_ENDS[-1], 100.0, 126.0, 150.0):
        assert q(t) == pytest.approx(90 * DEG, abs=1e-12)
        assert qd(t) == 0.0 and qdd(t) == 0.0


def test_steps_are_monotone():
    ts = np.linspace(58.0, 92.0, 3401)
    pos = np.array([q(t) for t in ts])
    assert np.all(np.diff(pos) >= -1e-15)
    assert np.all(np.array([qd(t) for t in ts]) >= 0.0)


def _grid():
    """Sample times over oscillation, hold and steps, away from t = 48 s."""
    ts = np.concatenate([np.linspace(0.05, 47.95, 401), np.linspace(48.05, 95.0, 401),
                         np.array(STEP_STARTS + STEP_ENDS) + 0.013])
    return ts


def test_velocity_is_derivative_of_position():
    h = 1e-4
    for t in _grid():
        fd = (q(t + h) - q(t - h)) / (2 * h)
        # central difference error h^2/6 |q'''| <= 2e-9 here; round-off ~1e-11
        assert qd(t) == pytest.approx(fd, abs=1e-7), t


def test_acceleration_is_derivative_of_velocity():
    h = 1e-4
    for t in _grid():
        fd = (qd(t + h) - qd(t - h)) / (2 * h)
        assert qdd(t) == pytest.approx(fd, abs=1e-6), t


def test_several_joints_have_their_own_profiles():
    traj = Trajectory([JointProfile(), JointProfile(amplitude=0.3, offset=-0.2, frequency=1.0,
                                                    oscillation_end=30.0)])
    assert traj.n_joints == 2
    s = traj.sample(1.0)
    assert s.position.shape == (2,)
    assert s.position[0] == pytest.approx(q(1.0))
    assert s.position[1] == pytest.approx(0.3 * math.sin(1.0 - math.pi / 2) - 0.2)
    assert s.velocity[1] == pytest.approx(0.3 * math.cos(1.0 - math.pi / 2))


def test_empty_trajectory_rejected():
    with pytest.raises(ValueError):
        Trajectory([])


def test_reference_core_sends_whole_chunks_up_to_the_horizon_and_ends():
    """ReferenceCore: chunks of chunk_length/period samples on the sample grid, up to the
    horizon ahead of the clock, the last one cut at duration, every sample exactly once."""
    from telerehab_common.spec import ParamError
    from telerehab_control.reference_core import ReferenceCore

    class Ramp:                                   # q_d(t) = t, so a sample names its time
        def sample(self, t):
            return SimpleNamespace(position=np.array([t]))

        def samples(self, times):                 # a chunk's (what ReferenceCore asks for)
            return [self.sample(t) for t in times]

    values = {"period": 0.01, "chunk_length": 0.1, "horizon": 0.3, "duration": 0.55}
    core = ReferenceCore(values, Ramp())
    assert core.ahead(0) == [] and core.start(1_000_000_000) and not core.start(0)
    first = core.ahead(1_000_000_000)            # k <= 30 is covered: chunks at 0, 10, 20, 30
    assert [len(c) for c in first] == [10, 10, 10, 10]
    assert first[1][0][0] == 1_000_000_000 + 10 * 10_000_000
    assert first[1][0][1].position[0] == pytest.approx(0.1)
    assert core.ahead(1_000_000_000 + 50_000_000) == []          # k 5 + 30 < 40
    rest = core.ahead(1_000_000_000 + 200_000_000)               # up to k 50: the last 16
    assert [len(c) for c in rest] == [10, 6] and core.done
    stamps = [ns for c in first + rest for ns, _ in c]
    assert stamps == [1_000_000_000 + k * 10_000_000 for k in range(56)]
    with pytest.raises(ParamError, match="horizon must be at least twice chunk_length"):
        ReferenceCore({**values, "horizon": 0.15}, Ramp())


def test_a_chunk_of_samples_is_each_sample():
    from telerehab_control.config import build_trajectory
    from telerehab_control.config import REFERENCE_PARAMS
    from telerehab_common.spec import resolve
    from telerehab_launch.scenario import load
    rv = resolve(REFERENCE_PARAMS, load("exo-tele").values_for("reference"), "reference")
    traj = build_trajectory(rv)
    times = [0.0, 0.3, 47.9, 61.2, 70.05, 149.999]
    for one, chunk in zip(map(traj.sample, times), traj.samples(times)):
        for field in ("position", "velocity", "acceleration"):
            a, b = getattr(one, field), getattr(chunk, field)
            assert a.tolist() == b.tolist() and b.flags.c_contiguous and b.dtype == np.float64
    assert traj.samples([]) == []
