"""Thruster allocation: body wrench [X, Y, N] -> thrust of each thruster within its limits.

Solves   min ||Wt (B u - tau)||^2 + lam ||u||^2   s.t.  u_min <= u <= u_max
exactly with a primal active-set method (a strictly convex QP with box constraints, at most a few
iterations for five thrusters). lam is tiny: it only picks the least-effort solution among the exact
ones (e.g. never both VRTs of a pair pushing against each other) and leaves a feasible wrench met to
about 1e-8 N. scipy.optimize.lsq_linear solves the same problem; it is the test oracle, not the
runtime solver, because it costs ~35x more per call (scripts/bench prints both).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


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
        # u = G g + c per active set, indexed by its base-3 code (3^n sets, computed when first met)
        self._pow3 = 3 ** np.arange(n)
        self._G = np.zeros((3**n, n, n))
        self._c = np.zeros((3**n, n))
        self._known = np.zeros(3**n, bool)

    def solve(self, tau: np.ndarray) -> Allocation:
        tau = np.asarray(tau, dtype=float)
        m = self.B.shape[0]
        if tau.shape[-1:] != (m,) or tau.ndim > 2 or not np.all(np.isfinite(tau)):
            raise ValueError(f"allocation: wrench must be {m} finite values (or N rows of them), got {tau!r}")
        single = tau.ndim == 1
        T = tau.reshape(-1, m)
        lo, hi = self.lower, self.upper
        g = -(T * self.w) @ self.WB
        # Warm start: the active set of the last call is usually still the right one.
        if self._active.shape[0] != T.shape[0]:
            self._active = np.zeros((T.shape[0], g.shape[1]), dtype=np.int8)
        at = self._active.copy()
        u = self._solve_free(at, g)
        iterations = np.zeros(T.shape[0], dtype=int)
        held = (u >= lo - 1e-12).all(1) & (u <= hi + 1e-12).all(1) & self._kkt_ok(at, u, g)
        cold = np.flatnonzero(~held)
        if cold.size:
            at_c = np.zeros((cold.size, g.shape[1]), dtype=np.int8)
            u[cold], iterations[cold] = self._active_set(at_c, g[cold])
            at[cold] = at_c
        self._active = at
        achieved = u @ self.B.T
        saturated = np.abs(achieved - T).max(1) > 1e-6 * (1.0 + np.abs(T).max(1))
        if single:
            self.iterations = int(iterations[0])
            return Allocation(u[0], achieved[0], bool(saturated[0]))
        self.iterations = iterations
        return Allocation(u, achieved, saturated)

    def _solve_free(self, at: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Minimiser over the free variables with the others fixed at their bounds, per row of at:
        u = G g + c, with G and c computed once per active set (at most 3^n of them, a handful in practice)."""
        codes = (at.astype(np.int64) + 1) @ self._pow3
        new = ~self._known[codes]
        for code in np.unique(codes[new]) if new.any() else ():
            row = at[np.flatnonzero(codes == code)[0]]
            n = row.size
            fixed_u = np.where(row < 0, self.lower, np.where(row > 0, self.upper, 0.0))
            free = row == 0
            G = np.zeros((n, n))
            c = fixed_u.copy()
            if free.any():
                H = self.H
                inv = np.linalg.inv(H[np.ix_(free, free)])
                G[np.ix_(free, free)] = -inv
                c[free] = -inv @ (H[np.ix_(free, ~free)] @ fixed_u[~free])
            self._G[code], self._c[code], self._known[code] = G, c, True
        return (self._G[codes] @ g[:, :, None])[:, :, 0] + self._c[codes]

    def _violation(self, at: np.ndarray, u: np.ndarray, g: np.ndarray) -> np.ndarray:
        grad = u @ self.H + g  # H is symmetric
        # At a lower bound the gradient must be >= 0, at an upper bound <= 0.
        return np.where(at < 0, -grad, np.where(at > 0, grad, 0.0))

    def _kkt_ok(self, at: np.ndarray, u: np.ndarray, g: np.ndarray) -> np.ndarray:
        return (self._violation(at, u, g) <= 1e-12).all(1)

    def _active_set(self, at: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Primal active-set iterations from the clipped unconstrained minimiser, one row per
        vehicle; updates at. Returns (u, iterations per row)."""
        lo, hi = self.lower, self.upper
        u = np.clip(np.linalg.solve(self.H, -g.T).T, lo, hi)
        at[u <= lo] = -1
        at[u >= hi] = 1
        iterations = np.zeros(g.shape[0], dtype=int)
        todo = np.arange(g.shape[0])
        for k in range(self.max_iter):
            if not todo.size:
                return u, iterations
            iterations[todo] = k + 1
            A, U, G = at[todo], u[todo], g[todo]
            target = self._solve_free(A, G)
            fixed = A != 0
            target[fixed] = U[fixed]
            step = target - U
            # longest feasible step towards target: the first free component to meet its bound
            below, above = ~fixed & (target < lo), ~fixed & (target > hi)
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.where(below, (lo - U) / step, np.where(above, (hi - U) / step, np.inf))
            block = np.argmin(r, 1)
            rmin = r[np.arange(r.shape[0]), block]
            blocked = rmin < 1.0
            ratio = np.where(blocked, rmin, 1.0)
            U = U + ratio[:, None] * step
            rows = np.flatnonzero(blocked)
            b = block[rows]
            low = target[rows, b] < lo[b]
            A[rows, b] = np.where(low, -1, 1)
            U[rows, b] = np.where(low, lo[b], hi[b])
            # unblocked: optimal on this active set; release the worst violated bound, or done
            free_rows = np.flatnonzero(~blocked)
            viol = self._violation(A[free_rows], U[free_rows], G[free_rows])
            worst = np.argmax(viol, 1)
            release = viol[np.arange(free_rows.size), worst] > 1e-12
            A[free_rows[release], worst[release]] = 0
            at[todo], u[todo] = A, U
            todo = todo[blocked | np.isin(np.arange(todo.size), free_rows[release])]
        if todo.size:
            raise RuntimeError("thruster allocation did not converge")  # cannot happen for a convex QP
        return u, iterations
