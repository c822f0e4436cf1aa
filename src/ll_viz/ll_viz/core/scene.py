"""The scene of a run, as a viewer draws it: the hull, each module coloured by its pressure, the
estimated and the true wrench as arrows, the reference and the travelled path, and the frames
(odom -> base_link -> each module). Pure: numpy and the vehicle description, no ROS; the live view
(ll_viz.nodes.live_view) turns it into visualization_msgs markers and Foxglove frame transforms.

Every shape is given in `odom` (REP-105's world-fixed frame), already placed by the vehicle's
pose, so that a viewer without a transform tree (a bag opened alone) draws it where it is; the
transforms are given as well, for the viewers that have one (docs/viewing.md).

Colour of a module (docs/viewing.md, "Colour scale"): its reading minus the level hydrostatic
head rho g (z_ref - z_port) the fusion subtracts too, i.e. the dynamic pressure difference of
eq. 17, on a diverging map: blue at -pressure_scale, white at 0, red at +pressure_scale, linear in
between, clipped beyond; a module without a valid reading (NaN, status not ok) is grey."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ll_description.core.frames import quaternion_matrix, quaternion_multiply
from ll_description.core.settings import setting
from ll_description.core.vehicle import Vehicle

# The markers' namespaces (with an id each: a viewer replaces a marker frame by frame).
HULL, MODULES, WRENCH, PATH, FLOW = "hull", "modules", "wrench", "path", "flow"

GREY = (0.5, 0.5, 0.5, 1.0)
HULL_RGBA = (0.75, 0.75, 0.8, 0.5)
ESTIMATED_RGBA = (0.1, 0.4, 1.0, 1.0)  # the lateral line's wrench
TRUE_RGBA = (1.0, 0.55, 0.0, 1.0)  # the sim's ground truth
TRAVELLED_RGBA = (0.2, 0.8, 0.2, 1.0)
REFERENCE_RGBA = (0.9, 0.9, 0.9, 1.0)
FLOW_RGBA = (0.3, 0.6, 1.0, 0.8)


@dataclass(frozen=True)
class SceneConfig:
    pressure_scale: float = setting(50.0, "the colour map's full scale: +-this is full red/blue", "Pa", lo=1e-6, hi=1e7)
    force_scale: float = setting(0.1, "arrow length per newton of force", "m/N", lo=1e-6, hi=100.0)
    path_length: int = setting(3000, "points kept of the travelled and the reference path", lo=2, hi=1_000_000)
    module_diameter: float = setting(0.03, "diameter of a module's sphere", "m", lo=1e-4, hi=1.0)
    flow_scale: float = setting(1.0, "length of a flow arrow per m/s of the water's velocity", "s", lo=1e-6, hi=1e4)


def diverging_rgba(p: np.ndarray, scale: float) -> np.ndarray:
    """(n, 4) colours of the pressures p [Pa]: blue (0, 0, 1) at -scale, white at 0, red (1, 0, 0)
    at +scale, linear in between, clipped beyond; NaN is grey."""
    p = np.asarray(p, dtype=float)
    t = np.clip(p / scale, -1.0, 1.0)
    neg, pos = np.minimum(t, 0.0), np.maximum(t, 0.0)
    rgba = np.column_stack([1.0 + neg, 1.0 - np.abs(t), 1.0 - pos, np.ones_like(t)])
    rgba[~np.isfinite(p)] = GREY
    return rgba


# A cylinder's axis is its z axis (visualization_msgs and Foxglove alike); the hull's is base_link x.
CYLINDER_ALONG_X = (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))  # +90 deg about y


@dataclass(frozen=True)
class Transform:
    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]  # x, y, z, w


@dataclass(frozen=True)
class Arrow:
    name: str
    start: tuple[float, float, float]  # odom [m]
    end: tuple[float, float, float]
    rgba: tuple[float, float, float, float]


@dataclass
class Frame:
    """One sample's scene, everything in odom unless said."""

    stamp_ns: int
    hull_position: tuple[float, float, float]
    hull_orientation: tuple[float, float, float, float]  # the cylinder's, (x, y, z, w)
    hull_size: tuple[float, float, float]  # diameter, diameter, length
    module_positions: np.ndarray  # (n, 3) odom
    module_rgba: np.ndarray  # (n, 4)
    arrows: list[Arrow]
    travelled: np.ndarray  # (k, 3)
    reference: np.ndarray  # (k, 3)
    transforms: list[Transform] = field(default_factory=list)
    flow_start: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (k, 3) odom: the sim's flow view
    flow_end: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


def module_frame(module_id: int) -> str:
    return f"module_{module_id}"


