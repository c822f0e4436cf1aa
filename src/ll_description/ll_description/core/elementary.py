"""sincos and cbrt for the kernels' inner loops, in plain arithmetic that numba inlines (and, in a
loop over the hull's stations, vectorises), where the C library's are calls: the double gyre's
sin and cos at every station of every RK4 stage and the drag law's cube root were half of a study
run (docs/decisions.md, "sincos and cbrt in the kernels"). Both are the published algorithms of
fdlibm / musl, with their constants:
- sincos: a three-part Cody-Waite reduction by pi/2, then fdlibm's __kernel_sin / __kernel_cos
  polynomials on [-pi/4, pi/4]; within 1 ulp of the C library's for |x| < 1e5 (the gyre's
  arguments are pi times metres), its error growing as |x| 1e-21 beyond (n pi/2 no longer exact);
  NaN and infinities give NaN, and sin(-0) is +0.
- cbrt: musl's cbrt (a first guess from the exponent bits, a polynomial to 23 bits, one Newton
  step), error below 0.667 ulp; zero, subnormals, infinities and NaN as the C library.
IEEE arithmetic only, no fused multiply-add (numba does not contract without fastmath), so every
CPU gives the same bits, scalar or vectorised (test_elementary)."""

from __future__ import annotations

import numba
import numpy as np

from ll_description.core import kernels  # noqa: F401 (the kernels' cache: before any compiled function)

_INV_PIO2 = 6.36619772367581382433e-01  # 2/pi
_PIO2_1 = 1.57079632673412561417e00  # the first 33 bits of pi/2: n * _PIO2_1 is exact for |n| < 2^20
_PIO2_2 = 6.07710050630396597660e-11  # the next 33 bits
_PIO2_3 = 2.02226624871116645580e-21  # pi/2 - _PIO2_1 - _PIO2_2
# fdlibm's __kernel_sin and __kernel_cos on [-pi/4, pi/4]
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


@numba.njit(cache=True, inline="always")
def sincos(x):
    """(sin x, cos x)."""
    fn = np.floor(x * _INV_PIO2 + 0.5)
    r = ((x - fn * _PIO2_1) - fn * _PIO2_2) - fn * _PIO2_3
    z = r * r
    sn = r + (z * r) * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    cs = w + (((1.0 - w) - hz) + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6))))))
    n = int(fn) & 3 if abs(fn) < 4.0e18 else 0  # (NaN, infinities: r is NaN already)
    s, c = (cs, sn) if n & 1 else (sn, cs)
    if n == 1 or n == 2:
        c = -c
    if n >= 2:
        s = -s
    return s, c


# musl's cbrt: numpy scalars of the integer types, so that numba keeps them unsigned 64-bit (an
# unsigned integer with a plain int literal would be promoted to float)
_ABS_HIGH = np.uint64(0x7FFFFFFF)
_EXP_MAX = np.uint64(0x7FF00000)
_SUBNORMAL = np.uint64(0x00100000)
# the first guess's exponent offsets: (1023 - 1023/3 - 0.03306235651) 2^20, and for a subnormal
# scaled by 2^54, (1023 - 1023/3 - 54/3 - 0.03306235651) 2^20
_B1, _B2 = np.uint64(715094163), np.uint64(696219795)
_SIGN = np.uint64(1 << 63)
_HALF_32, _LOW_30 = np.uint64(0x80000000), np.uint64(0xFFFFFFFFC0000000)
_THREE, _SHIFT = np.uint64(3), np.uint64(32)
_P0, _P1, _P2 = 1.87595182427177009643, -1.88497979543377169875, 1.621429720105354466140
_P3, _P4 = -0.758397934778766047437, 0.145996192886612446982
_TWO54 = 18014398509481984.0


@numba.njit(cache=True, inline="always")
def cbrt(x):
    """The real cube root of x. Branch-free (its special cases are selected at the end, not
    returned early), so that LLVM vectorises a loop of it: the drag law at the hull's stations."""
    hx0 = (np.float64(x).view(np.uint64) >> _SHIFT) & _ABS_HIGH
    special = x == 0.0 or hx0 >= _EXP_MAX  # +-0, infinities, NaN: themselves (selected at the end)
    xf = 1.0 if special else x  # what the arithmetic runs on: finite, nonzero (no 0/0 or inf/inf)
    u = np.float64(xf).view(np.uint64)
    small = ((u >> _SHIFT) & _ABS_HIGH) < _SUBNORMAL  # subnormal: scaled by 2^54 first
    if small:
        u = np.float64(xf * _TWO54).view(np.uint64)
    hx = ((u >> _SHIFT) & _ABS_HIGH) // _THREE + (_B2 if small else _B1)
    t = np.uint64((u & _SIGN) | (hx << _SHIFT)).view(np.float64)  # within 32 % of cbrt(x)
    r = (t * t) * (t / xf)
    t = t * ((_P0 + r * (_P1 + r * _P2)) + ((r * r) * r) * (_P3 + r * _P4))  # to 23 bits
    t = np.uint64((np.float64(t).view(np.uint64) + _HALF_32) & _LOW_30).view(np.float64)  # rounded to 22 bits
    s = t * t  # t * t is exact
    r = xf / s
    w = t + t
    r = (r - t) / (w + r)  # one Newton step to 53 bits, error < 0.667 ulp
    return (x + x) if special else t + t * r
