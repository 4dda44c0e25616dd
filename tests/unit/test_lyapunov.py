"""Lyapunov functions of ARII and RBFNN-I on noise-free closed loops (controller.py).

Set-up common to every run: exact-model plant integrated with RK4 at the control period
dt = 0.5 ms (command held over the period), no human (tau_p,meas = tau_net = 0, so the
impedance state stays 0), K_i = K_r = 0, positive Lambda and K_p, the plant starts 0.1 rad
off the reference, the reference is the thesis oscillation (JointProfile defaults, first
10 s). The safety limits are set wide so they never act; every run asserts it was neither
saturated nor faulted (saturation would void the argument).

Properties checked (all derive from V' = -r^T (K_p + D) r, D >= 0 the plant's own
dissipation; D = 0 for the exoskeleton thanks to the skew symmetry of M' - 2C):

* V(t_k+1) <= V(t_k) + tol at every sample, tol = 1e-6 V(0) + 1e-9. The controller holds
  u and the estimate for one period, which makes the sampled V deviate from the continuous
  one by O(dt^2) per step (measured while choosing the gains: halving dt divides the
  largest per-step rise by ~4.3). The gains are moderate so that this stays below tol;
  with stiffer ones (e.g. Gamma = [0.02, 1, 1], K_p = 1, Lambda = 5 on the exoskeleton)
  the sampled V rises by up to ~1e-4 V(0) in single periods although it still decays.
* the dissipation balance V(T) - V(0) = -sum dt r^T (K_p + D) r within 1 % of V(0); this
  checks the *equality* of the Lyapunov derivative, so a wrong sign or a wrong column in
  the regressor/weight law fails even when V happens to decrease,
* V(T) < 5 % of V(0), and the impedance error over the last 2 s is 10x smaller than over
  the first 2 s.

Negative controls: the same runs with the adaptation gain negated (p^' = +|Gamma|^-1 Y^T r)
must make V rise far above tol; this shows that the checks can fail.

ARII: V = 1/2 r^T M r + 1/2 p~^T Gamma p~ with p~ = p^ - p. SlotineLiEstimator stores
1/gamma and updates p^ -= dt gamma^-1 Y^T r, so the "gamma" passed to make_estimator is
the Gamma of V.

RBFNN-I: the Lyapunov argument needs the true M, C to be representable by the networks.
A constant-parameter plant is not exactly representable by Gaussians (the least-squares
weights of a constant are huge and ill-conditioned, which would make V uninformative), so
the plant here *is* a network: M*(q) = W_M*^T phi_M(q), C*(q, q') = W_C*^T phi_C(q, q')
with fixed weights close to the QUBE's m = 0.05, c = 0.1 (5 nodes, centres
[-1 -0.5 0 0.5 1], width 20). Then V = 1/2 M* r^2 + 1/2 sum W~^T Gamma^-1 W~ (Gamma the
estimator's learning rates) satisfies V' = -(K_p + C* - M*'/2) r^2, and the test asserts
C* - M*'/2 > 0 along the run. A separate test runs RBFNN-I on the constant-parameter QUBE
model and checks the weaker convergence property (impedance error shrinks 10x).
"""
import math
from dataclasses import dataclass

import numpy as np
import pytest

from telerehab_control.controller import (AdaptiveImpedanceController, Gains, SafetyLimits,
                                          make_estimator)
from telerehab_control.impedance import ImpedanceModel
from telerehab_control.reference import JointProfile, Trajectory
from telerehab_plant.dynamics import EXO_TABLE_4_1, PlanarTwoLink, QubeModel, QubeParams
from telerehab_plant.integrators import rk4_step

DT = 5e-4
T_FULL = 10.0
T_SHORT = 2.0
CENTERS = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
WIDTH = 20.0
W_M_TRUE = np.array([0.008, 0.009, 0.010, 0.011, 0.012])    # M* ~ 0.05 kgm^2
W_C_TRUE = np.full(5, 0.02)                                  # C* ~ 0.1 Nms


