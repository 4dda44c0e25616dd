"""Master-side plants: exoskeleton (or QUBE) + patient + force sensing. No ROS imports.

A plant is stepped with a motor command held over one control period (zero-order hold)
and integrated with fixed RK4 sub-steps. It returns what its sensors measure: encoder
angles/rates and the noisy, quantized patient torque of section 4.4.1.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .dynamics import PlanarTwoLink, QubeModel, TwoLinkParams, QubeParams
from .humans import KelvinVoigtPatient, PhmiCoupling
from .integrators import rk4_step
from .sensor import NoisySensor, SensorNoise

__all__ = ["JointLimits", "Measurement", "QubeMasterPlant", "ExoMasterPlant", "SlavePlant"]


@dataclass(frozen=True)
class JointLimits:
    """Motor torque saturation and mechanical hard stops (section 4.4.2).

    The hard stops are stiff spring-dampers beyond [position_min, position_max]; they are
    the exoskeleton's mechanical end stops, wider than the controller's software range.
    """

    torque_max: np.ndarray
    position_min: np.ndarray
    position_max: np.ndarray
    stop_stiffness: float = 200.0
    stop_damping: float = 2.0
    position_tolerance: float = 0.2        # beyond a hard stop by this much: a fault [rad]
    human_torque_max: np.ndarray | None = None   # limit of an external (therapist) torque

    def saturate(self, u: np.ndarray) -> np.ndarray:
        """Clip the motor command to +-torque_max (np.clip's result, without its wrapper:
        this runs every sample)."""
        return np.minimum(np.maximum(u, -self.torque_max), self.torque_max)

    def range_fault(self, q: np.ndarray) -> str:
        """One line when a joint is past a hard stop by more than position_tolerance (the
        stops can no longer hold it: something drives it harder than any limit allows)."""
        tol = self.position_tolerance
        for i, (x, (low, high)) in enumerate(zip(np.asarray(q, dtype=float).tolist(), self._range)):
            if not (low - tol <= x <= high + tol):
                return (f"joint {i + 1} at {np.degrees(x):.1f} deg is beyond its hard stops "
                        f"[{np.degrees(low):.1f}, {np.degrees(high):.1f}] deg by more than "
                        f"{np.degrees(tol):.1f} deg")
        return ""

    @cached_property
    def _range(self) -> tuple[tuple[float, float], ...]:
        return tuple(zip(np.asarray(self.position_min, dtype=float).tolist(),
                         np.asarray(self.position_max, dtype=float).tolist()))

    def stop_torque(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Reaction torque of the end stops (zero inside the range), arrays in and out."""
        return np.array(self.stop_torques(np.asarray(q, dtype=float).tolist(),
                                          np.asarray(qd, dtype=float).tolist()))

    def stop_torques(self, q: list[float], qd: list[float]) -> list[float]:
        """Reaction torque of the end stops per joint, on plain floats: a spring-damper
        -k (q - limit) - d q' while a joint is past a limit, zero inside the range."""
        out = []
        for x, v, (low, high) in zip(q, qd, self._range):
            if low <= x <= high:
                out.append(0.0)
            else:
                past = x - high if x > high else x - low
                out.append(-self.stop_stiffness * past - self.stop_damping * v)
        return out


@dataclass
class Measurement:
    """What one plant sample reports (SI units)."""

    position: np.ndarray
    velocity: np.ndarray
    applied_torque: np.ndarray      # saturated motor torque actually applied
    human_torque_true: np.ndarray   # tau_p before the sensor
    human_torque: np.ndarray        # tau_p,meas: noisy, quantized sensor reading
    human_position: np.ndarray = field(default_factory=lambda: np.zeros(0))


