"""Declared and validated node parameters: each with its description and range (for
`ros2 param describe`), refused with an error that names it; the vehicle description parameter."""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from ll_description.core.settings import specs, value_problem


def params_of(cls, prefix: str = "") -> list[Param]:
    """The node parameters of a core settings dataclass (ll_description.core.settings): each
    setting's name, default, description with its unit, and bounds, as the dataclass declares them."""
    return [
        Param(s.name, s.default, s.description, s.setting.lo, s.setting.hi, s.setting.choices, s.setting.length)
        for s in specs(cls, prefix)
    ]


class ParameterError(ValueError):
    """A parameter value the node refuses; the message names the parameter."""


@dataclass(frozen=True)
class Param:
    name: str
    default: Any
    description: str
    lo: float | None = None  # inclusive bounds for numbers (each element of an array)
    hi: float | None = None
    choices: Sequence[str] | None = None
    length: int | None = None  # exact length of an array
    read_only: bool = True

    def constraint(self) -> str:
        parts = []
        if self.choices:
            parts.append("one of: " + ", ".join(self.choices))
        if self.lo is not None or self.hi is not None:
            parts.append(
                f"range [{self.lo if self.lo is not None else '-inf'}, {self.hi if self.hi is not None else 'inf'}]"
            )
        if self.length is not None:
            parts.append(f"{self.length} values")
        return "; ".join(parts)

    def check(self, value: Any) -> None:
        """Refuse a value outside the declared choices, length and range; a `*_topic` parameter
        must be a valid ROS topic name (or empty where its default is), a `*_frame` parameter a
        frame id (not empty, no leading '/', no white space: tf2's rules)."""
        where = f"parameter '{self.name}'"
        if isinstance(value, str) and self.name.endswith("_topic") and (value or self.default):
            from rclpy.validate_topic_name import validate_topic_name

            try:
                validate_topic_name(value)
            except Exception as exc:
                reason = str(exc).splitlines()[0]
                raise ParameterError(f"{where}: '{value}' is not a valid topic name ({reason})") from None
        if isinstance(value, str) and self.name.endswith("_frame"):
            if not value or value.startswith("/") or any(c.isspace() for c in value):
                raise ParameterError(f"{where}: '{value}' is not a frame id (not empty, no leading '/', no spaces)")
        why = value_problem(value, self.lo, self.hi, self.choices, self.length)
        if why:
            raise ParameterError(f"{where}: {why}")


def declare(node: Node, specs: Sequence[Param]) -> SimpleNamespace:
    """Declare every parameter with its description (and range, for `ros2 param describe`), read
    the values (launch/params-file overrides included) and validate them."""
    out = {}
    for p in specs:
        c = p.constraint()
        d = ParameterDescriptor(
            description=p.description + (f" ({c})" if c else ""), read_only=p.read_only, additional_constraints=c
        )
        if isinstance(p.default, float) and (p.lo is not None or p.hi is not None):
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=float(p.lo if p.lo is not None else -1e308),
                    to_value=float(p.hi if p.hi is not None else 1e308),
                    step=0.0,
                )
            ]
        elif isinstance(p.default, int) and not isinstance(p.default, bool) and (p.lo is not None or p.hi is not None):
            d.integer_range = [
                IntegerRange(
                    from_value=int(p.lo if p.lo is not None else -(2**62)),
                    to_value=int(p.hi if p.hi is not None else 2**62),
                    step=1,
                )
            ]
        try:
            value = node.declare_parameter(p.name, p.default, d).value
        except Exception as exc:  # rclpy raises several exception types for a bad override
            raise ParameterError(f"parameter '{p.name}': {exc}") from None
        if hasattr(value, "tolist"):
            value = value.tolist()
        p.check(value)
        out[p.name] = value
    # A misspelt name (-p K_S:=30.0, a params-file key) would otherwise be ignored and the node
    # would run on its default: refuse it, naming it and the nearest declared names.
    known = {p.name for p in specs} | RCLPY_PARAMETERS
    unknown = sorted(
        k for k in getattr(node, "_parameter_overrides", {}) if k not in known and not k.startswith("qos_overrides.")
    )
    if unknown:
        import difflib

        hints = {k: difflib.get_close_matches(k, sorted(known), n=1, cutoff=0.5) for k in unknown}
        text = ", ".join(f"'{k}'" + (f" (did you mean '{h[0]}'?)" if h else "") for k, h in hints.items())
        raise ParameterError(f"unknown parameter(s) {text}: not declared by {node.get_name()}")
    return SimpleNamespace(**out)


RCLPY_PARAMETERS = {"use_sim_time", "start_type_description_service"}  # declared by rclpy for every node


VEHICLE_CONFIG = Param(
    "vehicle_config", "", "vehicle YAML; empty: the installed share/ll_description/config/cephalobot.yaml"
)


def vehicle_from_param(path: str):
    """The vehicle of the `vehicle_config` parameter, or a ParameterError naming the problem."""
    from ll_description.core.vehicle import VehicleConfigError, load_vehicle

    try:
        return load_vehicle(path or None)
    except VehicleConfigError as exc:
        raise ParameterError(f"parameter 'vehicle_config': {exc}") from None