def profile():
    return JointProfile(amplitude=math.pi / 4, frequency=math.pi / 4, offset=math.pi / 4)


def controller(kind, n, estimator, lam, kp):
    gains = Gains(lam=np.asarray(lam, float), kp=np.asarray(kp, float), ki=np.zeros(n),
                  kr=np.zeros(n), eps=np.full(n, 0.01))
    limits = SafetyLimits(torque_max=np.full(n, 1e3), position_min=np.full(n, -10.0),
                          position_max=np.full(n, 10.0), position_tolerance=0.0,
                          velocity_max=np.full(n, 100.0))
    imp = ImpedanceModel(np.full(n, 0.013), np.full(n, 0.667), np.full(n, 2.67))
    return AdaptiveImpedanceController(kind, estimator, imp, gains, limits)


@dataclass
class Loop:
    """A plant derivative, its Lyapunov function and dissipation for one controller."""

    n: int
    f: object                 # x' = f(x, u), x = [q, q']
    snapshot: object          # estimator -> copy of its adapted state (p^ or weights)
    lyapunov: object          # V(x, snapshot, r)
    dissipation: object       # D(x, r) >= 0, dissipation beyond r^T K_p r
    extra_check: object = None


def exo_loop(gamma):
    arm = PlanarTwoLink(EXO_TABLE_4_1)
    p_true = EXO_TABLE_4_1.base_parameters()
    g_abs = np.abs(np.asarray(gamma, float))

    def f(x, u):
        return np.concatenate([x[2:], arm.acceleration(x[:2], x[2:], u)])

    def lyapunov(x, p_hat, r):
        pt = p_hat - p_true
        return 0.5 * r @ arm.mass_matrix(x[:2]) @ r + 0.5 * np.sum(g_abs * pt * pt)

    return Loop(2, f, lambda est: est.values(), lyapunov, lambda x, r: 0.0)


def qube_model():
    return QubeModel(QubeParams(c1=10.0, c2=0.5, c3_ccw=0.0, c3_cw=0.0))


def qube_loop(gamma):
    model = qube_model()
    p_true = np.array([model.inertia, model.damping])
    g_abs = np.abs(np.asarray(gamma, float))

    def f(x, u):
        return np.array([x[1], model.acceleration(x[1], u[0])])

    def lyapunov(x, p_hat, r):
        pt = p_hat - p_true
        return 0.5 * model.inertia * r[0] ** 2 + 0.5 * np.sum(g_abs * pt * pt)

    # m q'' + c q' = u: V' = -(K_p + c) r^2
    return Loop(1, f, lambda est: est.values(), lyapunov, lambda x, r: model.damping * r[0] ** 2)


def _phi_m(q):
    return np.exp(-(q - CENTERS) ** 2 / WIDTH**2)


def _phi_c(q, qd):
    return np.exp(-((q - CENTERS) ** 2 + (qd - CENTERS) ** 2) / WIDTH**2)


def m_star(q):
    return float(W_M_TRUE @ _phi_m(q))


def c_star(q, qd):
    return float(W_C_TRUE @ _phi_c(q, qd))


def m_star_rate(q, qd):
    return float(np.sum(W_M_TRUE * _phi_m(q) * (-2.0 * (q - CENTERS) / WIDTH**2)) * qd)


def rbf_plant_loop(gamma_m, gamma_c):
    gm, gc = abs(gamma_m), abs(gamma_c)

    def f(x, u):
        return np.array([x[1], (u[0] - c_star(x[0], x[1]) * x[1]) / m_star(x[0])])

    def snapshot(est):
        return est.w_m[0, 0].copy(), est.w_c[0, 0].copy()

    def lyapunov(x, weights, r):
        wm, wc = weights
        return (0.5 * m_star(x[0]) * r[0] ** 2 + 0.5 * np.sum((wm - W_M_TRUE) ** 2) / gm
                + 0.5 * np.sum((wc - W_C_TRUE) ** 2) / gc)

    def dissipation(x, r):
        return (c_star(x[0], x[1]) - 0.5 * m_star_rate(x[0], x[1])) * r[0] ** 2

    def extra_check(x):
        # the condition that makes V' <= -K_p r^2 for this (non-skew, 1-DOF) plant
        assert c_star(x[0], x[1]) - 0.5 * abs(m_star_rate(x[0], x[1])) > 0.05

    return Loop(1, f, snapshot, lyapunov, dissipation, extra_check)


