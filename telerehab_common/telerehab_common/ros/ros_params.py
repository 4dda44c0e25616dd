"""ROS 2 parameters from :class:`~telerehab_common.spec.ParamSpec` tables."""
from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node

from ..spec import ParamError, ParamSpec, check_value

__all__ = ["declare_params"]

_FLOAT_LIMIT = 1.7976931348623157e308
_INT_LIMIT = 2**63 - 1


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    rng = spec.range_text()
    if rng:
        d.additional_constraints = rng
    if spec.kind == "float" and (spec.low is not None or spec.high is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=-_FLOAT_LIMIT if spec.low is None else float(spec.low),
            to_value=_FLOAT_LIMIT if spec.high is None else float(spec.high), step=0.0)]
    elif spec.kind == "int" and (spec.low is not None or spec.high is not None):
        d.integer_range = [IntegerRange(
            from_value=-_INT_LIMIT if spec.low is None else int(spec.low),
            to_value=_INT_LIMIT if spec.high is None else int(spec.high), step=1)]
    return d


def declare_params(node: Node, specs: tuple[ParamSpec, ...]) -> dict:
    """Declare every spec on ``node`` and return the checked values by name.

    Raises :class:`ParamError` with one line for an out-of-range, mistyped or unknown
    parameter (a name in the node's parameter overrides that no spec declares).
    """
    values = {}
    for spec in specs:
        try:
            param = node.declare_parameter(spec.name, spec.default, _descriptor(spec))
        except InvalidParameterValueException as exc:
            raise ParamError(f"{node.get_name()}.{spec.name}: value outside "
                             f"{spec.range_text()}") from exc
        except Exception as exc:  # rclpy raises several types for a mistyped override
            raise ParamError(f"{node.get_name()}.{spec.name}: {type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else 'bad value'}") from exc
        value = param.value
        if spec.kind == "float[]" and value is not None:
            value = [float(x) for x in value]
        if spec.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        values[spec.name] = check_value(spec, value, node.get_name())
    known = {s.name for s in specs} | {"use_sim_time", "start_type_description_service"}
    overrides = getattr(node, "_parameter_overrides", {}) or {}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ParamError(f"{node.get_name()}: unknown parameter '{unknown[0]}'")
    return values
