"""Lateral-line fusion: 18 differential pressures -> hydrodynamic wrench on the hull (letter Sec. III).

1. Hydrostatic removal: a module reads p_port - p_ref, which holds rho g (z_ref - z_port) of water
   column; that head is known from the geometry and attitude and is subtracted (letter Sec. II-B).
   Left in, it would integrate to the buoyancy, -rho g pi R^2 L upwards, and be fed to the thrusters.
   The head depends on roll and pitch (2 degrees of roll left unremoved put rho g V sin(2 deg), 5.5 N,
   into the sway force). With no attitude at all, the level head is removed and the covariance gets
   the head's error for an attitude of +-tilt_std on each axis (sigma points, so the second-order
   heave term is in it too).
2. First Fourier modes per station: at each axial station the valid ports are fitted with
   p(alpha) = a0 + a1 cos(alpha) + b1 sin(alpha) + a2 cos(2 alpha) + ... (as many modes as ports;
   six ports give modes 0..2 and cos 3 alpha exactly). A pair of ports at alpha = 0, pi gives a1 alone.
   With as many columns as valid ports the fit is exact, so the modules' variances do not enter it.
3. Axial function: a1(x) is fitted through all stations that observe it (a polynomial, weighted least
   squares with each station's a1 variance when it has fewer coefficients than stations), the letter's improvement over the linear
   ring-to-ring interpolation of [39] ("linear", kept for comparison). b1(x) is seen by the rings only
   and is interpolated linearly between them.
   The fit's truncation (the a1(x) it cannot follow) is model error, not noise: its size is
   estimated per sample from the difference d between this fit and a fit of two degrees more
   through all a1 stations (an embedded error estimate, as in Runge-Kutta pairs), as
   max(d^2 - var_noise(d), 0), and added to the sway-force and yaw-moment variances.
4. Eq. 12, with the force on the hull (our sign; the letter's tau_hyd is the reaction, eq. 6/7):
   F_y = -pi R int a1 dx, F_z = -pi R int b1 dx, M_y = pi R int x b1 dx, M_z = -pi R int x a1 dx.
   (The letter's Pi(x) lists +x b1 for pitch in its z-down frame; with z up the sign is as here.)

Every step is linear in the readings, so the whole estimate is wrench = W (p - p_hydrostatic), with W
built once per set of valid modules; its covariance is W diag(var) W^T.

estimate() takes one sample (18,) or a batch (N, 18) of vehicles (scripts/study) through the same
lines; each vehicle's W is kept from its last sample and rebuilt only when its valid set or
variances change. W is built in numpy (once per valid set); the per-sample arithmetic (input
checks, head, W x, covariance, truncation estimate) is one compiled kernel (`_fuse_rows`, numba)
that a batch runs row by row, so a vehicle in a batch gets the bits it gets alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numba
import numpy as np

from ll_description.core import kernels  # noqa: F401 (the kernels' cache: before any compiled function)
from ll_description.core.frames import up_in_body
from ll_description.core.kernels import kernel_array
from ll_description.core.physics import sensor_variance
from ll_description.core.settings import setting
from ll_description.core.vehicle import Vehicle
from ll_sensors.core.sensor_model import check_readings

AXIAL_FITS = {"linear": 1, "quadratic": 2, "cubic": 3, "quartic": 4}


@dataclass(frozen=True)
class FusionSettings:
    """The fusion's settings (fusion_node's parameters, the run configuration's fusion keys)."""

    axial_fit: str = setting(
        "quadratic", "fit of a1(x) along the hull ('linear': [39]'s ring-to-ring line)", choices=tuple(AXIAL_FITS)
    )


_STATION_TOL = 1e-6  # m: ports closer than this axially share a station
_UNOBSERVED = math.inf
DEFAULT_TILT_STD = math.radians(10.0)  # rad: attitude assumed when none is known (the letter's vehicle rolls +-10 deg)


class InsufficientModules(ValueError):
    """Too few valid modules are left to fit the first Fourier mode along the hull."""


class FusionResult(NamedTuple):  # a NamedTuple, not a frozen dataclass: 0.3 us to build, not 1.5 us
    wrench: np.ndarray  # (6,) [Fx, Fy, Fz, Mx, My, Mz] on the hull, base_link, N and N m
    covariance: (
        np.ndarray | None
    )  # (6, 6) (None when not asked for); inf on the diagonal where a component is not observed (Fx, Mx; Fz, My too
    #                         when too few ring modules are valid)
    n_valid: int  # modules used
    degree: int  # degree of the a1(x) fit actually used
    model_variance: np.ndarray | None = None  # (6,) the axial fit's truncation estimate in the diagonal
    #  In a batch every field has a leading axis N (model_variance zeros where no estimate exists).


