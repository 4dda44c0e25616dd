"""AdaptiveImpedanceController (controller.py): the control law of (5.16)/(6.7), the
adaptation laws and the software safety limits of section 4.4.2."""
import math

import numpy as np
import pytest

from telerehab_control.controller import (AdaptiveImpedanceController, Gains, SafetyLimits,
                                          make_estimator)
from telerehab_control.estimators import (RbfEstimator, SlotineLiEstimator, TwoLinkRegressor,
                                          gaussian_layer)
from telerehab_control.impedance import ImpedanceModel
from telerehab_control.reference import Sample
from telerehab_plant.dynamics import EXO_TABLE_4_1

DT = 1e-3
CENTERS = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
TORQUE_MAX = np.array([10.0, 5.0])


def limits_2dof():
    return SafetyLimits(torque_max=TORQUE_MAX.copy(),
                        position_min=np.radians([0.0, -45.0]),
                        position_max=np.radians([90.0, 45.0]),
                        position_tolerance=math.radians(5.0),
                        velocity_max=np.array([5.0, 5.0]))


def gains_2dof(ki=1.0, kr=0.05):
    return Gains(lam=np.array([10.0, 10.0]), kp=np.array([2.0, 1.0]), ki=np.full(2, ki),
                 kr=np.full(2, kr), eps=np.full(2, 0.05))


def estimator(kind):
    if kind == "arii":
        return make_estimator("arii", 2, gamma=[0.02, 1.0, 1.0],
                              initial=EXO_TABLE_4_1.base_parameters())
    return make_estimator("rbfnn", 2, m_centers=np.vstack([CENTERS] * 2),
                          c_centers=np.vstack([CENTERS] * 4), width=20.0, gamma_m=1.0,
                          gamma_c=0.4)


def make_controller(kind="arii", **gain_kw):
    imp = ImpedanceModel([0.013, 0.013], [0.667, 0.667], [2.667, 2.667])
    return AdaptiveImpedanceController(kind, estimator(kind), imp, gains_2dof(**gain_kw),
                                       limits_2dof())


def ref(pos=(0.5, 0.0), vel=(0.0, 0.0), acc=(0.0, 0.0)):
    return Sample(np.array(pos, float), np.array(vel, float), np.array(acc, float))


IN_RANGE_Q = np.array([0.5, 0.1])
ZERO = np.zeros(2)


# ------------------------------------------------------------------ the law itself
def test_first_command_matches_equation_5_16():
    ctl = make_controller("arii", ki=0.7, kr=0.3)
    q, qd = np.array([0.6, -0.2]), np.array([0.3, -0.4])
    r_s = ref(pos=(0.5, -0.1), vel=(0.2, 0.1), acc=(-0.3, 0.5))
    tau_p, tau_net = np.array([0.2, -0.1]), np.array([0.4, -0.3])
    g = ctl.gains
    step = ctl.update(q, qd, r_s, tau_p, tau_net, DT)
    # impedance state is zero on the first call: q~'' = -tau_net / J (eq. 5.5 with the sign)
    qt_dd = -tau_net / 0.013
    xi, xi_dot = q - r_s.position, qd - r_s.velocity
    v, v_dot = r_s.velocity - g.lam * xi, r_s.acceleration - g.lam * xi_dot
    r = xi_dot + g.lam * xi
    y = TwoLinkRegressor()(q, qd, v_dot + qt_dd, v)
    u = (y @ EXO_TABLE_4_1.base_parameters() - g.kp * r - 0.0
         - g.kr * r / (np.abs(r) + g.eps) + tau_p)
    np.testing.assert_allclose(step.command_unsaturated, u, rtol=1e-12)
    np.testing.assert_allclose(step.sliding_error, r, rtol=1e-12)
    np.testing.assert_allclose(step.impedance_error, xi, rtol=1e-12)
    np.testing.assert_allclose(step.command, np.clip(u, -TORQUE_MAX, TORQUE_MAX))
    assert step.fault == ""
    # second call: the integral of r enters with -K_i
    imp_pos, imp_vel = ctl.impedance.position.copy(), ctl.impedance.velocity.copy()
    step2 = ctl.update(q, qd, r_s, tau_p, tau_net, DT)
    xi2 = q - r_s.position - imp_pos
    r2 = qd - r_s.velocity - imp_vel + g.lam * xi2
    qt_dd2 = (-tau_net - 0.667 * imp_vel - 2.667 * imp_pos) / 0.013
    a2 = r_s.acceleration - g.lam * (qd - r_s.velocity - imp_vel) + qt_dd2
    b2 = r_s.velocity - g.lam * xi2 + imp_vel
    u2 = (TwoLinkRegressor()(q, qd, a2, b2) @ step2.estimates
          - g.kp * r2 - g.ki * (r * DT) - g.kr * r2 / (np.abs(r2) + g.eps) + tau_p)
    np.testing.assert_allclose(step2.command_unsaturated, u2, rtol=1e-10)


