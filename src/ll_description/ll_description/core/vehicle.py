"""The vehicle description: one YAML file, loaded and validated here, read by every node and script.

Everything is SI. See ``config/cephalobot.yaml`` for the frames and the meaning of each value.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from .share import share_file
from .strict_yaml import DuplicateKey, load_strict

CONFIG_NAME = "cephalobot.yaml"


class VehicleConfigError(ValueError):
    """The vehicle YAML is missing a value, or a value is out of its range."""


@dataclass(frozen=True)
class ThrustCurve:
    """A thruster's electronics and propeller, as the driver inverts them: normalised speed
    s = sign(c) (|c| - deadband) / (1 - deadband) for a throttle c beyond the deadband (0 inside),
    reached with the first-order time constant; thrust k_forward s^2 forward, -k_reverse s^2 in
    reverse (N at full throttle)."""

    k_forward: float  # [N] at full forward throttle
    k_reverse: float  # [N] at full reverse throttle (a magnitude)
    deadband: float  # throttle fraction in [0, 0.5) that gives no speed
    max_speed: float  # [rpm] at full throttle
    time_constant: float  # [s] of the spin-up


@dataclass(frozen=True)
class Thruster:
    name: str
    position: tuple[float, float]  # point of action in base_link [m]
    direction: tuple[float, float]  # unit force direction in base_link
    min: float  # [N]
    max: float  # [N]
    curve: ThrustCurve | None = None  # the driver's calibration (thruster bus); None: not described


@dataclass(frozen=True)
class SensorSpec:
    full_scale: float  # [Pa]
    resolution: float  # [Pa]
    noise_std: float  # [Pa]
    bias_std: float  # [Pa]
    rate: float  # [Hz]


@dataclass(frozen=True)
class InputLimits:
    """What the vehicle cannot do, so what its control law refuses to believe (the controller's
    input gates, applied before any law state is touched)."""

    max_speed: float = 2.0  # planar speed over ground [m/s]
    max_yaw_rate: float = 3.0  # [rad/s]
    max_position_jump: float = 0.5  # between two accepted odom samples, beyond max_speed * dt [m]
    max_force: float = 200.0  # planar hydrodynamic force of the lateral line [N]
    max_moment: float = 100.0  # its yaw moment [N m]


@dataclass(frozen=True)
class Vehicle:
    mass: float
    inertia_z: float
    X_udot: float
    Y_vdot: float
    N_rdot: float
    diameter: float
    length: float
    depth: float
    surge_drag_coefficient: float
    crossflow_drag_factor: float
    rho: float
    nu_water: float
    g: float
    p_atm: float
    module_ids: np.ndarray  # (18,) uint16
    module_x: np.ndarray  # (18,) axial station [m]
    module_azimuth: np.ndarray  # (18,) [rad]
    reference_x: float
    reference_azimuth: float  # [rad]
    sensor: SensorSpec
    thrusters: tuple[Thruster, ...]
    source: str = field(default="", compare=False)
    limits: InputLimits = field(default_factory=InputLimits)

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    @property
    def n_modules(self) -> int:
        return int(self.module_x.size)

    def port_positions(self) -> np.ndarray:
        """(n, 3) port positions in base_link [m]: x, R cos(alpha), R sin(alpha)."""
        r = self.radius
        return np.column_stack([self.module_x, r * np.cos(self.module_azimuth), r * np.sin(self.module_azimuth)])

    def reference_position(self) -> np.ndarray:
        r = self.radius
        return np.array([self.reference_x, r * math.cos(self.reference_azimuth), r * math.sin(self.reference_azimuth)])

    @property
    def thruster_names(self) -> list[str]:
        return [t.name for t in self.thrusters]

    def thruster_matrix(self) -> np.ndarray:
        """B (3 x n_thrusters): body wrench [X, Y, N] = B @ thrust (N)."""
        cols = []
        for t in self.thrusters:
            (px, py), (dx, dy) = t.position, t.direction
            cols.append([dx, dy, px * dy - py * dx])
        return np.array(cols, dtype=float).T

    def thruster_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.array([t.min for t in self.thrusters]), np.array([t.max for t in self.thrusters]))


def default_config_path() -> Path:
    """The installed share/ll_description/config file when a colcon install is on AMENT_PREFIX_PATH,
    else the file in the source tree next to this package."""
    return share_file("ll_description", f"config/{CONFIG_NAME}")


def _get(tree: Mapping[str, Any], dotted: str) -> Any:
    node: Any = tree
    for key in dotted.split("."):
        if not isinstance(node, Mapping) or key not in node:
            raise VehicleConfigError(f"vehicle config: missing value '{dotted}'")
        node = node[key]
    return node


def _number(tree: Mapping[str, Any], dotted: str, *, positive: bool = True, nonnegative: bool = False) -> float:
    raw = _get(tree, dotted)
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise VehicleConfigError(f"vehicle config: '{dotted}' must be a number, got {raw!r}")
    value = float(raw)
    if not math.isfinite(value):
        raise VehicleConfigError(f"vehicle config: '{dotted}' must be finite, got {raw!r}")
    if positive and not nonnegative and value <= 0.0:
        raise VehicleConfigError(f"vehicle config: '{dotted}' must be > 0, got {value}")
    if nonnegative and value < 0.0:
        raise VehicleConfigError(f"vehicle config: '{dotted}' must be >= 0, got {value}")
    return value


# Every key the vehicle YAML may hold (None: a mapping of free keys, e.g. module ids). A key not
# here is a typo (`dpeth`) that would otherwise leave a default in force silently.
SCHEMA: dict[str, Any] = {
    "vehicle": {
        "mass": 0,
        "inertia_z": 0,
        "added_mass": {"X_udot": 0, "Y_vdot": 0, "N_rdot": 0},
        "hull_diameter": 0,
        "hull_length": 0,
        "depth": 0,
        "surge_drag_coefficient": 0,
        "crossflow_drag_factor": 0,
    },
    "water": {"density": 0, "kinematic_viscosity": 0, "gravity": 0, "atmospheric_pressure": 0},
    "lateral_line": {
        "reference_port": {"x": 0, "azimuth_deg": 0},
        "modules": None,
        "sensor": {"full_scale": 0, "resolution": 0, "noise_std": 0, "bias_std": 0, "rate": 0},
    },
    "thrusters": [
        {
            "name": 0,
            "position": 0,
            "direction": 0,
            "min": 0,
            "max": 0,
            "esc": {"k_forward": 0, "k_reverse": 0, "deadband": 0, "max_speed": 0, "time_constant": 0},
        }
    ],
    "limits": {name: 0 for name in InputLimits.__dataclass_fields__},
}


def _unknown_keys(tree: Any, schema: Any, where: str = "") -> list[str]:
    out = []
    if isinstance(schema, dict) and isinstance(tree, Mapping):
        for k, v in tree.items():
            if k not in schema:
                out.append(f"{where}{k}")
            else:
                out += _unknown_keys(v, schema[k], f"{where}{k}.")
    elif isinstance(schema, list) and isinstance(tree, list):
        for i, item in enumerate(tree):
            out += _unknown_keys(item, schema[0], f"{where[:-1]}[{i}].")
    return out


def vehicle_from_dict(tree: Mapping[str, Any], source: str = "<dict>") -> Vehicle:
    """Build and validate a Vehicle from the parsed YAML tree; every error names the value."""
    if not isinstance(tree, Mapping):
        raise VehicleConfigError(f"vehicle config {source}: top level must be a mapping")
    unknown = _unknown_keys(tree, SCHEMA)
    if unknown:
        raise VehicleConfigError(f"vehicle config {source}: unknown key(s) {', '.join(unknown)}")
    mass = _number(tree, "vehicle.mass")
    diameter = _number(tree, "vehicle.hull_diameter")
    rho = _number(tree, "water.density")
    if "hull_length" in (tree.get("vehicle") or {}):
        length = _number(tree, "vehicle.hull_length")
    else:  # neutral buoyancy: rho * pi * R^2 * L = m (DESIGN.md)
        length = mass / (rho * math.pi * (0.5 * diameter) ** 2)

    modules = _get(tree, "lateral_line.modules")
    if not isinstance(modules, Mapping) or not modules:
        raise VehicleConfigError("vehicle config: 'lateral_line.modules' must map module_id -> [x, azimuth_deg]")
    ids, xs, azs = [], [], []
    for key in sorted(modules, key=lambda k: int(k)):
        val = modules[key]
        if (
            not isinstance(val, (list, tuple))
            or len(val) != 2
            or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in val)
        ):
            raise VehicleConfigError(f"vehicle config: module {key} must be [x_m, azimuth_deg], got {val!r}")
        if abs(val[0]) > 0.5 * length:
            raise VehicleConfigError(
                f"vehicle config: module {key} x={val[0]} lies off the hull (|x| > L/2 = {0.5 * length:.4f})"
            )
        ids.append(int(key))
        xs.append(float(val[0]))
        azs.append(math.radians(float(val[1])))
    if len(set(ids)) != len(ids) or min(ids) < 0 or max(ids) > 65535:
        raise VehicleConfigError("vehicle config: module ids must be distinct integers in 0..65535")

    sensor = SensorSpec(
        full_scale=_number(tree, "lateral_line.sensor.full_scale"),
        resolution=_number(tree, "lateral_line.sensor.resolution", nonnegative=True),
        noise_std=_number(tree, "lateral_line.sensor.noise_std", nonnegative=True),
        bias_std=_number(tree, "lateral_line.sensor.bias_std", nonnegative=True),
        rate=_number(tree, "lateral_line.sensor.rate"),
    )

    raw_thrusters = _get(tree, "thrusters")
    if not isinstance(raw_thrusters, list) or not raw_thrusters:
        raise VehicleConfigError("vehicle config: 'thrusters' must be a non-empty list")
    thrusters = []
    for i, t in enumerate(raw_thrusters):
        if not isinstance(t, Mapping):
            raise VehicleConfigError(f"vehicle config: thrusters[{i}] must be a mapping")
        name = t.get("name")
        if not isinstance(name, str) or not name:
            raise VehicleConfigError(f"vehicle config: thrusters[{i}] needs a name")
        sub = {"t": t}
        pos = _get(sub, "t.position")
        direction = _get(sub, "t.direction")
        for label, vec in (("position", pos), ("direction", direction)):
            if (
                not isinstance(vec, (list, tuple))
                or len(vec) != 2
                or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vec)
            ):
                raise VehicleConfigError(f"vehicle config: thruster '{name}' {label} must be [x, y]")
        norm = math.hypot(*direction)
        if abs(norm - 1.0) > 1e-6:
            raise VehicleConfigError(f"vehicle config: thruster '{name}' direction must be a unit vector, |d| = {norm}")
        lo = _number(sub, "t.min", positive=False)
        hi = _number(sub, "t.max")
        if lo >= hi:
            raise VehicleConfigError(f"vehicle config: thruster '{name}' needs min < max, got {lo} >= {hi}")
        curve = None
        if "esc" in t:
            e = "t.esc"
            curve = ThrustCurve(
                k_forward=_number(sub, f"{e}.k_forward"),
                k_reverse=_number(sub, f"{e}.k_reverse"),
                deadband=_number(sub, f"{e}.deadband", nonnegative=True),
                max_speed=_number(sub, f"{e}.max_speed"),
                time_constant=_number(sub, f"{e}.time_constant"),
            )
            if curve.deadband >= 0.5:
                raise VehicleConfigError(
                    f"vehicle config: thruster '{name}' esc.deadband must be < 0.5, got {curve.deadband}"
                )
            if curve.k_forward < hi:
                raise VehicleConfigError(
                    f"vehicle config: thruster '{name}' esc.k_forward {curve.k_forward} N cannot reach its max {hi} N"
                )
            if lo < 0 and curve.k_reverse < -lo:
                raise VehicleConfigError(
                    f"vehicle config: thruster '{name}' esc.k_reverse {curve.k_reverse} N cannot reach its min {lo} N"
                )
        thrusters.append(
            Thruster(name, (float(pos[0]), float(pos[1])), (float(direction[0]), float(direction[1])), lo, hi, curve)
        )
    if len({t.name for t in thrusters}) != len(thrusters):
        raise VehicleConfigError("vehicle config: thruster names must be distinct")

    ref = _get(tree, "lateral_line.reference_port")
    limits = InputLimits(**{k: _number(tree, f"limits.{k}") for k in (tree.get("limits") or {})})
    return Vehicle(
        mass=mass,
        inertia_z=_number(tree, "vehicle.inertia_z"),
        X_udot=_number(tree, "vehicle.added_mass.X_udot", nonnegative=True),
        Y_vdot=_number(tree, "vehicle.added_mass.Y_vdot", nonnegative=True),
        N_rdot=_number(tree, "vehicle.added_mass.N_rdot", nonnegative=True),
        diameter=diameter,
        length=length,
        depth=_number(tree, "vehicle.depth", nonnegative=True),
        surge_drag_coefficient=_number(tree, "vehicle.surge_drag_coefficient", nonnegative=True),
        crossflow_drag_factor=_number(tree, "vehicle.crossflow_drag_factor", nonnegative=True),
        rho=rho,
        nu_water=_number(tree, "water.kinematic_viscosity"),
        g=_number(tree, "water.gravity"),
        p_atm=_number(tree, "water.atmospheric_pressure", nonnegative=True),
        module_ids=np.array(ids, dtype=np.uint16),
        module_x=np.array(xs),
        module_azimuth=np.array(azs),
        reference_x=_number({"r": ref}, "r.x", positive=False),
        reference_azimuth=math.radians(_number({"r": ref}, "r.azimuth_deg", positive=False)),
        sensor=sensor,
        thrusters=tuple(thrusters),
        source=source,
        limits=limits,
    )


def load_vehicle(path: str | os.PathLike[str] | None = None) -> Vehicle:
    """Load and validate the vehicle YAML (default: :func:`default_config_path`)."""
    p = Path(path) if path else default_config_path()
    try:
        text = p.read_text()
    except OSError as exc:
        raise VehicleConfigError(f"vehicle config: cannot read {p}: {exc.strerror}") from exc
    try:
        tree = load_strict(text)
    except DuplicateKey as exc:
        raise VehicleConfigError(f"vehicle config {p}: {exc}") from None
    except yaml.YAMLError as exc:
        raise VehicleConfigError(f"vehicle config {p}: not valid YAML: {exc}") from exc
    return vehicle_from_dict(tree, source=str(p))