class _Plant:
    """Shared stepping logic; subclasses define the state derivative and the sensors."""

    n_joints: int
    joint_names: tuple[str, ...]

    def __init__(self, limits: JointLimits, noise: SensorNoise, seed: int, substeps: int):
        if substeps < 1:
            raise ValueError("substeps must be >= 1")
        self.limits = limits
        self.substeps = substeps
        self.sensor = NoisySensor(noise, np.random.default_rng(seed))
        self.applied = np.zeros(self.n_joints)
        self.x = self.initial_state()

    def initial_state(self) -> np.ndarray:
        raise NotImplementedError

    def derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def step(self, command: np.ndarray, dt: float) -> None:
        """Hold the saturated command for dt and integrate the plant."""
        u = self.limits.saturate(np.asarray(command, dtype=float))
        if not np.isfinite(u).all():
            u = np.zeros(self.n_joints)
        self.applied = u
        h = dt / self.substeps
        for _ in range(self.substeps):
            self.x = rk4_step(self.derivative, self.x, u, h)

    def measure(self) -> Measurement:
        raise NotImplementedError

    def measure_position(self) -> np.ndarray:
        """Joint positions of the driven body (the first n_joints states), without a
        sensor reading (no noise drawn: the run's random sequence is unchanged)."""
        return self.x[:self.n_joints].copy()


class QubeMasterPlant(_Plant):
    """QUBE (4.22) driving a virtual Kelvin-Voigt patient (4.3) rigidly attached to it.

    On the QUBE testbed the patient is emulated: tau_p = K_p (q - q_o) + D_p q' acts on
    the disk, and the controller receives it through the sensor noise model.
    """

    n_joints = 1
    joint_names = ("joint1",)

    def __init__(self, qube: QubeParams, patient: KelvinVoigtPatient, limits: JointLimits,
                 noise: SensorNoise, seed: int = 0, substeps: int = 1):
        self.model = QubeModel(qube)
        self.patient = patient
        super().__init__(limits, noise, seed, substeps)

    def initial_state(self) -> np.ndarray:
        return np.array([self.patient.rest[0], 0.0])

    def derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        q, qd = x.tolist()
        (tau_p,) = self.patient.torques([q], [qd])
        (stop,) = self.limits.stop_torques([q], [qd])
        torque = float(u[0]) - tau_p + stop                          # (4.1)
        return np.array([qd, self.model.acceleration(qd, torque)])

    def measure(self) -> Measurement:
        q, qd = self.x[0:1].copy(), self.x[1:2].copy()
        tau_p = self.patient.torque(q, qd)
        return Measurement(q, qd, self.applied.copy(), tau_p, self.sensor.measure(tau_p), q.copy())


