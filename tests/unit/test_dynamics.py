"""Rigid-body models of telerehab_plant.dynamics against eq. (3.6)-(3.11) and (4.22).

The reference M and C below are written out again from the thesis' (3.7)-(3.10) with the
raw link parameters, so a slip in the class's pre-computed constants shows up here.
"""
import math

import numpy as np
import pytest

from telerehab_control.estimators import QubeRegressor, TwoLinkRegressor
from telerehab_plant.dynamics import (EXO_TABLE_4_1, PATIENT_TABLE_4_1, PlanarTwoLink,
                                      QubeModel, QubeParams, TwoLinkParams)
from telerehab_plant.integrators import rk4_step

BODIES = {"exo": EXO_TABLE_4_1, "patient": PATIENT_TABLE_4_1}


def thesis_m(p: TwoLinkParams, q):
    """(3.7)-(3.9) typed from the thesis."""
    c2 = math.cos(q[1])
    m11 = p.m1 * p.lc1**2 + p.i1 + p.m2 * (p.l1**2 + p.lc2**2 + 2 * p.l1 * p.lc2 * c2) + p.i2
    m22 = p.m2 * p.lc2**2 + p.i2
    m12 = p.m2 * p.l1 * p.lc2 * c2 + p.m2 * p.lc2**2 + p.i2
    return np.array([[m11, m12], [m12, m22]])


def thesis_c(p: TwoLinkParams, q, qd):
    """C of (3.6) with h of (3.10)."""
    h = p.m2 * p.l1 * p.lc2 * math.sin(q[1])
    return np.array([[-h * qd[1], -h * qd[0] - h * qd[1]], [h * qd[0], 0.0]])


@pytest.fixture(params=sorted(BODIES))
def body(request):
    return BODIES[request.param]


def random_states(seed, count=200, q_scale=math.pi, qd_scale=5.0):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-q_scale, q_scale, (count, 2)),
            rng.uniform(-qd_scale, qd_scale, (count, 2)))


def test_table_4_1_values_as_printed():
    e, p = EXO_TABLE_4_1, PATIENT_TABLE_4_1
    assert (e.l1, e.l2, e.lc1, e.lc2) == (0.270, 0.144, 0.206, 0.064)
    assert (e.m1, e.m2, e.i1, e.i2) == (1.883, 0.690, 0.011, 0.001)
    assert (p.l1, p.l2, p.lc1, p.lc2) == (0.270, 0.150, 0.092, 0.075)
    assert (p.m1, p.m2, p.i1, p.i2) == (0.903, 0.367, 0.005, 0.001)


def test_base_parameters_match_section_5_3_1(body):
    p = body
    a1, a2, a3 = body.base_parameters()
    assert a1 == pytest.approx(p.i1 + p.i2 + p.m1 * p.lc1**2 + p.m2 * (p.l1**2 + p.lc2**2))
    assert a2 == pytest.approx(p.m2 * p.l1 * p.lc2)
    assert a3 == pytest.approx(p.i2 + p.m2 * p.lc2**2)
    # (5.30) with the true parameters is M(q): M11 = a1 + 2 a2 cos q2, M22 = a3.
    arm = PlanarTwoLink(body)
    for q2 in (0.0, 0.7, math.pi / 2, 2.5):
        m = arm.mass_matrix(np.array([0.3, q2]))
        assert m[0, 0] == pytest.approx(a1 + 2 * a2 * math.cos(q2), rel=1e-12, abs=1e-15)
        assert m[0, 1] == pytest.approx(a3 + a2 * math.cos(q2), rel=1e-12, abs=1e-15)
        assert m[1, 1] == pytest.approx(a3, rel=1e-12)


def test_exo_base_parameter_numbers():
    # Hand-computed from Table 4.1 (exoskeleton column).
    np.testing.assert_allclose(EXO_TABLE_4_1.base_parameters(),
                               [0.145034228, 0.0119232, 0.003826240], rtol=1e-8)


def test_mass_matrix_matches_thesis_and_is_spd(body):
    arm = PlanarTwoLink(body)
    grid = np.linspace(-math.pi, math.pi, 37)
    for q1 in (-1.0, 0.0, 2.0):
        for q2 in grid:
            q = np.array([q1, q2])
            m = arm.mass_matrix(q)
            np.testing.assert_allclose(m, thesis_m(body, q), rtol=1e-12, atol=1e-15)
            np.testing.assert_array_equal(m, m.T)
            eig = np.linalg.eigvalsh(m)
            assert eig.min() > 0.0
            # M does not depend on q1 (horizontal arm, no gravity).
            np.testing.assert_allclose(m, arm.mass_matrix(np.array([0.0, q2])), rtol=1e-14)


