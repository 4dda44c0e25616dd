"""Human torque synthesis (5.52-5.54)."""
from __future__ import annotations

import numpy as np
import pytest

from telerehab_control.synthesis import SynthesisConfig, TorqueSynthesis


def _run(cfg, tau_p, tau_refl, dt):
    law = TorqueSynthesis(cfg, np.shape(tau_p[0])[0])
    return np.array([law.update(p, r, dt) for p, r in zip(tau_p, tau_refl)]), law


def test_direct_and_scaled():
    d = TorqueSynthesis(SynthesisConfig(strategy="direct"), 2)
    assert np.allclose(d.update([1.0, 0.5], [-0.4, -0.1], 0.001), [0.6, 0.4])      # (5.52)
    s = TorqueSynthesis(SynthesisConfig(strategy="scaled", alpha=3.0), 2)
    assert np.allclose(s.update([1.0, 0.5], [-0.2, -0.1], 0.001), [0.4, 0.2])      # (5.53)


def test_limits_hold_for_any_input():
    for strategy in ("direct", "scaled", "htr"):
        law = TorqueSynthesis(SynthesisConfig(strategy=strategy, refl_max=1.0, net_max=1.5), 1)
        for p, r in [(1e6, -1e6), (-50.0, 80.0), (0.3, 1e9)]:
            out = law.update([p], [r], 0.001)
            assert abs(out[0]) <= 1.5


def test_htr_switching_region_is_the_patient_only():
    law = TorqueSynthesis(SynthesisConfig(strategy="htr", psi=0.01), 1)
    for r in np.linspace(0.0, -0.9, 50):          # therapist builds up, below |tau_p| = 1
        assert law.update([1.0], [r], 0.001)[0] == 1.0
    assert not law.linear[0]


def test_htr_linear_region_drives_telepresence_to_zero():
    """Once |tau_refl| >= |tau_p|, tau_net integrates psi (tau_refl + tau_p): with the
    therapist pushing a little harder than the patient, tau_net goes toward assistance."""
    law = TorqueSynthesis(SynthesisConfig(strategy="htr", psi=0.01, psi_period=0.001), 1)
    out = [law.update([1.0], [-1.2], 0.001)[0] for _ in range(500)]
    assert law.linear[0]
    # first step starts from tau_p: 1.0 + (0.01/0.001)*0.001*(-0.2)
    assert out[0] == pytest.approx(1.0 - 0.002)
    assert np.allclose(np.diff(out), -0.002)
    # with the inputs held (open loop) the integrator runs into the tau_net limit, no further
    for _ in range(2000):
        last = law.update([1.0], [-1.2], 0.001)[0]
    assert last == -2.0


def test_htr_is_independent_of_the_period():
    cfg = SynthesisConfig(strategy="htr", psi=0.01, psi_period=0.001)
    t_end = 1.0
    results = []
    for dt in (0.001, 0.0005, 0.002):
        law = TorqueSynthesis(cfg, 1)
        for _ in range(int(round(t_end / dt))):
            law.update([1.0], [-1.1], dt)
        results.append(law.tau_net[0])
    assert max(results) - min(results) < 1e-9


def test_hysteresis_prevents_chatter_at_the_boundary():
    """The literal law (hysteresis 0) switches back whenever |tau_refl| dips below |tau_p|;
    a therapist torque hovering around the patient's makes it chatter."""
    rng = np.random.default_rng(0)
    refl = -1.0 + 0.01 * rng.standard_normal(5000)

    def switches(h):
        law = TorqueSynthesis(SynthesisConfig(strategy="htr", psi=0.0, hysteresis=h), 1)
        modes = []
        for r in refl:
            law.update([1.0], [r], 0.001)
            modes.append(bool(law.linear[0]))
        return int(np.count_nonzero(np.diff(modes)))

    assert switches(0.0) > 1000
    assert switches(0.05) <= 1


def test_bad_config():
    with pytest.raises(ValueError, match="unknown strategy"):
        SynthesisConfig(strategy="sum")
    with pytest.raises(ValueError):
        SynthesisConfig(psi=-1.0)


def test_passthrough_adds_the_fast_part_of_tau_p_in_the_linear_region():
    """passthrough_hz 0 is the literal law; with it, a step of tau_p inside the linear
    region shows up in tau_net at once and fades with the corner's time constant, while
    entering the linear region stays bumpless (tau_net = tau_p at entry)."""
    dt, fc = 0.001, 2.0
    literal = TorqueSynthesis(SynthesisConfig(strategy="htr", psi=0.0), 1)
    passing = TorqueSynthesis(SynthesisConfig(strategy="htr", psi=0.0, passthrough_hz=fc), 1)
    entry = [law.update([1.0], [-1.0], dt)[0] for law in (literal, passing)]
    assert entry == [1.0, 1.0]                          # bumpless entry, both
    for _ in range(10):
        a, b = literal.update([1.0], [-1.0], dt)[0], passing.update([1.0], [-1.0], dt)[0]
        assert a == b == 1.0                            # constant tau_p: nothing passes
    step = [passing.update([1.1], [-1.2], dt)[0] for _ in range(1000)]
    assert literal.update([1.1], [-1.2], dt)[0] == 1.0  # psi = 0: the literal law holds
    decay = np.exp(-2 * np.pi * fc * dt)
    assert step[0] == pytest.approx(1.0 + 0.1 * decay)
    tau = 1.0 / (2 * np.pi * fc)
    assert step[int(round(tau / dt)) - 1] - 1.0 == pytest.approx(0.1 * np.exp(-1.0), rel=0.01)
    assert step[-1] == pytest.approx(1.0, abs=1e-4)