def test_positive_patient_torque_pulls_impedance_reference_toward_rest():
    ctl = make_controller("arii")
    r_s = ref(pos=(0.5, 0.0))
    for _ in range(2000):
        step = ctl.update(r_s.position, ZERO, r_s, ZERO, np.array([1.0, 0.5]), DT)
    # q_d,imp = q_d + q~ with q~ -> -tau_net / K
    np.testing.assert_allclose(step.position_impedance - r_s.position,
                               [-1.0 / 2.667, -0.5 / 2.667], rtol=1e-3)


def test_arii_adaptation_law():
    est = make_estimator("arii", 2, gamma=[0.02, 1.0, 2.0], initial=[0.1, 0.01, 0.003])
    q, qd = np.array([0.3, 0.7]), np.array([0.2, -0.5])
    a, b, r = np.array([1.0, -2.0]), np.array([0.5, 0.4]), np.array([0.03, -0.02])
    y = TwoLinkRegressor()(q, qd, a, b)
    p0 = est.values()
    est.adapt(q, qd, a, b, r, DT)
    np.testing.assert_allclose(est.values(), p0 - DT * (y.T @ r) / np.array([0.02, 1.0, 2.0]),
                               rtol=1e-12)
    np.testing.assert_allclose(est.feedforward(q, qd, a, b), y @ est.values(), rtol=1e-12)


def test_arii_adaptation_after_a_feedforward_uses_the_rows_of_its_own_inputs():
    """adapt() after feedforward() of the same inputs equals adapt() alone, and after
    feedforward() of other inputs it uses its own (the regressor rows are reused only for
    the same q, q', a, b)."""
    q, qd = np.array([0.3, 0.7]), np.array([0.2, -0.5])
    a, b, r = np.array([1.0, -2.0]), np.array([0.5, 0.4]), np.array([0.03, -0.02])
    make = lambda: make_estimator("arii", 2, gamma=[0.02, 1.0, 2.0],  # noqa: E731
                                  initial=[0.1, 0.01, 0.003])
    alone, same, other = make(), make(), make()
    alone.adapt(q, qd, a, b, r, DT)
    same.feedforward(q, qd, a, b)
    same.adapt(q, qd, a, b, r, DT)
    other.feedforward(q + 0.1, qd, a, b)
    other.adapt(q, qd, a, b, r, DT)
    assert same.values().tolist() == alone.values().tolist() == other.values().tolist()


def test_rbf_network_and_weight_law():
    est = estimator("rbfnn")
    rng = np.random.default_rng(0)
    est.w_m[:] = rng.normal(size=est.w_m.shape)
    est.w_c[:] = rng.normal(size=est.w_c.shape)
    q, qd = np.array([0.3, -0.6]), np.array([1.2, 0.4])
    a, b, r = np.array([1.0, -2.0]), np.array([0.5, 0.4]), np.array([0.03, -0.02])
    phi_m = np.exp(-np.sum((np.vstack([CENTERS] * 2) - q[:, None]) ** 2, axis=0) / 400.0)
    z = np.concatenate([q, qd])
    phi_c = np.exp(-np.sum((np.vstack([CENTERS] * 4) - z[:, None]) ** 2, axis=0) / 400.0)
    np.testing.assert_allclose(gaussian_layer(q, np.vstack([CENTERS] * 2), 20.0), phi_m)
    m_hat, c_hat = est.w_m @ phi_m, est.w_c @ phi_c
    np.testing.assert_allclose(est.feedforward(q, qd, a, b), m_hat @ a + c_hat @ b, rtol=1e-12)
    w_m0, w_c0 = est.w_m.copy(), est.w_c.copy()
    est.adapt(q, qd, a, b, r, DT)
    for i in range(2):
        for j in range(2):
            np.testing.assert_allclose(est.w_m[i, j], w_m0[i, j] - DT * 1.0 * phi_m * a[j] * r[i],
                                       rtol=1e-12)
            np.testing.assert_allclose(est.w_c[i, j], w_c0[i, j] - DT * 0.4 * phi_c * b[j] * r[i],
                                       rtol=1e-12)
    np.testing.assert_allclose(est.values()[:4], m_hat.ravel())