def test_mass_matrix_positive_definite_random(body):
    arm = PlanarTwoLink(body)
    rng = np.random.default_rng(1)
    qs, _ = random_states(2, count=500, q_scale=10.0)
    for q in qs:
        x = rng.normal(size=2)
        assert x @ arm.mass_matrix(q) @ x > 0.0


def test_coriolis_matches_thesis(body):
    arm = PlanarTwoLink(body)
    for q, qd in zip(*random_states(3)):
        np.testing.assert_allclose(arm.coriolis_matrix(q, qd), thesis_c(body, q, qd),
                                   rtol=1e-12, atol=1e-15)


def test_mdot_minus_2c_is_skew_symmetric(body):
    arm = PlanarTwoLink(body)
    rng = np.random.default_rng(4)
    for q, qd in zip(*random_states(5)):
        n = arm.mass_matrix_rate(q, qd) - 2.0 * arm.coriolis_matrix(q, qd)
        np.testing.assert_allclose(n, -n.T, atol=1e-14)
        x = rng.normal(size=2)
        scale = np.abs(n).max() * (x @ x) + 1e-300
        assert abs(x @ n @ x) <= 1e-12 * scale
        # and along the motion itself (Property 2 as used in the proofs)
        assert abs(qd @ n @ qd) <= 1e-12 * (np.abs(n).max() * (qd @ qd) + 1e-300)


def test_mass_matrix_rate_is_time_derivative(body):
    arm = PlanarTwoLink(body)
    h = 1e-6
    for q, qd in zip(*random_states(6, count=100)):
        fd = (arm.mass_matrix(q + h * qd) - arm.mass_matrix(q - h * qd)) / (2 * h)
        np.testing.assert_allclose(arm.mass_matrix_rate(q, qd), fd, rtol=1e-6, atol=1e-9)


def test_acceleration_inverts_equation_of_motion(body):
    arm = PlanarTwoLink(body)
    rng = np.random.default_rng(7)
    for q, qd in zip(*random_states(8, count=100)):
        tau = rng.normal(scale=2.0, size=2)
        qdd = arm.acceleration(q, qd, tau)
        np.testing.assert_allclose(thesis_m(body, q) @ qdd + thesis_c(body, q, qd) @ qd, tau,
                                   rtol=1e-10, atol=1e-12)


def test_two_link_regressor_reproduces_model(body):
    """Y(q, q', a, b) p_a == M(q) a + C(q, q') b with M, C of (3.7)-(3.10)."""
    reg = TwoLinkRegressor()
    p = body.base_parameters()
    rng = np.random.default_rng(9)
    for q, qd in zip(*random_states(10, count=300)):
        a, b = rng.normal(scale=3.0, size=2), rng.normal(scale=3.0, size=2)
        y = reg(q, qd, a, b)
        assert y.shape == (2, 3)
        expected = thesis_m(body, q) @ a + thesis_c(body, q, qd) @ b
        np.testing.assert_allclose(y @ p, expected, rtol=1e-10, atol=1e-12)


def test_two_link_regressor_is_linear_in_parameters():
    """Y does not depend on p: Y (p1 + p2) == Y p1 + Y p2 with two unrelated arms."""
    reg = TwoLinkRegressor()
    arm_sum = TwoLinkParams(l1=0.3, l2=0.2, lc1=0.1, lc2=0.09, m1=1.0, m2=0.5, i1=0.01, i2=0.002)
    rng = np.random.default_rng(11)
    for q, qd in zip(*random_states(12, count=50)):
        a, b = rng.normal(size=2), rng.normal(size=2)
        expected = thesis_m(arm_sum, q) @ a + thesis_c(arm_sum, q, qd) @ b
        np.testing.assert_allclose(reg(q, qd, a, b) @ arm_sum.base_parameters(), expected,
                                   rtol=1e-10, atol=1e-12)


def test_qube_regressor_reproduces_model():
    params = QubeParams(c1=10.0, c2=0.5, c3_ccw=0.0, c3_cw=0.0)
    model = QubeModel(params)
    assert model.inertia == pytest.approx(0.05)
    assert model.damping == pytest.approx(0.1)
    reg = QubeRegressor()
    p = np.array([model.inertia, model.damping])
    rng = np.random.default_rng(13)
    for _ in range(100):
        q, qd, a, b = rng.normal(size=(4, 1))
        y = reg(q, qd, a, b)
        assert y.shape == (1, 2)
        assert (y @ p)[0] == pytest.approx(model.inertia * a[0] + model.damping * b[0], rel=1e-12)
        # Frictionless model: u = m q'' + c q' with q'' from acceleration().
        u = float(rng.normal())
        qdd = model.acceleration(float(qd[0]), u)
        assert (reg(q, qd, [qdd], qd) @ p)[0] == pytest.approx(u, rel=1e-12, abs=1e-14)