class ExoMasterPlant(_Plant):
    """2-DOF exoskeleton (3.6, 4.1) and patient arm (4.3) as two bodies joined by the pHMI.

    State: exoskeleton q_e, q_e', patient q_p, q_p'. The cuff forces (4.4)-(4.7) act on
    both bodies with opposite signs (Newton's third law); each body maps them to joint
    torques with its own Jacobian (4.16)-(4.18). The force sensors measure the cuff
    forces; tau_p,meas is computed from the noisy readings with the exoskeleton Jacobian.
    """

    n_joints = 2
    joint_names = ("elbow", "wrist")

    def __init__(self, exo: TwoLinkParams, arm: TwoLinkParams, patient: KelvinVoigtPatient,
                 phmi: PhmiCoupling, limits: JointLimits, noise: SensorNoise,
                 seed: int = 0, substeps: int = 1, viscous_friction: np.ndarray | None = None):
        self.exo = PlanarTwoLink(exo)
        self.arm = PlanarTwoLink(arm)
        self.patient = patient
        self.phmi = phmi
        self.viscous_friction = np.zeros(2) if viscous_friction is None else viscous_friction
        self._friction = np.asarray(self.viscous_friction, dtype=float).tolist()
        self._l1_exo, self._l1_arm = float(exo.l1), float(arm.l1)
        super().__init__(limits, noise, seed, substeps)

    def initial_state(self) -> np.ndarray:
        rest = self.patient.rest
        return np.concatenate([rest, np.zeros(2), rest, np.zeros(2)])

    def _cuff_forces(self, x: np.ndarray) -> np.ndarray:
        return self.phmi.sensor_forces(x[0:2], x[2:4], x[4:6], x[6:8])

    def derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The state derivative, on plain floats (RK4 calls it four times a sample)."""
        s = x.tolist()
        qe, qde, qp, qdp = s[0:2], s[2:4], s[4:6], s[6:8]
        forces = self.phmi.forces(qe, qde, qp, qdp)
        on_exo = self.phmi.joint_torques(forces, qe[1], self._l1_exo)             # (4.18)
        on_arm = self.phmi.joint_torques(forces, qp[1], self._l1_arm)
        stops = self.limits.stop_torques(qe, qde)
        exo_torque = [ui - te - b * v + st                                           # (4.1)
                      for ui, te, b, v, st in zip(u.tolist(), on_exo, self._friction, qde, stops)]
        patient = self.patient.torques(qp, qdp)
        arm_torque = [ta - tp for ta, tp in zip(on_arm, patient)]                    # (4.3)
        return np.array([qde[0], qde[1], *self.exo.acceleration_of(qe[1], *qde, *exo_torque),
                         qdp[0], qdp[1], *self.arm.acceleration_of(qp[1], *qdp, *arm_torque)])

    def measure(self) -> Measurement:
        x = self.x
        qe = x[0:2].copy()
        forces = self._cuff_forces(x)
        tau_true = self.phmi.joint_torque(forces, qe, self.exo.params.l1)
        tau_meas = self.phmi.joint_torque(self.sensor.measure(forces), qe, self.exo.params.l1)
        return Measurement(qe, x[2:4].copy(), self.applied.copy(), tau_true, tau_meas, x[4:6].copy())


class SlavePlant(_Plant):
    """Therapist-side exoskeleton (or QUBE) driven by u_s and the therapist torque, (4.2).

    M_s q'' + C_s q' + tau_d = u_s - tau_t, with tau_t signed like tau_p (positive resists
    positive motion; a therapist pushing the joint up gives a negative tau_t). The
    therapist's torque is set with :meth:`set_therapist_torque` and held over a step; the
    slave's force sensor reads it with the noise of section 4.4.1.
    """

    def __init__(self, limits: JointLimits, noise: SensorNoise, seed: int = 0, substeps: int = 1,
                 exo: TwoLinkParams | None = None, qube: QubeParams | None = None,
                 viscous_friction: np.ndarray | None = None, rest: np.ndarray | None = None):
        if (exo is None) == (qube is None):
            raise ValueError("a slave plant is either an exoskeleton or a QUBE")
        self.exo = PlanarTwoLink(exo) if exo is not None else None
        self.qube = QubeModel(qube) if qube is not None else None
        self.n_joints = 2 if exo is not None else 1
        self.joint_names = ("elbow", "wrist") if exo is not None else ("joint1",)
        self.viscous_friction = (np.zeros(self.n_joints) if viscous_friction is None
                                 else np.asarray(viscous_friction, dtype=float))
        self.rest = np.zeros(self.n_joints) if rest is None else np.asarray(rest, dtype=float)
        self._friction = self.viscous_friction.tolist()
        self._hold(np.zeros(self.n_joints))
        super().__init__(limits, noise, seed, substeps)

    def initial_state(self) -> np.ndarray:
        return np.concatenate([self.rest, np.zeros(self.n_joints)])

    def set_therapist_torque(self, tau_t) -> bool:
        """Hold tau_t over the next step, clipped to +-limits.human_torque_max (zero when
        non-finite). Returns True when it had to be clipped."""
        t = np.asarray(tau_t, dtype=float)
        if not np.isfinite(t).all():
            self._hold(np.zeros(self.n_joints))
            return True
        limit = self.limits.human_torque_max
        clipped = t if limit is None else np.clip(t, -limit, limit)
        self._hold(clipped)
        return bool((clipped != t).any())

    def _hold(self, tau_t: np.ndarray) -> None:
        self.tau_t = tau_t
        self._tau_t = tau_t.tolist()

    def derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The state derivative, on plain floats (RK4 calls it four times a sample)."""
        n = self.n_joints
        s = x.tolist()
        q, qd = s[:n], s[n:]
        stops = self.limits.stop_torques(q, qd)
        torque = [ui - tt - b * v + st                                               # (4.2)
                  for ui, tt, b, v, st in zip(u.tolist(), self._tau_t, self._friction, qd, stops)]
        if self.exo is not None:
            return np.array([*qd, *self.exo.acceleration_of(q[1], *qd, *torque)])
        return np.array([qd[0], self.qube.acceleration(qd[0], torque[0])])

    def measure(self) -> Measurement:
        n = self.n_joints
        q, qd = self.x[:n].copy(), self.x[n:].copy()
        return Measurement(q, qd, self.applied.copy(), self.tau_t.copy(),
                           self.sensor.measure(self.tau_t))
