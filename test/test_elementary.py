"""The kernels' own sincos and cbrt (ll_description.core.elementary) against the C library's
(Python's math module): the error in ulps on the arguments the runs see and far beyond them, the
special values, and the same bits from the compiled loop (vectorised) as from one call at a time."""

from __future__ import annotations

import decimal
import math
import struct

import numba
import numpy as np
import pytest

from ll_description.core.elementary import cbrt, sincos

pytestmark = pytest.mark.core


def _ulps(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    return np.abs(got - want) / np.spacing(np.abs(want))


@numba.njit
def _sincos_all(x, s, c):
    for i in range(x.shape[0]):
        s[i], c[i] = sincos(x[i])


@numba.njit
def _cbrt_all(x, out):
    for i in range(x.shape[0]):
        out[i] = cbrt(x[i])


@numba.njit(error_model="numpy")
def _cbrt_all_vectorised(x, out):
    """The loop as the sim's kernels compile it (numpy's error model: no zero-divisor branch), which
    LLVM vectorises: cbrt's special cases are selects there, not early returns."""
    for i in range(x.shape[0]):
        out[i] = cbrt(x[i])


def _one_at_a_time(f, x):
    f = getattr(f, "py_func", f)  # the Python it is written in (as under NUMBA_DISABLE_JIT)
    return [f(float(v)) for v in x]


@pytest.mark.parametrize("half_width, max_ulps", [(1.0, 1.0), (40.0, 1.0), (1.0e3, 1.0), (1.0e5, 2.0)])
def test_sincos_is_the_c_librarys_to_an_ulp(half_width, max_ulps):
    """|x| up to 40 covers pi f and pi y of the gyre's letter's run many times over; 1e5, the
    reduction's documented range. The bound is met with nothing to spare (1 ulp is the rounding of
    either side), and most results are the C library's bits."""
    x = np.random.default_rng(17).uniform(-half_width, half_width, 20_000)
    s, c = np.empty_like(x), np.empty_like(x)
    _sincos_all(x, s, c)
    want_s, want_c = np.array([math.sin(v) for v in x]), np.array([math.cos(v) for v in x])
    for got, want in ((s, want_s), (c, want_c)):
        ulps = _ulps(got, want)
        assert ulps.max() <= max_ulps, ulps.max()
        assert np.mean(got == want) > 0.75
    assert np.array_equal(np.array(_one_at_a_time(sincos, x[:2000])), np.column_stack([s, c])[:2000])


def test_sincos_at_the_quadrants_and_special_values():
    for x, want in (
        (0.0, (0.0, 1.0)),
        (math.pi / 2, (1.0, 6.123233995736766e-17)),
        (math.pi, (1.2246467991473532e-16, -1.0)),
    ):
        assert sincos(x) == pytest.approx(want, rel=0, abs=1e-16)
    for k in range(-8, 9):  # every quadrant, both signs: the signs and the sin/cos swap
        x = k * math.pi / 4 + 0.1
        assert sincos(x) == pytest.approx((math.sin(x), math.cos(x)), rel=2e-16, abs=1e-16), k
    for x in (math.inf, -math.inf, math.nan):
        s, c = sincos(x)
        assert math.isnan(s) and math.isnan(c)


def _exact_cbrt_ulps(got: np.ndarray, x: np.ndarray) -> np.ndarray:
    """|got - cbrt(x)| in ulps of the true cube root, computed to 40 digits (decimal): Python's
    math.cbrt is itself off by up to 2.5 ulps here, so it is no reference."""
    ctx = decimal.Context(prec=40)
    out = np.empty(x.size)
    for i, (g, v) in enumerate(zip(got, x)):
        d = decimal.Decimal(float(v))
        true = ctx.power(abs(d), decimal.Decimal(1) / 3).copy_sign(d)
        out[i] = float(abs(decimal.Decimal(float(g)) - true)) / np.spacing(abs(float(true)))
    return out


@pytest.mark.parametrize("lo, hi", [(-2.0, 2.0), (-320.0, 308.0)])
def test_cbrt_is_the_true_cube_root_to_two_thirds_of_an_ulp(lo, hi):
    """The drag law's |V| (a fraction of a m/s) and every finite double, subnormals included
    (log-uniform magnitudes, both signs): musl's bound, 0.667 ulp."""
    rng = np.random.default_rng(5)
    n = 3000
    x = rng.uniform(lo, hi, n) if hi < 10 else 10.0 ** rng.uniform(lo, hi, n) * rng.choice([-1.0, 1.0], n)
    out = np.empty_like(x)
    _cbrt_all(x, out)
    ulps = _exact_cbrt_ulps(out, x)
    assert ulps.max() < 0.667, (ulps.max(), x[np.argmax(ulps)])
    # correctly rounded mostly (not np.cbrt: numpy's own result depends on the CPU's SIMD, AVX-512
    # correctly rounded, AVX2 not: 45 % equal on an AVX2 machine)
    assert np.mean(ulps <= 0.5) > 0.9, np.mean(ulps <= 0.5)  # 91.7 and 91.3 % (deterministic: fixed draws)
    assert np.array_equal(np.array(_one_at_a_time(cbrt, x[:1000])), out[:1000])


def test_cbrt_exact_cubes_and_special_values():
    for x, want in ((8.0, 2.0), (27.0, 3.0), (-64.0, -4.0), (1.0, 1.0), (0.125, 0.5), (1e-300, 1e-100)):
        assert cbrt(x) == want, x
    assert cbrt(0.0) == 0.0 and not math.copysign(1.0, cbrt(0.0)) < 0
    assert cbrt(-0.0) == 0.0 and math.copysign(1.0, cbrt(-0.0)) < 0
    assert cbrt(math.inf) == math.inf and cbrt(-math.inf) == -math.inf and math.isnan(cbrt(math.nan))
    assert cbrt(5e-324) == pytest.approx(math.cbrt(5e-324), rel=2.3e-16)  # the smallest subnormal


def test_cbrt_vectorised_is_one_call_at_a_time_bit_for_bit_special_values_included():
    """Every class of double in one array, so that each vector of the compiled loop mixes them:
    +-0, subnormals, normals, the largest finite, infinities and NaN, and random bit patterns."""
    rng = np.random.default_rng(11)
    special = [0.0, -0.0, 5e-324, -5e-324, 2.225073858507201e-308, 2.2250738585072014e-308, 1.0, -8.0,
               1.7976931348623157e308, -1.7976931348623157e308, math.inf, -math.inf, math.nan]  # fmt: skip
    bits = rng.integers(0, 2**64 - 1, 4000, dtype=np.uint64, endpoint=True)
    x = np.concatenate([special * 8, bits.view(np.float64), rng.uniform(-0.5, 0.5, 1000)])
    rng.shuffle(x)
    got = np.empty_like(x)
    _cbrt_all_vectorised(x, got)
    want = np.array(_one_at_a_time(cbrt, x))
    nan = np.isnan(x)
    assert np.array_equal(np.isnan(got), nan) and np.array_equal(np.isnan(want), nan)
    assert np.array_equal(got[~nan].view(np.uint64), want[~nan].view(np.uint64))  # -0.0 kept: bits, not ==
    scalar = np.empty_like(x)
    _cbrt_all(x, scalar)
    assert np.array_equal(scalar[~nan].view(np.uint64), got[~nan].view(np.uint64))


def _bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def _double(bits: int) -> float:
    return struct.unpack("<d", struct.pack("<Q", bits & (2**64 - 1)))[0]


# musl's src/math/cbrt.c, transcribed independently of elementary.py: its constants from the hex
# words in musl's comments, its integer steps on Python ints, its floating steps on Python floats.
_MUSL_B1, _MUSL_B2 = 715094163, 696219795
_MUSL_P = [_double(h) for h in (0x3FFE03E60F61E692, 0xBFFE28E092F02420, 0x3FF9F1604A49D6C2,
                                0xBFE844CBBEE751D9, 0x3FC2B000D4E4EDD7)]  # fmt: skip


def _musl_cbrt(x: float) -> float:
    hx = (_bits(x) >> 32) & 0x7FFFFFFF
    if hx >= 0x7FF00000:
        return x + x
    if hx < 0x00100000:
        hx = (_bits(x * 2.0**54) >> 32) & 0x7FFFFFFF
        if hx == 0:
            return x
        hx = hx // 3 + _MUSL_B2
    else:
        hx = hx // 3 + _MUSL_B1
    t = _double((_bits(x) & (1 << 63)) | (hx << 32))
    p0, p1, p2, p3, p4 = _MUSL_P
    r = (t * t) * (t / x)
    t = t * ((p0 + r * (p1 + r * p2)) + ((r * r) * r) * (p3 + r * p4))
    t = _double((_bits(t) + 0x80000000) & 0xFFFFFFFFC0000000)
    s = t * t
    r = x / s
    w = t + t
    r = (r - t) / (w + r)
    return t + t * r


def test_cbrt_is_musls_bit_for_bit():
    """The kernels' cbrt, vectorised, against musl's published algorithm written out above: every
    bit of the result (the ulp tests above let a last-bit change through), on random bit patterns,
    the drag law's range, subnormals and the special values."""
    rng = np.random.default_rng(12)
    x = np.concatenate([
        rng.integers(0, 2**64 - 1, 6000, dtype=np.uint64, endpoint=True).view(np.float64),
        rng.uniform(-2.0, 2.0, 6000),
        rng.uniform(-1.0, 1.0, 2000) * 2.2250738585072014e-308,  # subnormals
        2.2250738585072014e-308 * rng.uniform(0.999, 1.001, 2000),  # both sides of the smallest normal
        np.array([0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, math.inf, -math.inf]),
    ])  # fmt: skip
    x = x[~np.isnan(x)]
    got = np.empty_like(x)
    _cbrt_all_vectorised(x, got)
    want = np.array([_musl_cbrt(float(v)) for v in x])
    assert np.array_equal(got.view(np.uint64), want.view(np.uint64))
    assert math.isnan(cbrt(math.nan)) and math.isnan(_musl_cbrt(math.nan))
