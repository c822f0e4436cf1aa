"""The compiled kernels' cache (numba, `cache=True`), made to follow every kernel source.

numba keys a cached function on its own file only, but our kernels inline kernels of other files
(the simulator's sample inlines the hull model, eq. 17 and the drag law from three modules): an
edit to hydro.py would leave the simulator running its old, cached copy, silently. So every kernel
module imports this one before it compiles anything, and the cache locator below stamps a cached
function with the digest of all KERNEL_MODULES' sources: any edit to any of them recompiles every
kernel once (about 20 s here, then cached; docs/decisions.md "Compiled kernels").
test_kernels checks that every module defining a kernel is listed."""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import math

import numba
import numpy as np
from numba.core import caching

KERNEL_MODULES = (
    "ll_description.core.frames",  # wrap_angle, compiled by the laws
    "ll_description.core.kernels",
    "ll_description.core.physics",
    "ll_description.core.elementary",
    "ll_sim.core.flow",
    "ll_sim.core.gridded",
    "ll_sim.core.hydro",
    "ll_sim.core.dynamics",
    "ll_sim.core.simulator",
    "ll_control.core.allocation",
    "ll_control.core.controllers",
    "ll_fusion.core.fusion",
    "ll_sensors.core.sensor_model",
    "ll_sensors.core.cloud",  # the fusion's per-module checks (match_modules)
    "ll_control.core.trajectory",  # sine_sway, compiled by the offline loop
    "ll_experiment.compiled_loop",  # the offline loop: not installed on a vehicle without the experiment tools
)


@functools.cache
def sources_digest() -> bytes:
    """sha256 of the sources of KERNEL_MODULES, in order (once per process)."""
    h = hashlib.sha256()
    for name in KERNEL_MODULES:
        try:
            spec = importlib.util.find_spec(name)
        except ModuleNotFoundError:  # its package is not installed here (a vehicle without ll_experiment)
            spec = None
        if spec is None or spec.origin is None:
            h.update(name.encode() + b"\0absent")  # nothing here can inline a module that is not installed
            continue
        with open(spec.origin, "rb") as f:
            h.update(name.encode() + b"\0" + f.read())
    return h.digest()


class _Stamped:
    """A locator whose source stamp is the digest of all kernel sources, for our modules only."""

    def get_source_stamp(self):
        return sources_digest()

    @classmethod
    def from_function(cls, py_func, py_file):
        if getattr(py_func, "__module__", None) not in KERNEL_MODULES:
            return None
        return super().from_function(py_func, py_file)


class InTreeKernelLocator(_Stamped, caching.InTreeCacheLocator):
    """__pycache__ beside the module (in the install tree for the nodes)."""


class UserWideKernelLocator(_Stamped, caching.UserWideCacheLocator):
    """The user's cache directory, where __pycache__ is not writable."""


for _cls in (UserWideKernelLocator, InTreeKernelLocator):
    if _cls not in caching.CacheImpl._locator_classes:
        caching.CacheImpl._locator_classes.insert(0, _cls)


def ufunc(f):
    """numba.vectorize(cache=True) of a scalar kernel: a compiled ufunc, compiled at its first call.
    Under NUMBA_DISABLE_JIT (scripts/mutation runs the tests so) numba.vectorize would still compile,
    and fail on the kernels it calls, which are then plain Python: np.vectorize of the same function."""
    if numba.config.DISABLE_JIT:
        return np.vectorize(f, otypes=[float])
    return numba.vectorize(cache=True)(f)


def all_finite(a) -> bool:
    """Whether every value of a float array (or a sequence of floats) is finite (np.all(np.isfinite(a)),
    True for no values): math.isfinite over the values, 0.3 us for three of them against 3.3 us for
    numpy's two dispatches (the vehicle's per-frame path checks six small arrays; docs/benchmarks.md)."""
    if isinstance(a, np.ndarray):
        a = (a if a.ndim == 1 else a.ravel()).tolist()
    return all(map(math.isfinite, a))


def kernel_array(a, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """a as a writable C-contiguous float64 array (broadcast to `shape` first): numba compiles one
    specialisation per array type, and a read-only view (np.broadcast_to's) is another type, which
    would compile again at the first real call after the load at construction."""
    a = np.asarray(a, dtype=float)
    if shape is not None and a.shape != shape:
        # (3,) -> (1, 3) is a view; any other broadcast repeats values (copied below)
        leading_ones = a.shape == shape[len(shape) - a.ndim :] and math.prod(shape) == a.size
        a = a.reshape(shape) if leading_ones else np.broadcast_to(a, shape)
    if a.flags.writeable and a.flags.c_contiguous:
        return a
    return np.array(a, dtype=float, order="C")