def test_adapt_false_freezes_the_estimates():
    for kind in ("arii", "rbfnn"):
        ctl = make_controller(kind)
        ctl.update(np.array([0.6, 0.1]), np.array([0.2, 0.0]), ref(), ZERO, ZERO, DT)
        before = np.concatenate([np.ravel(a) for a in _state(ctl.estimator)])
        ctl.update(np.array([0.6, 0.1]), np.array([0.2, 0.0]), ref(), ZERO, ZERO, DT, adapt=False)
        after = np.concatenate([np.ravel(a) for a in _state(ctl.estimator)])
        np.testing.assert_array_equal(before, after)
        ctl.update(np.array([0.6, 0.1]), np.array([0.2, 0.0]), ref(), ZERO, ZERO, DT)
        again = np.concatenate([np.ravel(a) for a in _state(ctl.estimator)])
        assert not np.array_equal(after, again)


def _state(est):
    if isinstance(est, SlotineLiEstimator):
        return (est.p.copy(),)
    return est.w_m.copy(), est.w_c.copy()


def test_make_estimator_validation():
    assert isinstance(make_estimator("arii", 1), SlotineLiEstimator)
    assert isinstance(estimator("rbfnn"), RbfEstimator)
    with pytest.raises(ValueError):
        make_estimator("pid", 2)
    with pytest.raises(ValueError):
        make_estimator("arii", 3)
    with pytest.raises(ValueError):
        make_estimator("arii", 2, gamma=[1.0, 1.0], initial=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        make_estimator("rbfnn", 1, m_centers=CENTERS, c_centers=np.zeros((2, 4)), width=20.0,
                       gamma_m=1.0, gamma_c=1.0)
    with pytest.raises(ValueError):
        make_estimator("rbfnn", 1, m_centers=CENTERS, c_centers=np.vstack([CENTERS] * 2),
                       width=0.0, gamma_m=1.0, gamma_c=1.0)


# ------------------------------------------------------------------ saturation
@pytest.mark.parametrize("kind", ["arii", "rbfnn"])
def test_command_never_exceeds_torque_max(kind):
    rng = np.random.default_rng(42)
    lim = limits_2dof()
    saturated_clean = 0
    ctl = make_controller(kind)
    for trial in range(400):
        if trial % 20 == 0:
            ctl = make_controller(kind)
        scale = 10.0 ** rng.uniform(0, 8)
        q = rng.uniform(lim.position_min, lim.position_max)
        qd = rng.uniform(-lim.velocity_max, lim.velocity_max)
        # q_d inside the range (a q_d,imp outside it is a fault, tested below); rates,
        # accelerations and the patient torque of any size
        r_s = ref(pos=rng.uniform(lim.position_min, lim.position_max),
                  vel=rng.normal(size=2) * scale, acc=rng.normal(size=2) * scale)
        step = ctl.update(q, qd, r_s, rng.normal(size=2) * scale, rng.normal(size=2) * 1e-3,
                          DT)
        assert np.all(np.isfinite(step.command))
        assert np.all(np.abs(step.command) <= TORQUE_MAX)
        if step.fault:
            np.testing.assert_array_equal(step.command, ZERO)
        elif step.saturated:
            saturated_clean += 1
            big = np.abs(step.command_unsaturated) > TORQUE_MAX
            np.testing.assert_allclose(np.abs(step.command[big]), TORQUE_MAX[big])
    assert saturated_clean > 100          # the clipping path was really exercised


# ------------------------------------------------------------------ software limits
@pytest.mark.parametrize("kind", ["arii", "rbfnn"])
@pytest.mark.parametrize("q_bad, joint", [((math.radians(96.0), 0.1), 1),
                                          ((math.radians(-6.0), 0.1), 1),
                                          ((0.5, math.radians(51.0)), 2),
                                          ((0.5, math.radians(-51.0)), 2)])
def test_leaving_range_latches_fault(kind, q_bad, joint):
    ctl = make_controller(kind)
    ok = ctl.update(IN_RANGE_Q, ZERO, ref(), ZERO, ZERO, DT)
    assert ok.fault == "" and np.any(ok.command != 0.0)
    step = ctl.update(np.array(q_bad), ZERO, ref(), ZERO, ZERO, DT)
    assert f"joint {joint}" in step.fault
    assert "range" in step.fault
    np.testing.assert_array_equal(step.command, ZERO)
    # latched: back inside the range the command stays zero and the message stays
    later = ctl.update(IN_RANGE_Q, ZERO, ref(), ZERO, ZERO, DT)
    assert later.fault == step.fault
    np.testing.assert_array_equal(later.command, ZERO)
    ctl.reset()
    after = ctl.update(IN_RANGE_Q, ZERO, ref(), ZERO, ZERO, DT)
    assert after.fault == "" and np.any(after.command != 0.0)


def test_tolerance_band_is_not_a_fault():
    ctl = make_controller()
    step = ctl.update(np.array([math.radians(94.0), math.radians(-49.0)]), ZERO, ref(), ZERO,
                      ZERO, DT)
    assert step.fault == ""


def test_fault_freezes_estimator_and_integral():
    ctl = make_controller("arii")
    ctl.update(IN_RANGE_Q, np.array([0.3, 0.0]), ref(), ZERO, ZERO, DT)
    p, integral = ctl.estimator.values(), ctl.integral.copy()
    ctl.update(np.array([2.0, 0.1]), np.array([0.3, 0.0]), ref(), ZERO, ZERO, DT)
    np.testing.assert_array_equal(ctl.estimator.values(), p)
    np.testing.assert_array_equal(ctl.integral, integral)


def test_velocity_limit_latches_fault():
    ctl = make_controller()
    step = ctl.update(IN_RANGE_Q, np.array([0.0, -6.0]), ref(), ZERO, ZERO, DT)
    assert "joint 2" in step.fault and "velocity" in step.fault
    np.testing.assert_array_equal(step.command, ZERO)


# ------------------------------------------------------------------ non-finite inputs
NAN2 = np.array([np.nan, 0.0])


@pytest.mark.parametrize("kind", ["arii", "rbfnn"])
@pytest.mark.parametrize("where", ["q", "qd", "tau_p", "tau_net", "ref_pos", "ref_acc",
                                   "tau_p_inf"])
def test_non_finite_input_gives_zero_and_fault(kind, where):
    ctl = make_controller(kind)
    ctl.update(IN_RANGE_Q, ZERO, ref(), ZERO, ZERO, DT)
    args = dict(q=IN_RANGE_Q.copy(), qd=ZERO.copy(), ref=ref(), tau_p=ZERO.copy(),
                tau_net=ZERO.copy())
    if where in ("q", "qd", "tau_p", "tau_net"):
        args[where] = NAN2.copy()
    elif where == "ref_pos":
        args["ref"] = ref(pos=(np.nan, 0.0))
    elif where == "ref_acc":
        args["ref"] = ref(acc=(0.0, np.nan))
    else:
        args["tau_p"] = np.array([0.0, np.inf])
    state_before = [a.copy() for a in _state(ctl.estimator)]
    step = ctl.update(args["q"], args["qd"], args["ref"], args["tau_p"], args["tau_net"], DT)
    np.testing.assert_array_equal(step.command, ZERO)
    assert step.fault != ""
    for a, b in zip(state_before, _state(ctl.estimator)):
        np.testing.assert_array_equal(a, b)          # NaN never reaches the estimates
    assert np.all(np.isfinite(ctl.integral))
    # the fault is latched, and reset() brings back a finite, non-zero command
    again = ctl.update(IN_RANGE_Q, ZERO, ref(), ZERO, ZERO, DT)
    np.testing.assert_array_equal(again.command, ZERO)
    ctl.reset()
    after = ctl.update(IN_RANGE_Q, ZERO, ref(), ZERO, ZERO, DT)
    assert after.fault == ""
    assert np.all(np.isfinite(after.command)) and np.any(after.command != 0.0)


@pytest.mark.parametrize("kind", ["arii", "rbfnn"])
def test_a_long_gap_is_not_one_long_euler_step_of_the_estimates(kind):
    """A step of dt = 0.3 s (a stalled realtime process) moves the estimates and the
    integral of r exactly as a max_step (0.01 s) step does; the impedance model still
    advances by the whole gap."""
    q, qd, r0 = np.array([0.6, 0.1]), np.array([0.2, -0.1]), ref((0.5, 0.0), (0.1, 0.0))
    long, short = make_controller(kind, ki=0.5), make_controller(kind, ki=0.5)
    assert long.max_step == 0.01
    long.update(q, qd, r0, ZERO, np.array([0.3, 0.0]), 0.3)
    short.update(q, qd, r0, ZERO, np.array([0.3, 0.0]), 0.01)
    assert np.array_equal(long.estimator.values(), short.estimator.values())
    assert np.array_equal(long.integral, short.integral)
    assert np.any(long.integral != 0.0)
    assert not np.allclose(long.impedance.position, short.impedance.position)