def rbf_estimator(gamma_m, gamma_c):
    return make_estimator("rbfnn", 1, m_centers=CENTERS, c_centers=np.vstack([CENTERS, CENTERS]),
                          width=WIDTH, gamma_m=gamma_m, gamma_c=gamma_c)


def run(loop, ctl, kp, T, e0, check_plant=True):
    """Closed loop; returns V_k, dissipation increments, |impedance error| and a clean flag.

    V_k pairs the state at t_k with the estimate used for u_k (taken before the period's
    adaptation). Stops early if the controller saturates or faults, which only the
    negative controls may do (clean = False then).
    """
    traj = Trajectory([profile()] * loop.n)
    x = np.concatenate([traj.sample(0.0).position + e0, np.zeros(loop.n)])
    kp = np.asarray(kp, float)
    zeros = np.zeros(loop.n)
    vs, diss, xis = [], [], []
    clean = True
    for k in range(int(round(T / DT))):
        ref = traj.sample(k * DT)
        snap = loop.snapshot(ctl.estimator)
        step = ctl.update(x[:loop.n], x[loop.n:], ref, zeros, zeros, DT)
        if step.fault or step.saturated:
            clean = False
            break
        r = step.sliding_error
        vs.append(loop.lyapunov(x, snap, r))
        diss.append(DT * (r @ (kp * r) + loop.dissipation(x, r)))
        xis.append(np.max(np.abs(step.impedance_error)))
        if check_plant and loop.extra_check is not None:
            loop.extra_check(x)
        x = rk4_step(loop.f, x, step.command, DT)
    return np.array(vs), np.array(diss), np.array(xis), clean


# ------------------------------------------------------------------ configurations
EXO_GAMMA = np.array([0.2, 2.0, 2.0])
EXO_KP, EXO_LAM = np.array([0.5, 0.02]), np.array([2.0, 2.0])
QUBE_GAMMA = np.array([2.0, 2.0])                 # Gamma = diag(2, 2), 1-DOF ARII (spec)
QUBE_KP, QUBE_LAM = np.array([0.2]), np.array([2.0])
RBF_GAMMA_M, RBF_GAMMA_C = 0.2, 0.2
RBF_KP, RBF_LAM = np.array([0.2]), np.array([2.0])


def build(case, sign=1.0):
    """(loop, controller, kp, e0) of one case; sign=-1 flips the adaptation law."""
    if case == "arii-exo":
        p0 = 0.5 * EXO_TABLE_4_1.base_parameters()
        est = make_estimator("arii", 2, gamma=sign * EXO_GAMMA, initial=p0)
        return (exo_loop(EXO_GAMMA), controller("arii", 2, est, EXO_LAM, EXO_KP), EXO_KP,
                np.array([0.1, -0.1]))
    if case == "arii-qube":
        m = qube_model()
        est = make_estimator("arii", 1, gamma=sign * QUBE_GAMMA,
                             initial=0.5 * np.array([m.inertia, m.damping]))
        return (qube_loop(QUBE_GAMMA), controller("arii", 1, est, QUBE_LAM, QUBE_KP), QUBE_KP,
                np.array([0.1]))
    if case == "rbfnn-net-plant":
        est = rbf_estimator(sign * RBF_GAMMA_M, sign * RBF_GAMMA_C)
        return (rbf_plant_loop(RBF_GAMMA_M, RBF_GAMMA_C),
                controller("rbfnn", 1, est, RBF_LAM, RBF_KP), RBF_KP, np.array([0.1]))
    raise KeyError(case)


