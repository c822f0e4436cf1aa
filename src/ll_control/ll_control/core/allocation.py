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
    thrust: np.ndarray  # (n,) N
    achieved: np.ndarray  # (3,) B @ thrust
    saturated: bool  # some thruster at a limit while the wrench is not met


class ThrusterAllocator:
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
        self.iterations = 0  # active-set iterations of the last solve (0: the warm start held)
        self._active = np.zeros(n, dtype=np.int8)
        self._affine: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def solve(self, tau: np.ndarray) -> Allocation:
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (self.B.shape[0],) or not np.all(np.isfinite(tau)):
            raise ValueError(f"allocation: wrench must be {self.B.shape[0]} finite values, got {tau!r}")
        lo, hi = self.lower, self.upper
        g = -self.WB.T @ (self.w * tau)
        # Warm start: the active set of the last call is usually still the right one.
        at = self._active.copy()
        u = self._solve_free(at, g)
        self.iterations = 0
        if not ((u >= lo - 1e-12).all() and (u <= hi + 1e-12).all() and self._kkt_ok(at, u, g)):
            at = np.zeros(g.size, dtype=np.int8)
            u = self._active_set(at, g)
        self._active = at
        achieved = self.B @ u
        saturated = bool(np.abs(achieved - tau).max() > 1e-6 * (1.0 + np.abs(tau).max()))
        return Allocation(u, achieved, saturated)

    def _solve_free(self, at: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Minimiser over the free variables with the others fixed at their bounds: u = G g + c,
        with G and c computed once per active set (at most 3^n of them, a handful in practice)."""
        key = at.tobytes()
        affine = self._affine.get(key)
        if affine is None:
            n = at.size
            fixed_u = np.where(at < 0, self.lower, np.where(at > 0, self.upper, 0.0))
            free = at == 0
            G = np.zeros((n, n))
            c = fixed_u.copy()
            if free.any():
                H = self.H
                inv = np.linalg.inv(H[np.ix_(free, free)])
                G[np.ix_(free, free)] = -inv
                c[free] = -inv @ (H[np.ix_(free, ~free)] @ fixed_u[~free])
            affine = self._affine[key] = (G, c)
        return affine[0] @ g + affine[1]

    def _kkt_ok(self, at: np.ndarray, u: np.ndarray, g: np.ndarray) -> bool:
        grad = self.H @ u + g
        # At a lower bound the gradient must be >= 0, at an upper bound <= 0.
        return bool((np.where(at < 0, -grad, np.where(at > 0, grad, 0.0)) <= 1e-12).all())

    def _active_set(self, at: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Primal active-set iterations from the clipped unconstrained minimiser; updates at."""
        lo, hi = self.lower, self.upper
        u = np.clip(np.linalg.solve(self.H, -g), lo, hi)
        at[u <= lo] = -1
        at[u >= hi] = 1
        for k in range(self.max_iter):
            self.iterations = k + 1
            target = self._solve_free(at, g)
            target[at != 0] = u[at != 0]
            step = target - u
            ratio, block = 1.0, -1
            for i in np.flatnonzero(at == 0):  # longest feasible step towards target
                if target[i] < lo[i]:
                    r = (lo[i] - u[i]) / step[i]
                elif target[i] > hi[i]:
                    r = (hi[i] - u[i]) / step[i]
                else:
                    continue
                if r < ratio:
                    ratio, block = r, i
            u = u + ratio * step
            if block >= 0:
                at[block] = -1 if target[block] < lo[block] else 1
                u[block] = lo[block] if at[block] < 0 else hi[block]
                continue
            grad = self.H @ u + g
            viol = np.where(at < 0, -grad, np.where(at > 0, grad, 0.0))
            worst = int(np.argmax(viol))
            if viol[worst] <= 1e-12:
                return u
            at[worst] = 0
        raise RuntimeError("thruster allocation did not converge")  # cannot happen for a convex QP