class SceneBuilder:
    """Keeps the latest input of each kind and the paths; frame() is the scene at the latest pose."""

    def __init__(
        self,
        vehicle: Vehicle,
        config: SceneConfig | None = None,
        base_frame: str = "base_link",
        odom_frame: str = "odom",
    ) -> None:
        self.vehicle = vehicle
        self.config = config or SceneConfig()
        self.base_frame, self.odom_frame = base_frame, odom_frame
        self.ports = vehicle.port_positions()  # (n, 3) base_link
        ref = vehicle.reference_position()
        self.head = vehicle.rho * vehicle.g * (ref[2] - self.ports[:, 2])  # level hydrostatic head [Pa]
        self.dynamic = np.full(vehicle.n_modules, np.nan)
        self.force = {"estimated": None, "true": None}
        self.pose: tuple[np.ndarray, tuple[float, float, float, float]] | None = None
        self.stamp_ns = 0
        self._travelled: list[tuple[float, float, float]] = []
        self._reference: list[tuple[float, float, float]] = []
        self._flow = (np.zeros((0, 3)), np.zeros((0, 3)))

    # --- inputs ---------------------------------------------------------------------------
    def set_pose(self, stamp_ns: int, position, orientation) -> None:
        """The vehicle's pose in odom (nav_msgs/Odometry's pose)."""
        q = tuple(float(v) for v in orientation)
        n = math.sqrt(sum(v * v for v in q))
        if not (np.all(np.isfinite(position)) and math.isfinite(n) and n > 0.5):
            raise ValueError(f"pose not usable: position {list(position)}, orientation {list(q)}")
        self.pose = (np.asarray(position, dtype=float), tuple(v / n for v in q))
        self.stamp_ns = stamp_ns
        self._append(self._travelled, self.pose[0])

    def set_reference(self, position) -> None:
        self._append(self._reference, np.asarray(position, dtype=float))

    def set_pressures(self, readings: np.ndarray, valid: np.ndarray | None = None) -> None:
        """The modules' readings [Pa] in the vehicle YAML's order (the cloud's), valid per module."""
        readings = np.asarray(readings, dtype=float)
        if readings.shape != (self.vehicle.n_modules,):
            raise ValueError(f"expected {self.vehicle.n_modules} readings, got shape {readings.shape}")
        d = readings - self.head
        if valid is not None:
            d = np.where(valid, d, np.nan)
        self.dynamic = d

    def set_force(self, which: str, force_base: np.ndarray) -> None:
        """A wrench's force [N] in base_link: which = 'estimated' or 'true'."""
        if which not in self.force:
            raise ValueError(f"unknown wrench '{which}'")
        f = np.asarray(force_base, dtype=float)
        self.force[which] = f if np.all(np.isfinite(f)) else None

    def set_flow(self, points: np.ndarray, velocity: np.ndarray) -> None:
        """The water's velocity [m/s] (k, 2), odom x and y, at points (k, 3) of odom (sim/flow):
        arrows from each point, flow_scale long per m/s; non-finite points are left out."""
        points, velocity = np.asarray(points, dtype=float), np.asarray(velocity, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3 or velocity.shape != (len(points), 2):
            raise ValueError(f"flow view: points {points.shape} and velocities {velocity.shape} do not pair")
        ok = np.all(np.isfinite(points), axis=1) & np.all(np.isfinite(velocity), axis=1)
        end = points.copy()
        end[:, :2] += self.config.flow_scale * velocity
        self._flow = (points[ok], end[ok])

    def _append(self, path: list, p: np.ndarray) -> None:
        path.append((float(p[0]), float(p[1]), float(p[2])))
        if len(path) > self.config.path_length:
            del path[: len(path) - self.config.path_length]

    # --- output ---------------------------------------------------------------------------
    def transforms(self) -> list[Transform]:
        """odom -> base_link (the pose) and base_link -> module_<id> (the vehicle YAML's ports)."""
        out = []
        if self.pose is not None:
            p, q = self.pose
            out.append(Transform(self.odom_frame, self.base_frame, tuple(float(v) for v in p), q))
        for mid, port in zip(self.vehicle.module_ids, self.ports):
            out.append(
                Transform(self.base_frame, module_frame(int(mid)), tuple(float(v) for v in port), (0.0, 0.0, 0.0, 1.0))
            )
        return out

    def frame(self) -> Frame | None:
        if self.pose is None:
            return None
        p, q = self.pose
        R = quaternion_matrix(q)
        veh, cfg = self.vehicle, self.config
        arrows = []
        for which, rgba in (("estimated", ESTIMATED_RGBA), ("true", TRUE_RGBA)):
            f = self.force[which]
            if f is not None:
                end = p + R @ (cfg.force_scale * f)
                arrows.append(Arrow(which, tuple(float(v) for v in p), tuple(float(v) for v in end), rgba))
        return Frame(
            stamp_ns=self.stamp_ns,
            hull_position=tuple(float(v) for v in p),
            hull_orientation=quaternion_multiply(q, CYLINDER_ALONG_X),
            hull_size=(veh.diameter, veh.diameter, veh.length),
            module_positions=p + self.ports @ R.T,
            module_rgba=diverging_rgba(self.dynamic, cfg.pressure_scale),
            arrows=arrows,
            travelled=np.array(self._travelled).reshape(-1, 3),
            reference=np.array(self._reference).reshape(-1, 3),
            transforms=self.transforms(),
            flow_start=self._flow[0],
            flow_end=self._flow[1],
        )


def frames_reach(transforms: list[Transform], root: str) -> dict[str, bool]:
    """Whether each child frame of transforms reaches root through its parents (a tf tree check)."""
    parent = {t.child: t.parent for t in transforms}
    out = {}
    for child in parent:
        seen, f = set(), child
        while f in parent and f not in seen:
            seen.add(f)
            f = parent[f]
        out[child] = f == root
    return out
