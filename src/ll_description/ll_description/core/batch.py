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
