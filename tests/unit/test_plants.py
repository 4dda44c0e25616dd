"""Master plants of telerehab_plant.plants: limits, saturation, rest, and the (4.1) sign."""
import math

import numpy as np
import pytest

from telerehab_plant.dynamics import EXO_TABLE_4_1, PATIENT_TABLE_4_1, QubeParams
from telerehab_plant.humans import KelvinVoigtPatient, PhmiCoupling
from telerehab_plant.plants import ExoMasterPlant, JointLimits, QubeMasterPlant
from telerehab_plant.sensor import SensorNoise

DT = 1e-3
NO_NOISE = SensorNoise(enabled=False)
REST = np.array([0.0, -math.pi / 4])


def exo_patient():
    return KelvinVoigtPatient(stiffness=np.array([0.848, 0.424]),
                              damping=np.array([0.2, 0.05]), rest=REST.copy())


def phmi():
    return PhmiCoupling(stiffness=np.array([800.0, 266.667]), damping=np.array([10.0, 2.5]),
                        sensor_position=np.array([0.2, 0.1]))


def exo_limits():
    return JointLimits(torque_max=np.array([10.0, 5.0]),
                       position_min=np.radians([-10.0, -60.0]),
                       position_max=np.radians([160.0, 60.0]))


def make_exo(noise=NO_NOISE, seed=0):
    return ExoMasterPlant(EXO_TABLE_4_1, PATIENT_TABLE_4_1, exo_patient(), phmi(), exo_limits(),
                          noise, seed=seed)


def make_qube(noise=NO_NOISE, seed=0, rest=0.0, position_max=2.8):
    patient = KelvinVoigtPatient(stiffness=np.array([0.848]), damping=np.array([0.2]),
                                 rest=np.array([rest]))
    limits = JointLimits(torque_max=np.array([1.5]), position_min=np.array([-0.5]),
                         position_max=np.array([position_max]))
    return QubeMasterPlant(QubeParams(), patient, limits, noise, seed=seed)


# ---------------------------------------------------------------- JointLimits
def test_saturate_clips_per_joint():
    lim = exo_limits()
    np.testing.assert_array_equal(lim.saturate(np.array([3.0, -2.0])), [3.0, -2.0])
    np.testing.assert_array_equal(lim.saturate(np.array([30.0, -20.0])), [10.0, -5.0])
    np.testing.assert_array_equal(lim.saturate(np.array([-1e300, 1e300])), [-10.0, 5.0])
    np.testing.assert_array_equal(lim.saturate(np.array([np.inf, -np.inf])), [10.0, -5.0])


def test_stop_torque_zero_inside_range():
    lim = exo_limits()
    for q1 in np.linspace(lim.position_min[0], lim.position_max[0], 11):
        for q2 in np.linspace(lim.position_min[1], lim.position_max[1], 11):
            np.testing.assert_array_equal(
                lim.stop_torque(np.array([q1, q2]), np.array([5.0, -5.0])), [0.0, 0.0])


def test_stop_torque_restores_outside_range():
    lim = exo_limits()
    over = lim.position_max + np.array([0.1, 0.05])
    tau = lim.stop_torque(over, np.zeros(2))
    np.testing.assert_allclose(tau, [-200.0 * 0.1, -200.0 * 0.05])
    under = lim.position_min - np.array([0.02, 0.3])
    tau = lim.stop_torque(under, np.zeros(2))
    np.testing.assert_allclose(tau, [200.0 * 0.02, 200.0 * 0.3])
    # damping only on the engaged joint, opposing the motion
    tau = lim.stop_torque(np.array([over[0], 0.0]), np.array([1.0, 1.0]))
    np.testing.assert_allclose(tau, [-200.0 * 0.1 - 2.0, 0.0])


# ---------------------------------------------------------------- saturation
BAD_COMMANDS = [1e9, -1e9, 1e300, -1e300, np.inf, -np.inf, np.nan]


@pytest.mark.parametrize("maker", [make_exo, make_qube], ids=["exo", "qube"])
def test_applied_torque_never_exceeds_limit(maker):
    plant = maker()
    tmax = plant.limits.torque_max
    rng = np.random.default_rng(0)
    for _ in range(200):
        cmd = rng.choice(BAD_COMMANDS + [0.3, -0.2], size=plant.n_joints)
        plant.step(cmd, DT)
        assert np.all(np.isfinite(plant.applied))
        assert np.all(np.abs(plant.applied) <= tmax)
        if np.any(np.isnan(cmd)):
            assert np.all(plant.applied[np.isnan(cmd)] == 0.0)
        m = plant.measure()
        assert np.all(np.abs(m.applied_torque) <= tmax)
    assert np.all(np.isfinite(plant.x))


@pytest.mark.parametrize("maker", [make_exo, make_qube], ids=["exo", "qube"])
def test_nan_command_applies_zero(maker):
    plant = maker()
    plant.step(np.full(plant.n_joints, np.nan), DT)
    np.testing.assert_array_equal(plant.applied, np.zeros(plant.n_joints))
    plant.step(np.full(plant.n_joints, np.inf), DT)
    np.testing.assert_array_equal(plant.applied, plant.limits.torque_max)
    plant.step(np.full(plant.n_joints, -np.inf), DT)
    np.testing.assert_array_equal(plant.applied, -plant.limits.torque_max)


