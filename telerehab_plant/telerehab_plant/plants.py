"""Master-side plants: exoskeleton (or QUBE) + patient + force sensing. No ROS imports.

A plant is stepped with a motor command held over one control period (zero-order hold)
and integrated with fixed RK4 sub-steps. It returns what its sensors measure: encoder
angles/rates and the noisy, quantized patient torque of section 4.4.1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np

from telerehab_common import compiled
from telerehab_common.compiled import kernel, layout, pack

from .dynamics import (QUBE_SIZE, TWO_LINK_SIZE, PlanarTwoLink, QubeConst, QubeModel,
                       TwoLinkConst, TwoLinkParams, QubeParams, qube_acceleration,
                       two_link_acceleration)
from .humans import (KelvinVoigtPatient, PhmiCoupling, cuff_force, cuff_joint_torques,
                     kelvin_voigt)
from .integrators import rk4_combine, rk4_stage
from .sensor import NoisySensor, SensorNoise, sensor_reading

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
        return np.array([stop_torque(low, high, self.stop_stiffness, self.stop_damping, x, v)
                         for x, v, (low, high) in zip(np.asarray(q, dtype=float).tolist(),
                                                      np.asarray(qd, dtype=float).tolist(),
                                                      self._range)])


@kernel
def stop_torque(low: float, high: float, k: float, d: float, x: float, v: float) -> float:
    """Reaction torque of an end stop (section 4.4.2): a spring-damper -k (q - limit) - d q'
    while the joint is past a limit, zero inside the range."""
    if low <= x <= high:
        return 0.0
    past = x - high if x > high else x - low
    return -k * past - d * v


QUBE_MASTER, EXO_MASTER, SLAVE_EXO, SLAVE_QUBE = range(4)     # PlantConst.kind


class PlantConst(NamedTuple):
    """The fields of a plant kernel's constant vector, for every plant kind (``kind`` says
    which; what another kind needs is zero). Per-joint blocks hold two joints."""

    kind: int
    l1_exo: float
    l1_arm: float
    stop_k: float              # the end stops' stiffness and damping
    stop_d: float
    exo: TwoLinkConst          # the exoskeleton (master or slave)
    arm: TwoLinkConst          # the patient's arm (exoskeleton master)
    qube: QubeConst            # the QUBE (master or slave)
    patient_k: float           # K_p, D_p, q_o of (4.3), per joint
    patient_d: float
    patient_rest: float
    cuff_kl: float             # k_i l_si and d_i l_si of (4.4)-(4.7), per cuff
    cuff_dl: float
    lever: float               # l_si
    friction: float            # viscous friction per joint
    stop_low: float            # the end stops' range per joint
    stop_high: float


_JOINT_BLOCKS = ("patient_k", "patient_d", "patient_rest", "cuff_kl", "cuff_dl", "lever",
                 "friction", "stop_low", "stop_high")
PL, PLANT_SIZE = layout(PlantConst, exo=TWO_LINK_SIZE, arm=TWO_LINK_SIZE, qube=QUBE_SIZE,
                        **{name: 2 for name in _JOINT_BLOCKS})


def plant_const(kind: int, limits: "JointLimits", **blocks):
    """The constant vector of a plant of ``kind`` (telerehab_common.compiled.pack): the end
    stops from ``limits``, the rest as given (a TwoLinkConst/QubeConst for exo, arm,
    qube)."""
    low, high = zip(*limits._range)
    given = {k: (list(v) if isinstance(v, tuple) else v) for k, v in blocks.items()}
    return pack(PL, PLANT_SIZE, kind=kind, stop_k=limits.stop_stiffness,
                stop_d=limits.stop_damping, stop_low=low, stop_high=high, **given)


@kernel
def joint_stop(c, i: int, q: float, qd: float) -> float:
    """The end-stop torque of joint i."""
    return stop_torque(c[PL.stop_low + i], c[PL.stop_high + i], c[PL.stop_k], c[PL.stop_d],
                       q, qd)


@kernel
def qube_master_derivative(c, x, u, ext, out) -> None:
    """QUBE (4.22) with the Kelvin-Voigt patient (4.3) on its disk and the end stops."""
    q, qd = x[0], x[1]
    tau_p = kelvin_voigt(c[PL.patient_k], c[PL.patient_d], c[PL.patient_rest], q, qd)   # (4.3)
    out[0] = qd
    out[1] = qube_acceleration(c, PL.qube, qd, u[0] - tau_p + joint_stop(c, 0, q, qd))  # (4.1)


@kernel
def exo_master_derivative(c, x, u, ext, out) -> None:
    """Exoskeleton (3.6, 4.1) and patient arm (4.3) joined by the pHMI cuffs (4.4)-(4.18);
    state q_e, q_e', q_p, q_p'."""
    qe1, qe2, qde1, qde2 = x[0], x[1], x[2], x[3]
    qp1, qp2, qdp1, qdp2 = x[4], x[5], x[6], x[7]
    f1 = cuff_force(c[PL.cuff_kl], c[PL.cuff_dl], qe1, qp1, qde1, qdp1)          # (4.4)-(4.7)
    f2 = cuff_force(c[PL.cuff_kl + 1], c[PL.cuff_dl + 1], qe2, qp2, qde2, qdp2)
    ls1, ls2 = c[PL.lever], c[PL.lever + 1]
    e1, e2 = cuff_joint_torques(ls1, ls2, c[PL.l1_exo], qe2, f1, f2)             # (4.18)
    a1, a2 = cuff_joint_torques(ls1, ls2, c[PL.l1_arm], qp2, f1, f2)
    t1 = u[0] - e1 - c[PL.friction] * qde1 + joint_stop(c, 0, qe1, qde1)          # (4.1)
    t2 = u[1] - e2 - c[PL.friction + 1] * qde2 + joint_stop(c, 1, qe2, qde2)
    p1 = kelvin_voigt(c[PL.patient_k], c[PL.patient_d], c[PL.patient_rest], qp1, qdp1)
    p2 = kelvin_voigt(c[PL.patient_k + 1], c[PL.patient_d + 1], c[PL.patient_rest + 1], qp2,
                      qdp2)
    ae1, ae2 = two_link_acceleration(c, PL.exo, qe2, qde1, qde2, t1, t2)
    ap1, ap2 = two_link_acceleration(c, PL.arm, qp2, qdp1, qdp2, a1 - p1, a2 - p2)   # (4.3)
    out[0], out[1], out[2], out[3] = qde1, qde2, ae1, ae2
    out[4], out[5], out[6], out[7] = qdp1, qdp2, ap1, ap2


@kernel
def slave_exo_derivative(c, x, u, ext, out) -> None:
    """Therapist-side exoskeleton (4.2) with the held therapist torque ``ext``."""
    q1, q2, qd1, qd2 = x[0], x[1], x[2], x[3]
    t1 = u[0] - ext[0] - c[PL.friction] * qd1 + joint_stop(c, 0, q1, qd1)          # (4.2)
    t2 = u[1] - ext[1] - c[PL.friction + 1] * qd2 + joint_stop(c, 1, q2, qd2)
    a1, a2 = two_link_acceleration(c, PL.exo, q2, qd1, qd2, t1, t2)
    out[0], out[1], out[2], out[3] = qd1, qd2, a1, a2


@kernel
def slave_qube_derivative(c, x, u, ext, out) -> None:
    """Therapist-side QUBE (4.2, 4.22) with the held therapist torque ``ext``."""
    q, qd = x[0], x[1]
    torque = u[0] - ext[0] - c[PL.friction] * qd + joint_stop(c, 0, q, qd)              # (4.2)
    out[0] = qd
    out[1] = qube_acceleration(c, PL.qube, qd, torque)


@kernel
def plant_derivative(c, x, u, ext, out) -> None:
    """x' of the plant of kind c[PL.kind] for the motor torque u and the external torque
    ext."""
    kind = c[PL.kind]
    if kind == QUBE_MASTER:
        qube_master_derivative(c, x, u, ext, out)
    elif kind == EXO_MASTER:
        exo_master_derivative(c, x, u, ext, out)
    elif kind == SLAVE_EXO:
        slave_exo_derivative(c, x, u, ext, out)
    else:
        slave_qube_derivative(c, x, u, ext, out)


@kernel
def plant_measure(c, x, ext, noise, enabled: bool, quantization: float, out) -> None:
    """The torque sensing of section 4.4.1 into out = [true (n), reading (n)]: the patient
    torque (4.3) on the QUBE, the cuff forces' joint torques (4.16)-(4.18) read through
    the noisy cuff sensors on the exoskeleton, the held therapist torque on a slave."""
    kind = c[PL.kind]
    q = quantization
    if kind == QUBE_MASTER:
        tau = kelvin_voigt(c[PL.patient_k], c[PL.patient_d], c[PL.patient_rest], x[0], x[1])
        out[0] = tau
        out[1] = sensor_reading(tau, noise[0], q) if enabled else tau
    elif kind == EXO_MASTER:
        f1 = cuff_force(c[PL.cuff_kl], c[PL.cuff_dl], x[0], x[4], x[2], x[6])        # (4.4)-(4.7)
        f2 = cuff_force(c[PL.cuff_kl + 1], c[PL.cuff_dl + 1], x[1], x[5], x[3], x[7])
        ls1, ls2, l1 = c[PL.lever], c[PL.lever + 1], c[PL.l1_exo]
        out[0], out[1] = cuff_joint_torques(ls1, ls2, l1, x[1], f1, f2)           # (4.18)
        if enabled:
            f1, f2 = sensor_reading(f1, noise[0], q), sensor_reading(f2, noise[1], q)
        out[2], out[3] = cuff_joint_torques(ls1, ls2, l1, x[1], f1, f2)
    else:
        n = len(ext)
        for i in range(n):
            out[i] = ext[i]
            out[n + i] = sensor_reading(ext[i], noise[i], q) if enabled else ext[i]


@kernel
def saturate_command(command, torque_max, applied) -> None:
    """The motor command saturated to +-torque_max into ``applied``; zero on every joint
    when one is NaN."""
    n = len(applied)
    bad = False
    for i in range(n):
        v = command[i]
        if v != v:
            bad = True
        applied[i] = min(max(v, -torque_max[i]), torque_max[i])
    if bad:
        for i in range(n):
            applied[i] = 0.0


@kernel
def plant_step(c, x, command, ext, torque_max, applied, dt: float, substeps: int,
               work) -> None:
    """One control period: the saturated command held over ``substeps`` classical RK4
    steps (integrators.rk4_stage / rk4_combine) of the plant's derivative; the rows of
    ``work`` hold k1, k2, k3, k4 and the stage state."""
    saturate_command(command, torque_max, applied)
    k1, k2, k3, k4, xt = work[0], work[1], work[2], work[3], work[4]
    h = dt / substeps
    for _ in range(substeps):
        plant_derivative(c, x, applied, ext, k1)
        rk4_stage(x, k1, 0.5 * h, xt)
        plant_derivative(c, xt, applied, ext, k2)
        rk4_stage(x, k2, 0.5 * h, xt)
        plant_derivative(c, xt, applied, ext, k3)
        rk4_stage(x, k3, h, xt)
        plant_derivative(c, xt, applied, ext, k4)
        rk4_combine(x, h, k1, k2, k3, k4)


@kernel
def hold_therapist_torque(tau, limit, ext) -> bool:
    """The therapist torque held over the next step into ``ext``, within +-limit, zero on
    every joint when one is non-finite; whether it had to be clipped."""
    n = len(ext)
    for i in range(n):
        if not math.isfinite(tau[i]):
            for j in range(n):
                ext[j] = 0.0
            return True
    clipped = False
    for i in range(n):
        v = min(max(tau[i], -limit[i]), limit[i])
        if v != tau[i]:
            clipped = True
        ext[i] = v
    return clipped


_NO_BODY = np.zeros(0)
_NO_BODY.setflags(write=False)      # a slave's human_position: no second body (shared, empty)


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
    """Shared stepping logic; subclasses give the derivative kernel, its constants and the
    sensors. The state ``x`` is a law vector (telerehab_common.compiled)."""

    n_joints: int
    joint_names: tuple[str, ...]

    def __init__(self, limits: JointLimits, noise: SensorNoise, seed: int, substeps: int):
        if substeps < 1:
            raise ValueError("substeps must be >= 1")
        self.limits = limits
        self.substeps = substeps
        self.sensor = NoisySensor(noise, np.random.default_rng(seed))
        self._applied = compiled.vector(self.n_joints)
        self._ext = compiled.vector(self.n_joints)
        self._torque_max = compiled.vector(np.broadcast_to(
            np.asarray(limits.torque_max, dtype=float), (self.n_joints,)))
        self.x = compiled.vector(self.initial_state())
        self._work = compiled.matrix(5, len(self.x))
        self._sensed = compiled.vector(2 * self.n_joints)
        scratch = compiled.vector(self.x)
        compiled.prepare(type(self).__name__, [(plant_step, (
            self._constants, scratch, compiled.vector(self.n_joints), self._ext,
            self._torque_max, compiled.vector(self.n_joints), 1e-3, 1, self._work)),
            (plant_measure, (self._constants, scratch, self._ext,
                             compiled.vector(self.n_joints), True, 0.01,
                             compiled.vector(2 * self.n_joints)))])

    def initial_state(self) -> np.ndarray:
        raise NotImplementedError

    def constants(self):
        """The plant kernels' constant vector (layout PlantConst)."""
        raise NotImplementedError

    @cached_property
    def _constants(self):
        return self.constants()

    @property
    def applied(self) -> np.ndarray:
        """The saturated motor torque of the last step."""
        return np.array(self._applied, dtype=float)

    @applied.setter
    def applied(self, value) -> None:
        for i, v in enumerate(np.asarray(value, dtype=float).tolist()):
            self._applied[i] = v

    def derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The state derivative at x for the motor torque u (arrays in and out)."""
        out = compiled.vector(len(self.x))
        plant_derivative(self._constants, compiled.vector(x), compiled.vector(u), self._ext, out)
        return np.array(out)

    def step(self, command: np.ndarray, dt: float) -> None:
        """Hold the saturated command for dt and integrate the plant."""
        plant_step(self._constants, self.x, compiled.arg(command),
                   self._ext, self._torque_max, self._applied, dt, self.substeps, self._work)

    def _torques(self) -> tuple[np.ndarray, np.ndarray]:
        """(true, measured) torque of this sample (:func:`plant_measure`)."""
        n = self.n_joints
        noise = self.sensor.draw(n)
        plant_measure(self._constants, self.x, self._ext, noise, self.sensor.noise.enabled,
                      float(self.sensor.noise.quantization), self._sensed)
        both = np.array(self._sensed, dtype=float)
        return both[:n], both[n:]

    def measure(self) -> Measurement:
        raise NotImplementedError

    def range_fault(self) -> str:
        """:meth:`JointLimits.range_fault` of the driven body's positions, read in place
        (this runs after every step; the line is made only when a joint is out)."""
        x = self.x
        for i, (low, high) in enumerate(self._outer_range):
            if not (low <= x[i] <= high):
                return self.limits.range_fault(self.measure_position())
        return ""

    @cached_property
    def _outer_range(self) -> list[tuple[float, float]]:
        tol = self.limits.position_tolerance
        return [(low - tol, high + tol) for low, high in self.limits._range]

    def measure_position(self) -> np.ndarray:
        """Joint positions of the driven body (the first n_joints states), without a
        sensor reading (no noise drawn: the run's random sequence is unchanged)."""
        return np.array(self.x[:self.n_joints], dtype=float)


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

    def constants(self):
        k, d, rest = self.patient._per_joint
        return plant_const(QUBE_MASTER, self.limits, qube=self.model.block, patient_k=k,
                           patient_d=d, patient_rest=rest)

    def measure(self) -> Measurement:
        x = np.array(self.x, dtype=float)
        tau_p, tau_meas = self._torques()
        return Measurement(x[0:1], x[1:2], self.applied, tau_p, tau_meas, x[0:1].copy())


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

    def constants(self):
        k, d, rest = self.patient._per_joint
        kl, dl = self.phmi._gains
        return plant_const(EXO_MASTER, self.limits, exo=self.exo.block, arm=self.arm.block,
                           l1_exo=self._l1_exo, l1_arm=self._l1_arm, patient_k=k, patient_d=d,
                           patient_rest=rest, cuff_kl=kl, cuff_dl=dl, lever=self.phmi._lever,
                           friction=self._friction)


    def measure(self) -> Measurement:
        x = np.array(self.x, dtype=float)
        tau_true, tau_meas = self._torques()
        return Measurement(x[0:2], x[2:4], self.applied, tau_true, tau_meas, x[4:6])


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
        super().__init__(limits, noise, seed, substeps)
        compiled.prepare("the slave's therapist torque", [(hold_therapist_torque, (
            compiled.vector(self.n_joints), self._human_max, compiled.vector(self.n_joints)))])

    def initial_state(self) -> np.ndarray:
        return np.concatenate([self.rest, np.zeros(self.n_joints)])

    def set_therapist_torque(self, tau_t) -> bool:
        """Hold tau_t over the next step, clipped to +-limits.human_torque_max (zero when
        non-finite). Returns True when it had to be clipped."""
        tau = compiled.arg(tau_t if getattr(tau_t, "ndim", 0) == 1 else np.ravel(tau_t))
        if len(tau) != self.n_joints:
            raise ValueError(f"therapist torque: {len(tau)} values for {self.n_joints} joints")
        return bool(hold_therapist_torque(tau, self._human_max, self._ext))

    @cached_property
    def _human_max(self):
        """+-limits.human_torque_max per joint (none: infinite), a kernel argument."""
        limit = self.limits.human_torque_max
        return compiled.vector(np.broadcast_to(
            np.inf if limit is None else np.asarray(limit, dtype=float), (self.n_joints,)))

    @property
    def tau_t(self) -> np.ndarray:
        """The therapist torque held over the next step."""
        return np.array(self._ext[:self.n_joints], dtype=float)

    def constants(self):
        if self.exo is not None:
            return plant_const(SLAVE_EXO, self.limits, exo=self.exo.block, friction=self._friction)
        return plant_const(SLAVE_QUBE, self.limits, qube=self.qube.block, friction=self._friction)

    def measure(self) -> Measurement:
        n = self.n_joints
        x = np.array(self.x, dtype=float)
        tau_t, tau_meas = self._torques()
        return Measurement(x[:n], x[n:], self.applied, tau_t, tau_meas, _NO_BODY)
