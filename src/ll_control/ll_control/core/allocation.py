"""Thruster allocation: body wrench [X, Y, N] -> thrust of each thruster within its limits.

Solves   min ||Wt (B u - tau)||^2 + lam ||u||^2   s.t.  u_min <= u <= u_max
exactly with a primal active-set method (a strictly convex QP with box constraints, at most a few
iterations for five thrusters), compiled (numba, `_solve_one`: one vehicle; a batch loops it over
its vehicles, so a vehicle in a batch gets the same bits as alone). lam is tiny: it only picks the least-effort solution among the exact
ones (e.g. never both VRTs of a pair pushing against each other) and leaves a feasible wrench met to
about 1e-8 N. scipy.optimize.lsq_linear solves the same problem; it is the test oracle, not the
runtime solver, because it costs ~35x more per call (scripts/bench prints both).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from ll_description.core import kernels  # noqa: F401 (the kernels' cache: before any compiled function)
from ll_description.core.physics import thrust_wrench

_TOL = 1e-12  # bound and KKT tolerance of the active-set method


class Allocation(NamedTuple):
    thrust: np.ndarray  # (n,) N  ((N, n) in a batch)
    achieved: np.ndarray  # (3,) B @ thrust
    saturated: bool  # some thruster at a limit while the wrench is not met ((N,) flags in a batch)


class ThrusterAllocator:
    """One wrench (3,) or a batch (N, 3) of vehicles: each vehicle's solve is the same active-set
    method, the vehicles of a batch advance through its iterations in lock step (a vehicle that
    has converged drops out), each with its own warm start."""

    def __init__(
        self,
        B: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        weights: np.ndarray | None = None,
        regularization: float = 1e-9,
    ) -> None:
        self.B = np.asarray(B, dtype=float)
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        n = self.B.shape[1]
        if self.lower.shape != (n,) or self.upper.shape != (n,) or np.any(self.lower >= self.upper):
            raise ValueError("thruster limits must be n pairs with min < max")
        w = np.ones(self.B.shape[0]) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (self.B.shape[0],) or np.any(w <= 0):
            raise ValueError("wrench weights must be positive, one per wrench component")
        self.WB = w[:, None] * self.B
        self.w = w
        self.H = self.WB.T @ self.WB + regularization * np.eye(n)
        self.max_iter = 10 * n + 10
        self.iterations: int | np.ndarray = 0  # active-set iterations of the last solve (0: the warm start held)
        self._active = np.zeros((1, n), dtype=np.int8)  # per vehicle: -1 at lower, +1 at upper, 0 free
        self._its = np.zeros(1, dtype=np.int64)
        # Load (or compile, the first time) the kernels now, not at the first call: a solve of zero
        # through solve's own path, then the warm start and the count put back as they were.
        before = self._active.copy(), self._its.copy(), self.iterations
        self.solve(np.zeros(self.B.shape[0]))
        self._active, self._its, self.iterations = before

    def solve(self, tau: np.ndarray) -> Allocation:
        T = np.asarray(tau, dtype=float)
        single = T.ndim == 1
        if single:
            T = T[None]
        m, n = self.B.shape
        if T.ndim != 2 or T.shape[1] != m:
            raise ValueError(f"allocation: wrench must be {m} finite values (or N rows of them), got {tau!r}")
        N = T.shape[0]
        if self._active.shape[0] != N:
            self._active = np.zeros((N, n), dtype=np.int8)
            self._its = np.zeros(N, dtype=np.int64)
        u = np.empty((N, n))
        status = _solve_rows(
            self.H, self.WB, self.w, T, self.lower, self.upper, self._active, self.max_iter, u, self._its
        )
        if status == 0:
            raise ValueError(f"allocation: wrench must be {m} finite values (or N rows of them), got {tau!r}")
        if status < 0:
            raise RuntimeError("thruster allocation did not converge")  # cannot happen for a convex QP
        achieved, saturated = np.empty((N, m)), np.empty(N, np.bool_)
        _achieved_rows(self.B, u, T, achieved, saturated)
        if single:
            self.iterations = int(self._its[0])
            return Allocation(u[0], achieved[0], bool(saturated[0]))
        self.iterations = self._its.copy()
        return Allocation(u, achieved, saturated)


@numba.njit(cache=True, inline="always")
def _free_minimiser(H, g, lo, hi, at, out, idx, L, rhs):
    """The minimiser of 1/2 u'Hu + g'u over the free variables (at == 0) with the others at their
    bounds (-1 lower, +1 upper), by a Cholesky factorisation of H's free block (H is SPD). Scratch:
    idx (n,) int, L (n, n) (its lower triangle of the free block, each entry written before read),
    rhs (n,)."""
    n = g.size
    k = 0
    for i in range(n):
        if at[i] < 0:
            out[i] = lo[i]
        elif at[i] > 0:
            out[i] = hi[i]
        else:
            idx[k] = i
            k += 1
    if k == 0:
        return
    for a in range(k):
        i = idx[a]
        r = -g[i]
        for j in range(n):
            if at[j] != 0:
                r -= H[i, j] * out[j]
        rhs[a] = r
        for b in range(a + 1):
            s = H[i, idx[b]]
            for c in range(b):
                s -= L[a, c] * L[b, c]
            if a == b:
                L[a, a] = np.sqrt(s)
            else:
                L[a, b] = s / L[b, b]
    for a in range(k):  # L y = rhs
        s = rhs[a]
        for c in range(a):
            s -= L[a, c] * rhs[c]
        rhs[a] = s / L[a, a]
    for a in range(k - 1, -1, -1):  # L' x = y
        s = rhs[a]
        for c in range(a + 1, k):
            s -= L[c, a] * rhs[c]
        rhs[a] = s / L[a, a]
    for a in range(k):
        out[idx[a]] = rhs[a]


@numba.njit(cache=True)
def _worst_violation(H, g, at, u):
    """(index, size) of the most violated sign condition of the bounds' multipliers: at a lower
    bound the gradient H u + g must be >= 0, at an upper bound <= 0."""
    n = g.size
    worst, size = 0, -np.inf
    for i in range(n):
        grad = g[i]
        for j in range(n):
            grad += u[j] * H[j, i]
        v = -grad if at[i] < 0 else (grad if at[i] > 0 else 0.0)
        if v > size:
            worst, size = i, v
    return worst, size


@numba.njit(cache=True, inline="always")
def _solve_one(H, g, lo, hi, at, u, max_iter, target, idx, L, rhs):
    """One vehicle's box-constrained QP min 1/2 u'Hu + g'u, lo <= u <= hi, into u; `at` holds the
    last call's active set (the warm start) and is updated. Returns the active-set iterations
    (0: the warm start held), or -1 if it did not converge. Scratch: target (n,), and
    _free_minimiser's."""
    n = g.size
    _free_minimiser(H, g, lo, hi, at, u, idx, L, rhs)
    inside = True
    for i in range(n):
        if u[i] < lo[i] - _TOL or u[i] > hi[i] + _TOL:
            inside = False
    if inside and _worst_violation(H, g, at, u)[1] <= _TOL:
        return 0
    # Cold: from the clipped unconstrained minimiser.
    for i in range(n):
        at[i] = 0
    _free_minimiser(H, g, lo, hi, at, u, idx, L, rhs)
    for i in range(n):
        if u[i] <= lo[i]:
            u[i], at[i] = lo[i], -1
        elif u[i] >= hi[i]:
            u[i], at[i] = hi[i], 1
    for it in range(max_iter):
        _free_minimiser(H, g, lo, hi, at, target, idx, L, rhs)
        # longest feasible step towards target: the first free component to meet its bound
        block, rmin = -1, np.inf
        for i in range(n):
            if at[i] != 0:
                target[i] = u[i]
                continue
            step = target[i] - u[i]
            if target[i] < lo[i]:
                r = (lo[i] - u[i]) / step
            elif target[i] > hi[i]:
                r = (hi[i] - u[i]) / step
            else:
                continue
            if r < rmin:
                block, rmin = i, r
        if block >= 0 and rmin < 1.0:
            for i in range(n):
                u[i] = u[i] + rmin * (target[i] - u[i])
            if target[block] < lo[block]:
                at[block], u[block] = -1, lo[block]
            else:
                at[block], u[block] = 1, hi[block]
            continue
        for i in range(n):
            u[i] = target[i]
        # optimal on this active set: release the worst violated bound, or done
        worst, size = _worst_violation(H, g, at, u)
        if size <= _TOL:
            return it + 1
        at[worst] = 0
    return -1