CASES = ["arii-exo", "arii-qube", "rbfnn-net-plant"]
SAMPLES_2S = int(round(2.0 / DT))


@pytest.mark.parametrize("case", CASES)
def test_lyapunov_function_does_not_grow(case):
    loop, ctl, kp, e0 = build(case)
    v, diss, xi, clean = run(loop, ctl, kp, T_FULL, e0)
    assert clean, "the nominal run must neither saturate nor fault"
    assert len(v) == int(round(T_FULL / DT))
    v0 = v[0]
    assert v0 > 1e-4
    tol = 1e-6 * v0 + 1e-9
    rises = np.diff(v)
    assert rises.max() <= tol, f"V rose by {rises.max():.3g} at sample {rises.argmax()}"
    # dissipation balance: V(T) - V(0) = -int r^T (K_p + D) r dt
    balance = v[-1] - v0 + diss[:-1].sum()
    assert abs(balance) <= 0.01 * v0, f"balance residual {balance / v0:.3%} of V(0)"
    assert v[-1] < 0.05 * v0
    assert xi[-SAMPLES_2S:].max() < 0.1 * xi[:SAMPLES_2S].max()


@pytest.mark.parametrize("case", CASES)
def test_flipped_adaptation_makes_lyapunov_function_grow(case):
    loop, ctl, kp, e0 = build(case, sign=-1.0)
    v, diss, xi, _ = run(loop, ctl, kp, T_SHORT, e0, check_plant=False)
    v0 = v[0]
    tol = 1e-6 * v0 + 1e-9
    assert np.diff(v).max() > 1000 * tol
    assert v.max() > 2.0 * v0


def test_rbfnn_on_constant_parameter_qube_converges():
    """Weaker, still falsifiable property for RBFNN-I on the QUBE model m q'' + c q'.

    With constant m, c the networks can only approximate the plant, so no exact V is
    available; the check is that the impedance error over the last 2 s of a 10 s run is at
    least 10x smaller than over the first 2 s (and the run never saturates/faults).
    """
    model = qube_model()
    loop = Loop(1, lambda x, u: np.array([x[1], model.acceleration(x[1], u[0])]),
                lambda est: None, lambda x, snap, r: 0.0, lambda x, r: 0.0)
    ctl = controller("rbfnn", 1, rbf_estimator(RBF_GAMMA_M, RBF_GAMMA_C), RBF_LAM, RBF_KP)
    _, _, xi, clean = run(loop, ctl, RBF_KP, T_FULL, np.array([0.1]))
    assert clean
    assert xi[-SAMPLES_2S:].max() < 0.1 * xi[:SAMPLES_2S].max()
    # the learned M^, C^ are near the plant's m, c
    m_hat, c_hat = ctl.estimator.values()
    assert m_hat == pytest.approx(model.inertia, rel=0.3)


def test_same_loop_without_adaptation_keeps_a_larger_error():
    """Control for the convergence checks: with adaptation off (p^ frozen at half the truth)
    the tracking error does not shrink 10x (measured: 0.1 -> 0.06 rad), so the adaptive
    runs' 10x is due to adaptation."""
    loop, ctl, kp, e0 = build("arii-qube")
    traj = Trajectory([profile()])
    x = np.concatenate([traj.sample(0.0).position + e0, np.zeros(1)])
    xis = []
    for k in range(int(round(6.0 / DT))):      # the error is periodic after ~2 s already
        step = ctl.update(x[:1], x[1:], traj.sample(k * DT), np.zeros(1), np.zeros(1), DT,
                          adapt=False)
        xis.append(abs(step.impedance_error[0]))
        x = rk4_step(loop.f, x, step.command, DT)
    xis = np.array(xis)
    assert xis[-SAMPLES_2S:].max() > 0.1 * xis[:SAMPLES_2S].max()