def test_qube_friction_direction_dependent():
    params = QubeParams(c1=10.0, c2=0.5, c3_ccw=0.13, c3_cw=0.15, coulomb_velocity=0.01)
    model = QubeModel(params)
    assert model.friction(0.0) == 0.0
    assert model.friction(1.0) == pytest.approx(0.13, rel=1e-9)
    assert model.friction(-1.0) == pytest.approx(-0.15, rel=1e-9)
    # model (4.22): u = (c2/c1) q'' + (1/c1) q' + c3 sgn(q')
    u, qd = 0.7, 0.4
    qdd = model.acceleration(qd, u)
    assert 0.05 * qdd + 0.1 * qd + 0.13 * math.tanh(qd / 0.01) == pytest.approx(u, rel=1e-12)


@pytest.mark.parametrize("qd0", [(1.0, -2.0), (3.0, 4.0), (-0.5, 6.0)])
def test_free_arm_conserves_kinetic_energy(body, qd0):
    """No torque: d/dt(1/2 q'^T M q') = 1/2 q'^T (M' - 2C) q' = 0; RK4 at 0.5 ms, 1 s."""
    arm = PlanarTwoLink(body)
    zero = np.zeros(2)

    def f(x, u):
        return np.concatenate([x[2:], arm.acceleration(x[:2], x[2:], u)])

    def energy(x):
        return 0.5 * x[2:] @ arm.mass_matrix(x[:2]) @ x[2:]

    x = np.array([0.2, -0.4, *qd0])
    e0 = energy(x)
    worst = 0.0
    for _ in range(2000):
        x = rk4_step(f, x, zero, 5e-4)
        worst = max(worst, abs(energy(x) - e0) / e0)
    assert worst < 1e-6
    # the wrist really moved through a range of cos(q2), i.e. the test exercised C
    assert abs(x[1] - (-0.4)) > 0.5


def test_energy_check_detects_a_wrong_coriolis_sign():
    """Sanity of the energy test: flipping h breaks conservation by far more than 1e-6."""
    arm = PlanarTwoLink(EXO_TABLE_4_1)

    def f(x, u):
        q, qd = x[:2], x[2:]
        wrong_c = -arm.coriolis_matrix(q, qd)
        return np.concatenate([qd, np.linalg.solve(arm.mass_matrix(q), u - wrong_c @ qd)])

    x = np.array([0.2, -0.4, 3.0, 4.0])
    e0 = 0.5 * x[2:] @ arm.mass_matrix(x[:2]) @ x[2:]
    for _ in range(2000):
        x = rk4_step(f, x, np.zeros(2), 5e-4)
    e1 = 0.5 * x[2:] @ arm.mass_matrix(x[:2]) @ x[2:]
    assert abs(e1 - e0) / e0 > 1e-3


def test_rk4_is_fourth_order():
    """x' = -x: global error at t=1 falls ~16x when dt halves."""
    def f(x, u):
        return -x + u

    errs = []
    for n in (10, 20):
        x = np.array([1.0])
        for _ in range(n):
            x = rk4_step(f, x, np.zeros(1), 1.0 / n)
        errs.append(abs(x[0] - math.exp(-1.0)))
    assert 14.0 < errs[0] / errs[1] < 18.0


def test_two_by_two_solve_pivots_like_lapack():
    """The plant's 2 x 2 elimination (partial pivoting) against numpy's LAPACK solve, on
    random systems of which half need the row swap (|c| > |a|)."""
    from telerehab_plant.dynamics import solve2
    rng = np.random.default_rng(11)
    swapped = 0
    for _ in range(400):
        m = rng.normal(size=(2, 2)) + np.diag(rng.uniform(0.1, 1.0, 2))
        rhs = rng.normal(size=2)
        if abs(np.linalg.det(m)) < 1e-3:
            continue
        swapped += abs(m[1, 0]) > abs(m[0, 0])
        x = solve2(m[0, 0], m[0, 1], m[1, 0], m[1, 1], rhs[0], rhs[1])
        np.testing.assert_allclose(x, np.linalg.solve(m, rhs), rtol=1e-9, atol=1e-12)
    assert swapped > 50