def _fourier_columns(alpha: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Fourier basis at the given azimuths, as many independent columns as there are ports."""
    names = ["a0", "a1", "b1", "a2", "b2", "a3", "b3"]
    funcs = [
        np.ones_like(alpha),
        np.cos(alpha),
        np.sin(alpha),
        np.cos(2 * alpha),
        np.sin(2 * alpha),
        np.cos(3 * alpha),
        np.sin(3 * alpha),
    ]
    cols: list[np.ndarray] = []
    keep: list[str] = []
    for name, f in zip(names, funcs):
        if len(cols) == alpha.size:
            break
        trial = np.column_stack(cols + [f])
        if np.linalg.matrix_rank(trial, tol=1e-9) == len(cols) + 1:
            cols.append(f)
            keep.append(name)
    return np.column_stack(cols), keep


class LateralLineFusion:
    def __init__(
        self,
        vehicle: Vehicle,
        axial_fit: str = "quadratic",
        tilt_std: float = DEFAULT_TILT_STD,
        model_error: bool = True,
    ) -> None:
        if axial_fit not in AXIAL_FITS:
            raise ValueError(f"axial_fit must be one of {sorted(AXIAL_FITS)}, got '{axial_fit}'")
        if not (math.isfinite(tilt_std) and 0.0 <= tilt_std < 0.5 * math.pi):
            raise ValueError(f"tilt_std must be in [0, pi/2) rad, got {tilt_std}")
        self.vehicle = vehicle
        self.tilt_std = tilt_std
        self.model_error = model_error
        self.axial_fit = axial_fit
        self.n = vehicle.n_modules
        ports = vehicle.port_positions()
        ref = vehicle.reference_position()
        # Head of water between the reference and each port for a level vehicle (z up).
        self.hydrostatic = vehicle.rho * vehicle.g * (ref[2] - ports[:, 2])
        xs = vehicle.module_x
        order = np.argsort(xs, kind="stable")
        self._stations: list[np.ndarray] = []  # module indices per axial station, fore to aft sorted by x
        for i in order:
            if self._stations and abs(xs[self._stations[-1][0]] - xs[i]) < _STATION_TOL:
                self._stations[-1] = np.append(self._stations[-1], i)
            else:
                self._stations.append(np.array([i]))
        self._weights = lru_cache(maxsize=64)(self._build)
        self._entries = lru_cache(maxsize=64)(self._entry)
        self._fast: dict[bytes, dict] = {}  # _row's entries by the bytes of (valid, variance, unobservable_ok)
        # _estimate_one's packed row, modules used, degree and has_D by the bytes of the caller's own (valid,
        # variance, unobservable_ok)
        self._one: dict[bytes, tuple[np.ndarray, int, int, bool]] = {}
        self._stack: dict | None = None  # the last batch's W per vehicle (see _stacked_weights)
        self.default_variance = np.full(self.n, float(sensor_variance(vehicle.sensor)))
        self._default_var = self.default_variance[None]
        self._rho_g = vehicle.rho * vehicle.g
        self._rel = np.ascontiguousarray(ref - ports)  # (n, 3) reference minus port, base_link [m]
        self._level = self.hydrostatic[None]  # the kernels' inputs of one vehicle, made once
        self._level_att = np.zeros((1, 2))
        self._all_valid = np.ones((1, self.n), bool)
        # Head error of an unknown attitude: the level head minus the head at +-tilt_std per axis.
        self._head_errors = np.array(
            [
                self.hydrostatic_head(r, p) - self.hydrostatic
                for r, p in ((tilt_std, 0.0), (-tilt_std, 0.0), (0.0, tilt_std), (0.0, -tilt_std))
            ]
        )
        # _estimate_one's constants in one array: rel (n, 3), the level head (n,), the head errors (4, n), rho g
        self._const = np.concatenate([self._rel.ravel(), self.hydrostatic, self._head_errors.ravel(), [self._rho_g]])
        self._work = np.empty(_work_size(self.n, self._head_errors.shape[0]))
        self._valid_all = np.ones(self.n, bool)
        self._one_layout = {8: ((self.n,), (8,)), 1: ((self.n,), (1,))}
        self._default_key = {
            u: self._valid_all.tobytes() + self.default_variance.tobytes() + (b"1" if u else b"0")
            for u in (False, True)
        }
        # Load (or compile, the first time: docs/benchmarks.md) the kernels now, not at the first sample:
        # the general path's (its first call for a valid set), then the one-call path's (_estimate_one:
        # loaded at its first call, 26 ms here, which was the composed vehicle's second frame).
        for _ in range(2):
            self.estimate(self.hydrostatic, variance=self.default_variance, attitude=(0.0, 0.0))

    def hydrostatic_head(self, roll=0.0, pitch=0.0) -> np.ndarray:
        """rho g (z_ref - z_port) [Pa] in the water frame for the given attitude (level by default);
        roll and pitch may be (N,) arrays (a batch), giving (N, n)."""
        level = (np.asarray(roll) == 0.0) & (np.asarray(pitch) == 0.0)
        if np.all(level):
            return (
                np.broadcast_to(self.hydrostatic, np.shape(level) + (self.n,)) if np.ndim(level) else self.hydrostatic
            )
        v = self.vehicle
        ports, ref = v.port_positions(), v.reference_position()
        head = v.rho * v.g * (up_in_body(roll, pitch) @ (ref - ports).T)
        return np.where(level[..., None], self.hydrostatic, head)

    def weights(self, valid: np.ndarray | None = None, variance: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """W (6 x n) with wrench = W @ (readings - hydrostatic) for this set of valid modules and
        their variances (the sensor model's by default), and the degree of the a1(x) fit used."""
        return self._weights_and_unobserved(valid, self.default_variance if variance is None else variance)[:2]

    def _weights_and_unobserved(self, valid: np.ndarray | None, var: np.ndarray):
        return self._weights(*self._key(np.ones(self.n, bool) if valid is None else valid, var))

    @staticmethod
    def _key(valid: np.ndarray, var: np.ndarray) -> tuple[tuple[bool, ...], tuple[float, ...]]:
        """The cache key of a valid set and its variances (a dead module's variance does not enter)."""
        mask = tuple(bool(b) for b in valid)
        return mask, tuple(float(x) if m else 0.0 for x, m in zip(var, mask))

    def _build(self, mask: tuple[bool, ...], var: tuple[float, ...]):
        v = self.vehicle
        alpha_all = v.module_azimuth
        a1_rows, a1_x, b1_rows, b1_x = [], [], [], []
        var_m = np.array(var)
        for idx in self._stations:
            use = idx[np.array([mask[i] for i in idx])]
            if use.size < 2:
                continue
            basis, names = _fourier_columns(alpha_all[use])
            pinv = np.linalg.pinv(basis)
            x = float(v.module_x[use[0]])
            for name, rows, xs in (("a1", a1_rows, a1_x), ("b1", b1_rows, b1_x)):
                if name in names:
                    row = np.zeros(self.n)
                    row[use] = pinv[names.index(name)]
                    rows.append(row)
                    xs.append(x)
        if len(a1_x) < 2:
            raise InsufficientModules(
                f"only {len(a1_x)} axial station(s) observe the sway mode a1 with the valid modules "
                f"{[int(v.module_ids[i]) for i in range(self.n) if mask[i]]}; at least 2 are needed"
            )
        half = 0.5 * v.length
        if self.axial_fit == "linear":
            # [39]: a straight line through the ring stations (the two best-observed stations).
            ring = [j for j, x in enumerate(a1_x) if x in b1_x] or list(range(len(a1_x)))
            if len(ring) < 2:
                ring = [0, len(a1_x) - 1]
            sel = [ring[0], ring[-1]]
            A_rows, A_x, degree = [a1_rows[j] for j in sel], [a1_x[j] for j in sel], AXIAL_FITS["linear"]
        else:
            A_rows, A_x = a1_rows, a1_x
            degree = min(AXIAL_FITS[self.axial_fit], len(a1_x) - 1)
        P = np.array(A_rows)
        var_a1 = (P * P) @ var_m  # each station's a1 variance (stations share no module)
        w_a1 = 1.0 / var_a1 if np.all(var_a1 > 0) else None  # noise-free sensors: unweighted
        int_a1, int_xa1 = self._axial_functionals(np.array(A_x), degree, half, w_a1)
        # The embedded truncation estimate: a fit of two degrees more through all a1 stations
        # (unweighted: with at most degree + 3 stations it interpolates them, weights or not).
        P_all = np.array(a1_rows)
        ref_degree = min(degree + 2, len(a1_x) - 1)
        D = None
        if ref_degree > degree:
            g, h = self._axial_functionals(np.array(a1_x), ref_degree, half)
            D = np.zeros((6, self.n))
            D[1] = -math.pi * v.radius * (g @ P_all)
            D[5] = -math.pi * v.radius * (h @ P_all)
        F_y = -math.pi * v.radius * (int_a1 @ P)
        M_z = -math.pi * v.radius * (int_xa1 @ P)
        W = np.zeros((6, self.n))
        W[1], W[5] = F_y, M_z
        if D is not None:
            D = D - W  # (reference fit - this fit) rows for F_y and M_z; zero elsewhere
        # Heave needs b1 at one station at least, pitch its slope: two. A component the valid
        # modules do not observe is unobserved (infinite variance), not a confident zero.
        unobserved = {0, 3} | ({2, 4} if not b1_x else {4} if len(b1_x) < 2 else set())
        if b1_x:
            deg_b = min(1, len(b1_x) - 1)
            int_b1, int_xb1 = self._axial_functionals(np.array(b1_x), deg_b, half)
            Q = np.array(b1_rows)
            W[2] = -math.pi * v.radius * (int_b1 @ Q)
            W[4] = math.pi * v.radius * (int_xb1 @ Q) if 4 not in unobserved else 0.0
        return W, degree, frozenset(unobserved), D

    @staticmethod
    def _axial_functionals(
        xs: np.ndarray, degree: int, half: float, weight: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Row vectors g, h with int a(x) dx = g @ a_s and int x a(x) dx = h @ a_s over [-L/2, L/2],
        where a_s are the values at stations xs and a(x) is their (weighted) least-squares polynomial."""
        s = xs / half  # scaled station, in [-1, 1]
        V = np.vander(s, degree + 1, increasing=True)  # a(x) = sum c_k s^k
        if weight is None or V.shape[0] == V.shape[1]:
            fit = np.linalg.pinv(V)  # c = fit @ a_s (exact when as many stations as coefficients)
        else:
            sw = np.sqrt(weight / weight.max())
            fit = np.linalg.pinv(sw[:, None] * V) * sw  # c = (V^T Wt V)^-1 V^T Wt a_s
        k = np.arange(degree + 1)
        mom0 = np.where(k % 2 == 0, 2.0 / (k + 1), 0.0)  # int_{-1}^{1} s^k ds
        mom1 = np.where(k % 2 == 1, 2.0 / (k + 2), 0.0)  # int_{-1}^{1} s^(k+1) ds
        return half * (mom0 @ fit), half * half * (mom1 @ fit)

    def _entry(self, mask: tuple[bool, ...], var: tuple[float, ...], unobservable_ok: bool) -> dict:
        """One vehicle's row of the stack (see _stacked_weights), each array with a leading axis 1;
        cached per valid set and variances, as W is."""
        try:
            W, degree, unobserved, D = self._weights(mask, var)
        except InsufficientModules:
            if not unobservable_ok:
                raise
            W, degree, unobserved, D = np.zeros((6, self.n)), -1, frozenset(range(6)), None
        un = np.array([k in unobserved for k in range(6)])
        row = {
            "W": W,
            "D": np.zeros((6, self.n)) if D is None else D,
            "has_D": D is not None,
            "degree": degree,
            "seen": ~un[:, None] & ~un[None, :],  # covariance entries between observed components
            "unseen_diag": np.diag(np.where(un, _UNOBSERVED, 0.0)),  # inf on unobserved diagonals, else 0
        }
        return {**{k: np.asarray(v)[None] for k, v in row.items()}, "any_D": D is not None}

    def _row(self, mask: np.ndarray, var: np.ndarray, unobservable_ok: bool) -> dict:
        key = mask.tobytes() + var.tobytes() + (b"1" if unobservable_ok else b"0")
        row = self._fast.get(key)
        if row is None:
            if len(self._fast) >= 64:
                self._fast.clear()
            row = self._fast[key] = self._entries(*self._key(mask, var), unobservable_ok)
        return row

    def _stacked_weights(self, mask: np.ndarray, var: np.ndarray, unobservable_ok: bool) -> dict:
        """Per vehicle (rows of mask, var: (N, n)): _entry's arrays, stacked. One vehicle: from
        the cache of W per valid set; a batch: kept from the last call and rebuilt only for the rows
        whose valid set or variances changed."""
        N, n = mask.shape
        if N == 1:
            return self._row(mask[0], var[0], unobservable_ok)  # with "any_D", whether it has a D
        st = self._stack
        if st is None or st["mask"].shape != mask.shape:
            first = self._row(mask[0], var[0], unobservable_ok)  # the stack's fields, shapes and types
            st = self._stack = {k: np.zeros((N,) + v.shape[1:], v.dtype) for k, v in first.items() if k != "any_D"}
            st["mask"], st["var"] = np.zeros((N, n), bool), np.full((N, n), np.nan)  # every row built below
        changed = np.flatnonzero((st["mask"] != mask).any(1) | (st["var"] != var).any(1))
        for i in changed:
            for k, v in self._row(mask[i], var[i], unobservable_ok).items():
                if k != "any_D":
                    st[k][i] = v[0]
            st["mask"][i], st["var"][i] = mask[i], var[i]
        return st

    def estimate(
        self,
        readings: np.ndarray,
        valid: np.ndarray | None = None,
        variance: np.ndarray | None = None,
        hydrostatic: np.ndarray | None = None,
        attitude: tuple[float, float] | np.ndarray | None = (0.0, 0.0),
        unobservable_ok: bool = False,
        covariance: bool = True,
    ) -> FusionResult:
        """Wrench from one sample of all modules, (n,), or of a batch of vehicles, (N, n). Invalid
        modules (valid False) are left out; their readings may be NaN. attitude: (roll, pitch) [rad]
        of base_link ((N, 2) in a batch), whose head is removed; None: unknown, the level head is
        removed and its error for +-tilt_std is added to the covariance. `hydrostatic` gives the head
        itself instead. variance: per module [Pa^2], the sensor model's by default. Raises ValueError
        naming what is wrong with the input; InsufficientModules when the valid modules cannot observe
        the sway mode, unless unobservable_ok (a batch: that vehicle's wrench is zero and unobserved).
        covariance False: the wrench alone (covariance None), what a Monte Carlo of the controllers needs."""
        if hydrostatic is None:
            one = self._estimate_one(readings, valid, variance, attitude, unobservable_ok, covariance)
            if one is not None:
                return one
        return self._estimate(readings, valid, variance, hydrostatic, attitude, unobservable_ok, covariance)

    def _estimate(self, readings, valid, variance, hydrostatic, attitude, unobservable_ok, covariance) -> FusionResult:
        """estimate()'s general path: any shapes and types, one sample or a batch."""
        p = np.asarray(readings, dtype=float)
        if p.ndim not in (1, 2) or p.shape[-1] != self.n:
            raise ValueError(f"readings: expected {self.n} modules, got shape {p.shape}")
        single, shape0 = p.ndim == 1, p.shape
        p = p.reshape(-1, self.n)
        N = p.shape[0]
        if valid is None:
            mask = self._all_valid if N == 1 else np.ones(p.shape, bool)
        else:
            mask = np.asarray(valid, dtype=bool)
            if mask.shape != shape0:
                raise ValueError(f"valid: expected {self.n} flags per sample, got shape {mask.shape}")
            mask = mask.reshape(p.shape)
        if variance is None:
            var = self._default_var if N == 1 else np.broadcast_to(self.default_variance, p.shape)
        else:
            var = np.asarray(variance, dtype=float)
            if var.shape != shape0:
                raise ValueError(f"variance: expected {self.n} values per sample, got shape {var.shape}")
            var = var.reshape(p.shape)
        if hydrostatic is not None:
            head = np.asarray(hydrostatic, dtype=float).reshape(-1, self.n)
            att, mode = self._level_att if N == 1 else np.zeros((N, 2)), _HEAD_GIVEN
        elif attitude is None:
            head, att, mode = self._level, self._level_att if N == 1 else np.zeros((N, 2)), _HEAD_UNKNOWN
        else:
            att = np.asarray(attitude, dtype=float).reshape(-1, 2)
            if att.shape[0] != N:
                att = np.broadcast_to(att, (N, 2))
            head, mode = self._level, _HEAD_ATTITUDE
        # One array type for the kernels whatever the caller's (writable, C-contiguous): a read-only
        # input (the level attitude before the first IMU sample, a decoded cloud) would compile
        # another specialisation at the first such sample, in a running node (seen: a HIL start).
        p, var, att = kernel_array(p), kernel_array(var), kernel_array(att)
        mask = np.require(mask, np.bool_, ["C", "W"])
        # Clean rows (dead modules' readings and variances as 0) for the cache key and the kernel.
        pc, vc, used = np.empty(p.shape), np.empty(p.shape), np.empty(N, np.int64)
        status = _check_rows(p, mask, var, att, mode == _HEAD_ATTITUDE, pc, vc, used)
        if status != 0:
            self._raise_input_error(status, p, mask, var, valid is None, attitude)
        st = self._stacked_weights(mask, vc, unobservable_ok)
        want_model = self.model_error and (st["any_D"] if N == 1 else bool(st["has_D"].any()))
        wrench = np.empty((N, 6))
        cov = np.empty((N, 6, 6)) if covariance else np.empty((0, 6, 6))
        model_var = np.zeros((N, 6)) if covariance and want_model else np.empty((0, 6))
        _fuse_rows(
            pc, vc, head, att, mode, self._rel, self._rho_g,
            st["W"], st["D"], st["has_D"], st["seen"], st["unseen_diag"], self._head_errors,
            wrench, cov, model_var,
        )  # fmt: skip
        if not covariance:
            if single:
                return FusionResult(wrench[0], None, int(used[0]), int(st["degree"][0]))
            return FusionResult(wrench, None, used, st["degree"].copy())
        mv = model_var if want_model else None
        if single:
            mv = mv[0] if mv is not None and st["any_D"] else None
            return FusionResult(wrench[0], cov[0], int(used[0]), int(st["degree"][0]), mv)
        return FusionResult(wrench, cov, used, st["degree"].copy(), mv)

    def _estimate_one(self, readings, valid, variance, attitude, unobservable_ok: bool, covariance: bool):
        """estimate() of one sample in one kernel call (_estimate_one: the same _check_rows and
        _fuse_rows, the fusion's arrays packed), for inputs already in the kernels' types (float64
        and bool arrays of n, C-contiguous) whose valid set and variances a previous call has seen;
        None otherwise (estimate's general path then runs, and remembers the set for the next call)."""
        one = self._one_layout  # (shape, strides) of a C-contiguous (n,) array of 8- and 1-byte items
        p, mask, var = readings, self._valid_all if valid is None else valid, self.default_variance
        if type(p) is not np.ndarray or p.dtype is not _F64 or (p.shape, p.strides) != one[8]:
            return None
        if valid is not None and (
            type(mask) is not np.ndarray or mask.dtype is not _BOOL or (mask.shape, mask.strides) != one[1]
        ):
            return None
        if variance is not None:
            var = variance
            if type(var) is not np.ndarray or var.dtype is not _F64 or (var.shape, var.strides) != one[8]:
                return None
        if attitude is None:
            roll = pitch = 0.0
            mode = _HEAD_UNKNOWN
        else:
            try:
                roll, pitch = float(attitude[0]), float(attitude[1])
            except (TypeError, ValueError, IndexError):
                return None
            if len(attitude) != 2:
                return None
            mode = _HEAD_ATTITUDE
        if valid is None and variance is None:
            key = self._default_key[unobservable_ok]
        else:
            key = mask.tobytes() + var.tobytes() + (b"1" if unobservable_ok else b"0")
        entry = self._one.get(key)
        if entry is None:
            if len(self._one) >= 64:
                self._one.clear()
            res = None
            try:
                res = self._estimate(readings, valid, variance, None, attitude, unobservable_ok, covariance)
            finally:  # remembered only for input the general path accepted
                if res is not None:
                    row = self._row(mask, np.where(mask, var, 0.0), unobservable_ok)
                    # the packed row; the modules used, the degree and has_D (fixed by the valid set)
                    pack = _pack_row(row)
                    self._one[key] = (pack, int(np.count_nonzero(mask)), int(row["degree"][0]), bool(pack[-1]))
            return res
        pack, used, degree, has_D = entry
        want_model = has_D and covariance and self.model_error
        buf = np.empty((8, 6))  # wrench, covariance (6 rows), model variance: the result's views
        what = (2 if want_model else 1) if covariance else 0
        status = _estimate_one(p, mask, var, roll, pitch, mode, self._const, pack, what, buf, self._work)
        if status != 0:
            self._raise_input_error(status, p[None], mask[None], var[None], valid is None, attitude)
        if not covariance:
            return FusionResult(buf[0], None, used, degree)
        return FusionResult(buf[0], buf[1:7], used, degree, buf[7] if want_model else None)

    def _raise_input_error(self, status: int, p, mask, var, all_valid: bool, attitude) -> None:
        """The ValueError naming what _check_rows found wrong (the slow path, only on bad input)."""
        if status == 1:
            if all_valid:
                check_readings(p.ravel(), p.size)
            check_readings(p[mask], int(mask.sum()), "readings of valid modules")
        if status == 2:
            bad = mask & ~(np.isfinite(var) & (var >= 0))
            raise ValueError(f"variance: not a finite value >= 0 at module index {np.flatnonzero(bad.any(0)).tolist()}")
        raise ValueError(f"attitude: roll and pitch must be finite, got {attitude}")


_HEAD_GIVEN, _HEAD_ATTITUDE, _HEAD_UNKNOWN = 0, 1, 2  # how _fuse_rows gets each row's hydrostatic head
_F64, _BOOL = np.dtype(np.float64), np.dtype(np.bool_)  # numpy's dtype singletons (an `is` test)


def _pack_row(row: dict) -> np.ndarray:
    """One valid set's row of the stack (_entry) in one array, as _estimate_one reads it:
    W (6 n), D (6 n), seen (36, as 0/1), unseen_diag (36), has_D (last, as 0/1)."""
    return np.concatenate(
        [
            row["W"][0].ravel(),
            row["D"][0].ravel(),
            row["seen"][0].ravel().astype(float),
            row["unseen_diag"][0].ravel(),
            [1.0 if row["has_D"][0] else 0.0],
        ]
    )


# Without the runtime's reference counts: the scratch is the fusion's (`_work`; the GIL is held, so
# one call at a time), the output the caller's (docs/decisions.md, "Kernels without reference counts").
@numba.njit(cache=True, _nrt=False)
def _estimate_one(p, mask, var, roll, pitch, mode, const, pack, what, buf, work):
    """One sample (p, mask, var: (n,); the attitude roll, pitch) through _check_rows and
    _fuse_rows_work, with the fusion's constants (const: rel, the level head, the head errors, rho g)
    and the valid set's row (pack: _pack_row) as views. what: 0 the wrench, 1 and its covariance,
    2 and the model variance. buf (8, 6): the wrench, the covariance's 6 rows, the model variance.
    work: the scratch (_work_size). Returns _check_rows' status (0: done)."""
    n = p.size
    m = (const.size - 1) // n - 4  # the head errors' rows
    P, M, V = p.reshape((1, n)), mask.reshape((1, n)), var.reshape((1, n))
    pc, vc = work[:n].reshape((1, n)), work[n : 2 * n].reshape((1, n))
    x, A, used = work[2 * n : 3 * n], work[3 * n : 3 * n + 2].reshape((1, 2)), work[3 * n + 2 : 3 * n + 3]
    e = work[3 * n + 3 : 3 * n + 3 + 6 * m].reshape((m, 6))
    A[0, 0], A[0, 1] = roll, pitch
    status = _check_rows(P, M, V, A, mode == _HEAD_ATTITUDE, pc, vc, used)
    if status != 0:
        return status
    rel = const[: 3 * n].reshape((n, 3))
    level = const[3 * n : 4 * n].reshape((1, n))
    head_errors = const[4 * n : (4 + m) * n].reshape((m, n))
    rho_g = const[const.size - 1]
    k = 12 * n
    W, D = pack[: 6 * n].reshape((1, 6, n)), pack[6 * n : k].reshape((1, 6, n))
    seen, unseen = pack[k : k + 36].reshape((1, 6, 6)), pack[k + 36 : k + 72].reshape((1, 6, 6))
    has_D = pack[k + 72 : k + 73]
    b = buf.reshape(48)
    cov = b[6:42].reshape((1, 6, 6)) if what > 0 else b[:0].reshape((0, 6, 6))
    model_var = b[42:48].reshape((1, 6)) if what > 1 else b[:0].reshape((0, 6))
    for i in range(model_var.size):
        b[42 + i] = 0.0
    _fuse_rows_work(pc, vc, level, A, mode, rel, rho_g, W, D, has_D, seen, unseen, head_errors,
                    b[:6].reshape((1, 6)), cov, model_var, x, e)  # fmt: skip
    return 0


def _work_size(n: int, head_errors: int) -> int:
    """_estimate_one's scratch: pc, vc, x (n each), the attitude (2), the count used, e (rows x 6)."""
    return 3 * n + 3 + 6 * head_errors


@numba.njit(cache=True)
def _check_rows(p, mask, var, att, check_att, pc, vc, used):
    """Copy the valid modules' readings and variances into pc, vc (dead modules: 0, their W columns
    are 0 anyway) and count each row's valid modules into used. Returns 0, or what is wrong: 1 a non-finite reading of a valid module, 2 a
    variance that is not finite and >= 0, 3 a non-finite attitude."""
    N, n = p.shape
    one_var = var.shape[0] == 1
    for r in range(N):
        if check_att and not (np.isfinite(att[r, 0]) and np.isfinite(att[r, 1])):
            return 3
        used[r] = 0
        for i in range(n):
            if mask[r, i]:
                used[r] += 1
                if not np.isfinite(p[r, i]):
                    return 1
                v = var[0, i] if one_var else var[r, i]
                if not (np.isfinite(v) and v >= 0.0):
                    return 2
                pc[r, i], vc[r, i] = p[r, i], v
            else:
                pc[r, i], vc[r, i] = 0.0, 0.0
    return 0


@numba.njit(cache=True)
def _fuse_rows(p, var, head, att, mode, rel, rho_g, W, D, has_D, seen, unseen_diag, head_errors,
               wrench, cov, model_var):  # fmt: skip
    """Per row (vehicle): x = p - head; wrench = W x; if cov has rows, cov = W diag(var) W', plus
    the truncation estimate max(d^2 - var(d), 0) on the diagonal (d = D x; into model_var when it
    has rows), plus half the outer products of the head errors at +-tilt_std when the attitude is
    unknown; unobserved components: inf on the diagonal, 0 off it. mode: the head given (head's
    rows, or its one row for all), computed from the attitude rho g (up . rel) (level: head's
    row), or unknown (head's row, the level head)."""
    _fuse_rows_work(p, var, head, att, mode, rel, rho_g, W, D, has_D, seen, unseen_diag, head_errors, wrench, cov,
                    model_var, np.empty(p.shape[1]), np.empty((head_errors.shape[0], 6)))  # fmt: skip


# Without the runtime's reference counts (no allocation: the scratch is the caller's), as the sim's
# kernels (docs/decisions.md, "Kernels without reference counts").
@numba.njit(cache=True, _nrt=False)
def _fuse_rows_work(p, var, head, att, mode, rel, rho_g, W, D, has_D, seen, unseen_diag, head_errors,
                    wrench, cov, model_var, x, e):  # fmt: skip
    """_fuse_rows with its scratch: x (n,), e (head_errors' rows, 6)."""
    N, n = p.shape
    for r in range(N):
        if mode == 1 and not (att[r, 0] == 0.0 and att[r, 1] == 0.0):
            cr, sr = np.cos(att[r, 0]), np.sin(att[r, 0])
            cp, sp = np.cos(att[r, 1]), np.sin(att[r, 1])
            ux, uy, uz = -sp, sr * cp, cr * cp  # the world's up in base_link (frames.up_in_body)
            for i in range(n):
                x[i] = p[r, i] - rho_g * (ux * rel[i, 0] + uy * rel[i, 1] + uz * rel[i, 2])
        else:
            hr = head[r] if head.shape[0] == N else head[0]
            for i in range(n):
                x[i] = p[r, i] - hr[i]
        Wr = W[r]
        for a in range(6):
            s = 0.0
            for i in range(n):
                s += Wr[a, i] * x[i]
            wrench[r, a] = s
        if cov.shape[0] == 0:
            continue
        for a in range(6):
            for b in range(a, 6):
                s = 0.0
                for i in range(n):
                    s += Wr[a, i] * var[r, i] * Wr[b, i]
                cov[r, a, b] = s
                cov[r, b, a] = s
        if model_var.shape[0] and has_D[r]:
            Dr = D[r]
            for a in range(6):
                d, vd = 0.0, 0.0
                for i in range(n):
                    d += Dr[a, i] * x[i]
                    vd += Dr[a, i] * Dr[a, i] * var[r, i]
                mv = max(d * d - vd, 0.0)
                model_var[r, a] = mv
                cov[r, a, a] += mv
        if mode == 2:
            m = head_errors.shape[0]
            for k in range(m):
                for a in range(6):
                    s = 0.0
                    for i in range(n):
                        s += head_errors[k, i] * Wr[a, i]
                    e[k, a] = s
            for a in range(6):
                for b in range(6):
                    s = 0.0
                    for k in range(m):
                        s += e[k, a] * e[k, b]
                    cov[r, a, b] += 0.5 * s
        for a in range(6):
            for b in range(6):
                if not seen[r, a, b]:
                    cov[r, a, b] = unseen_diag[r, a, b]
