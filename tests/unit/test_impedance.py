"""Impedance model (J s^2 + B s + K) q~ = -tau_net of section 5.2 (impedance.py).

Expected values come from the thesis or from closed forms computed here:
- Fig. 5.1 (section 5.2, the text after (5.7)): j = 0.013 kgm^2, b = 0.667 Nms,
  k = 2.67 Nm, "a damping ratio of zeta = 1.77", overdamped. b / (2 sqrt(j k)) of these
  printed, rounded values is 1.79, 1.1 % above the printed 1.77.
- Table 7.1 baseline impedance: J = 0.0133 kgm^2, B = 0.6665 Nms, K = 2.666 Nm; its B is
  (5.7) with zeta = 1.77 for that J and K (to 0.02 %).
- The poles of J s^2 + B s + K by the quadratic formula; the step response in closed form
  from its two real roots.
"""
import math

import numpy as np
import pytest

from telerehab_control.impedance import ImpedanceModel, damping_for_ratio

J, B, K = 0.013, 0.667, 2.67            # Fig. 5.1 (section 5.2)
ZETA_FIG_5_1 = 1.77                      # the damping ratio the thesis reports for them
J_7_1, B_7_1, K_7_1 = 0.0133, 0.6665, 2.666   # Table 7.1, baseline impedance model


def quadratic_roots(a, b, c):
    """(fast, slow) real roots of a s^2 + b s + c by the quadratic formula (b^2 > 4 a c)."""
    r = math.sqrt(b * b - 4.0 * a * c)
    return (-b - r) / (2.0 * a), (-b + r) / (2.0 * a)


def analytic_step(j, b, k, tau, t):
    """Solution of j x'' + b x' + k x = -tau, x(0) = x'(0) = 0, two real poles."""
    s1, s2 = np.roots([j, b, k])
    assert np.isreal(s1) and np.isreal(s2) and s1 != s2
    s1, s2 = float(np.real(s1)), float(np.real(s2))
    x_ss = -tau / k
    x = x_ss * (1.0 + (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s1 - s2))
    v = x_ss * s1 * s2 * (np.exp(s1 * t) - np.exp(s2 * t)) / (s1 - s2)
    return x, v


def test_fig_5_1_damping_ratio():
    """The Fig. 5.1 model has the thesis' zeta = 1.77 (to its rounding) and is overdamped."""
    zeta = ImpedanceModel([J], [B], [K]).damping_ratio[0]
    # (5.6)-(5.7): 2 zeta omega_n = b / j and omega_n^2 = k / j
    omega_n = math.sqrt(K / J)
    assert zeta == pytest.approx(B / J / (2.0 * omega_n), rel=1e-12)
    # the thesis prints 1.77 for the rounded j, b, k printed with it, which give 1.79
    assert zeta == pytest.approx(ZETA_FIG_5_1, rel=0.015)
    assert zeta > 1.0          # overdamped, as section 5.2 requires


def test_table_7_1_impedance_has_zeta_1_77():
    """Table 7.1's baseline impedance is (5.7) with the thesis' zeta = 1.77."""
    assert ImpedanceModel([J_7_1], [B_7_1], [K_7_1]).damping_ratio[0] == \
        pytest.approx(ZETA_FIG_5_1, rel=5e-4)
    assert damping_for_ratio(np.array([J_7_1]), np.array([K_7_1]), ZETA_FIG_5_1)[0] == \
        pytest.approx(B_7_1, rel=5e-4)


def test_poles_are_real_and_distinct():
    """J s^2 + B s + K of Fig. 5.1 has two distinct negative real poles; fastest_pole and
    the RK4 sub-step (half its inverse) follow from the faster one."""
    assert B * B - 4.0 * J * K > 0.0     # real and distinct (zeta > 1)
    fast, slow = quadratic_roots(J, B, K)
    assert fast < slow < 0.0
    model = ImpedanceModel([J], [B], [K])
    assert model.fastest_pole()[0] == pytest.approx(-fast, rel=1e-12)
    assert model.max_step == pytest.approx(0.5 / -fast, rel=1e-12)


def test_step_response_matches_analytic_solution():
    """1 Nm step, dt = 1 ms, 5 s: |q~_num - q~_exact| < 1e-6 rad at every sample."""
    model = ImpedanceModel([J], [B], [K])
    dt, n, tau = 1e-3, 5000, 1.0
    t = dt * np.arange(1, n + 1)
    x_exact, v_exact = analytic_step(J, B, K, tau, t)
    pos = np.empty(n)
    vel = np.empty(n)
    for i in range(n):
        model.step(np.array([tau]), dt)
        pos[i], vel[i] = model.position[0], model.velocity[0]
    assert np.max(np.abs(pos - x_exact)) < 1e-6
    assert np.max(np.abs(vel - v_exact)) < 1e-5
    # steady state -tau/K (note the minus sign of (5.5) as implemented)
    assert pos[-1] == pytest.approx(-tau / K, abs=1e-6)
    assert pos[-1] < 0.0
    # overdamped: monotone approach, never past the steady state
    assert np.all(np.diff(pos) <= 1e-15)
    assert pos.min() >= -tau / K - 1e-9


def test_step_returns_initial_acceleration_and_sign():
    model = ImpedanceModel([J], [B], [K])
    acc0 = model.step(np.array([1.0]), 1e-3)
    assert acc0[0] == pytest.approx(-1.0 / J)           # q~'' = (-tau - 0 - 0) / J
    assert model.acceleration(np.array([0.1]), np.array([0.2]), np.array([0.5]))[0] == \
        pytest.approx((-0.5 - B * 0.2 - K * 0.1) / J)


def test_two_joints_are_independent():
    model = ImpedanceModel([J, 0.02], [B, 0.9], [K, 4.0])
    dt = 1e-3
    for _ in range(3000):
        model.step(np.array([1.0, -0.5]), dt)
    x0, _ = analytic_step(J, B, K, 1.0, 3.0)
    x1, _ = analytic_step(0.02, 0.9, 4.0, -0.5, 3.0)
    np.testing.assert_allclose(model.position, [x0, x1], atol=1e-6)
    assert model.position[1] > 0.0


def test_zero_torque_keeps_model_at_rest_and_reset():
    model = ImpedanceModel([J], [B], [K])
    for _ in range(100):
        model.step(np.zeros(1), 1e-3)
    assert model.position[0] == 0.0 and model.velocity[0] == 0.0
    model.step(np.ones(1), 1e-3)
    assert model.position[0] != 0.0
    model.reset()
    assert model.position[0] == 0.0 and model.velocity[0] == 0.0


@pytest.mark.parametrize("zeta", [0.5, 1.0, 1.77, 3.0])
def test_damping_for_ratio_inverts_damping_ratio(zeta):
    j = np.array([0.013, 0.05])
    k = np.array([2.67, 10.0])
    b = damping_for_ratio(j, k, zeta)
    np.testing.assert_allclose(b, np.sqrt(4 * zeta**2 * j * k), rtol=1e-12)
    np.testing.assert_allclose(ImpedanceModel(j, b, k).damping_ratio, zeta, rtol=1e-12)


@pytest.mark.parametrize("j, b, k", [
    ([0.0], [B], [K]),
    ([-0.01], [B], [K]),
    ([J, 0.0], [B, B], [K, K]),
    ([J], [-0.1], [K]),
    ([J], [B], [-1.0]),
])
def test_bad_parameters_raise(j, b, k):
    with pytest.raises(ValueError):
        ImpedanceModel(j, b, k)
