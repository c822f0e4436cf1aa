"""Building vectors and matrices for one vehicle or a batch of N (scripts/study) with one line.

Elements are scalars (one vehicle) or (N,) arrays (a batch), never both kinds of non-scalar in one
call; the batch axis comes first in the result. np.array of the elements and one axis move is
several times cheaper than np.stack at one vehicle, where numpy's per-call overhead is the cost."""

from __future__ import annotations

import numpy as np


def stack_last(*xs) -> np.ndarray:
    """(k,) from k scalars, (N, k) from k (N,) arrays."""
    a = np.array(xs)
    return a if a.ndim == 1 else np.moveaxis(a, 0, -1)


def matrix(rows) -> np.ndarray:
    """(r, k) from rows of scalars, (N, r, k) from rows of (N,) arrays (all elements one shape)."""
    a = np.array(rows)
    return a if a.ndim == 2 else np.moveaxis(a, -1, 0)


def sin_cos(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(sin x, cos x) from t = tan(x / 2): sin = 2t / (1 + t^2), cos = (1 - t^2) / (1 + t^2).
    numpy's float64 tan is vectorised here and its sin and cos are not (1.3 against 5-12 ns per
    value, scripts/bench), so this is ~4x cheaper for both; the error is within 2.3e-16 of numpy's
    (test_batch). At x = pi (t = 1.6e16) it gives sin 1.2e-16 and cos -1, as it should."""
    t = np.tan(0.5 * x)
    t2 = t * t
    inv = 1.0 / (1.0 + t2)
    return 2.0 * t * inv, (1.0 - t2) * inv