@numba.njit(cache=True)
def _solve_rows(H, WB, w, T, lo, hi, active, max_iter, u, its):
    """Each row of T (a vehicle's wrench request) through _solve_one, with its own warm start.
    Returns 1, 0 when T holds a non-finite value (nothing solved), or -1 when a solve did not converge."""
    n = WB.shape[1]
    work, idx = np.empty(solve_work_size(n)), np.empty(n, np.int64)
    return _solve_rows_work(H, WB, w, T, lo, hi, active, max_iter, u, its, work, idx)


@numba.njit(cache=True, inline="always")
def solve_work_size(n):
    """The length of _solve_rows_work's float scratch for n thrusters (g, target, L, rhs)."""
    return 3 * n + n * n


# Without the runtime's reference counts (no allocation: the scratch is the caller's), as the sim's
# kernels (docs/decisions.md, "Kernels without reference counts").
@numba.njit(cache=True, _nrt=False)
def _solve_rows_work(H, WB, w, T, lo, hi, active, max_iter, u, its, work, idx):
    """_solve_rows with its scratch: work (solve_work_size(n),), idx (n,) int."""
    m, n = WB.shape
    for r in range(T.shape[0]):
        for i in range(m):
            if not np.isfinite(T[r, i]):
                return 0
    g, target, rhs = work[0:n], work[n : 2 * n], work[2 * n : 3 * n]
    L = work[3 * n : 3 * n + n * n].reshape((n, n))
    for r in range(T.shape[0]):
        for j in range(n):  # g = -(W tau)' W B
            s = 0.0
            for i in range(m):
                s -= T[r, i] * w[i] * WB[i, j]
            g[j] = s
        its[r] = _solve_one(H, g, lo, hi, active[r], u[r], max_iter, target, idx, L, rhs)
        if its[r] < 0:
            return -1
    return 1


@numba.njit(cache=True)
def _achieved_rows(B, u, T, achieved, saturated):
    """achieved = B u per row, and saturated where it misses T by more than rounding
    (1e-6 (1 + |tau|_inf)). One definition of B u: the report's (applied_wrench) is this one."""
    m = B.shape[0]
    for r in range(u.shape[0]):
        thrust_wrench(B, u[r], achieved[r])
        miss, big = 0.0, 0.0
        for i in range(m):
            if T.shape[0]:
                miss = max(miss, abs(achieved[r, i] - T[r, i]))
                big = max(big, abs(T[r, i]))
        saturated[r] = miss > 1e-6 * (1.0 + big)


def applied_wrench(B: np.ndarray, thrust: np.ndarray) -> np.ndarray:
    """The body wrench [X, Y, N] of one thrust vector, as the allocator computes `achieved`."""
    u = np.ascontiguousarray(thrust, dtype=float).reshape(1, -1)
    out = np.empty((1, B.shape[0]))
    _achieved_rows(np.ascontiguousarray(B, dtype=float), u, np.empty((0, B.shape[0])), out, np.empty(1, np.bool_))
    return out[0]