def test_substeps_must_be_positive():
    with pytest.raises(ValueError):
        ExoMasterPlant(EXO_TABLE_4_1, PATIENT_TABLE_4_1, exo_patient(), phmi(), exo_limits(),
                       NO_NOISE, substeps=0)


# ---------------------------------------------------------------- rest
def test_exo_and_patient_stay_at_patient_rest():
    plant = make_exo()
    for _ in range(1000):
        plant.step(np.zeros(2), DT)
    m = plant.measure()
    np.testing.assert_allclose(m.position, REST, atol=1e-12)
    np.testing.assert_allclose(m.human_position, REST, atol=1e-12)
    np.testing.assert_allclose(m.velocity, 0.0, atol=1e-12)
    np.testing.assert_allclose(m.human_torque, 0.0, atol=1e-12)


def test_exo_returns_to_rest_after_a_push():
    plant = make_exo()
    for _ in range(500):
        plant.step(np.array([0.5, 0.1]), DT)
    assert abs(plant.measure().position[0] - REST[0]) > 0.05
    assert abs(plant.measure().position[1] - REST[1]) > 0.05
    for _ in range(3000):                       # 15 s at 5 ms (RK4 is ample here)
        plant.step(np.zeros(2), 5e-3)
    m = plant.measure()
    np.testing.assert_allclose(m.position, REST, atol=2e-3)
    np.testing.assert_allclose(m.human_position, REST, atol=2e-3)


def test_qube_stays_at_rest():
    plant = make_qube(rest=0.3)
    for _ in range(2000):
        plant.step(np.zeros(1), DT)
    m = plant.measure()
    assert m.position[0] == pytest.approx(0.3, abs=1e-12)
    assert m.human_torque[0] == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------- sign of (4.1)
def test_exo_push_leads_patient_and_patient_resists():
    plant = make_exo()
    for _ in range(300):
        plant.step(np.array([0.5, 0.0]), DT)
    m = plant.measure()
    assert m.position[0] > REST[0] + 0.05                 # the exoskeleton moved
    assert m.position[0] > m.human_position[0]            # ... ahead of the patient arm
    assert m.human_position[0] > REST[0]                  # and dragged the arm along
    assert m.human_torque[0] > 0.0                        # tau_p resists positive motion
    np.testing.assert_array_equal(m.human_torque, m.human_torque_true)   # noise disabled


def test_exo_cuff_forces_act_on_both_bodies():
    """Joint torque on the exo equals the projection of the cuff forces (4.16)-(4.18)."""
    plant = make_exo()
    for _ in range(200):
        plant.step(np.array([0.4, -0.2]), DT)
    x = np.asarray(plant.x)
    qe, qde, qp, qdp = x[0:2], x[2:4], x[4:6], x[6:8]
    ls, k, d = np.array([0.2, 0.1]), np.array([800.0, 266.667]), np.array([10.0, 2.5])
    f = k * ls * (qe - qp) + d * ls * (qde - qdp)
    l1 = EXO_TABLE_4_1.l1
    expected = np.array([ls[0] * f[0] + (l1 * math.cos(qe[1]) + ls[1]) * f[1], ls[1] * f[1]])
    np.testing.assert_allclose(plant.measure().human_torque_true, expected, rtol=1e-12)


def test_qube_push_and_patient_torque():
    plant = make_qube()
    for _ in range(500):
        plant.step(np.array([0.5]), DT)
    m = plant.measure()
    assert m.position[0] > 0.05
    expected = 0.848 * m.position[0] + 0.2 * m.velocity[0]       # (4.3)
    assert m.human_torque_true[0] == pytest.approx(expected, rel=1e-12)
    assert m.human_torque[0] > 0.0


def test_qube_steady_state_under_constant_command():
    # u = K_p (q - q_o) + friction at rest (tanh -> 0 as q' -> 0): q_ss = 0.5 / 0.848
    plant = make_qube()
    for _ in range(5000):
        plant.step(np.array([0.5]), DT)
    assert plant.measure().position[0] == pytest.approx(0.5 / 0.848, abs=2e-3)


def test_qube_end_stop_holds_against_full_torque():
    plant = make_qube(position_max=1.0)
    for _ in range(3000):
        plant.step(np.array([1e6]), DT)
    q = plant.measure().position[0]
    # equilibrium 1.5 = 0.848 q + 200 (q - 1): just past the stop
    assert q == pytest.approx(201.5 / 200.848, abs=1e-4)
    assert q > 1.0


def test_noise_is_applied_to_measured_torque_only():
    plant = make_exo(noise=SensorNoise(), seed=3)
    plant.step(np.array([0.5, 0.0]), DT)
    m = plant.measure()
    assert not np.allclose(m.human_torque, m.human_torque_true)
    twin = make_exo(noise=SensorNoise(), seed=3)
    twin.step(np.array([0.5, 0.0]), DT)
    np.testing.assert_array_equal(twin.measure().human_torque, m.human_torque)
