"""A controller's output as messages (docs/topics.md): /SITE/command
(telerehab_msgs/JointTorque, role ``command``) and /SITE/controller_state
(telerehab_msgs/ControllerState: the reference, q_d,imp, the errors, tau_net, the command
before and after saturation, the estimates, the adaptation, saturation and fault flags)."""
from __future__ import annotations

import math

import numpy as np
from std_msgs.msg import Header

from telerehab_common.wire import maker
from telerehab_msgs.msg import ControllerState, JointTorque

from .controller_core import ControlOutput

__all__ = ["step_msgs", "rejected_msgs"]


def _floats(values) -> list[float]:
    return np.asarray(values, dtype=float).tolist()


_JOINT_TORQUE, _CONTROLLER_STATE = maker(JointTorque), maker(ControllerState)


def step_msgs(header: Header, controller: str, names: list[str], out: ControlOutput,
              estimate_names: list[str]) -> tuple[JointTorque, ControllerState]:
    """The command and the state of one control step."""
    step, ref = out.step, out.reference
    torque = step.command.tolist()
    command = _JOINT_TORQUE(header=header, role="command", name=names, torque=torque)
    st = _CONTROLLER_STATE(
        header=header, controller=controller, name=names, estimate_names=estimate_names,
        adapting=bool(step.adapting), saturated=bool(step.saturated), fault=bool(step.fault),
        fault_reason=step.fault,
        position_desired=ref.position.tolist(), velocity_desired=ref.velocity.tolist(),
        acceleration_desired=ref.acceleration.tolist(),
        position_impedance=step.position_impedance.tolist(),
        velocity_impedance=step.velocity_impedance.tolist(),
        impedance_error=step.impedance_error.tolist(),
        impedance_error_rate=step.impedance_error_rate.tolist(),
        sliding_error=step.sliding_error.tolist(), tau_net=_floats(out.tau_net),
        command_unsaturated=[x if math.isfinite(x) else 0.0
                             for x in step.command_unsaturated.tolist()],
        command=torque, estimates=_floats(step.estimates))
    return command, st


_HELD = ("position_desired", "velocity_desired", "acceleration_desired",
         "position_impedance", "velocity_impedance", "tau_net")


def rejected_msgs(header: Header, law, names: list[str], reason: str,
                  last: ControllerState | None) -> tuple[JointTorque, ControllerState]:
    """Zero command for a sample whose input was refused, and its state (``rejected``, the
    last reference and q_d,imp held) so that the sample is scored as what happened."""
    zero = [0.0] * len(names)
    nan = [float("nan")] * len(names)
    st = ControllerState(header=header, controller=law.name, name=names, command=zero,
                         command_unsaturated=zero, rejected=True, rejected_reason=reason,
                         fault=bool(law.fault), fault_reason=law.fault)
    for field in _HELD:
        setattr(st, field, list(getattr(last, field)) if last is not None else nan)
    st.impedance_error = st.impedance_error_rate = st.sliding_error = nan
    return JointTorque(header=header, role="command", name=names, torque=zero), st
