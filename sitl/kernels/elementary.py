"""The logarithm, sine and cosine that sitl.imu's noise and vibration need, and the
arctangent of the estimation errors' angle (sitl.kernels.estimator_lane), in plain IEEE
arithmetic: the same bits in CPython, in numpy (element by element) and in numba, and
vectorisable by LLVM (no libm call, no branch).

Why not libm: a libm call in a loop over lanes keeps the loop scalar (sitl.kernels.blocks'
rules), and a vector math library rounds differently from CPython's libm, so a lane's noise
would depend on the path that drew it. These functions use only +, -, *, /, comparisons,
frexp and table reads, each exact or correctly rounded, in a fixed order: every path computes
the same double.

Branch-free form: the arithmetic (``_ln_table``, ``_sincos_table``, ``_atan_unfold``) runs on
floats, on numpy arrays (the Imu's block draws, sitl.imu) and compiled alike; the choices
before it are selects of exact values and table reads, written twice: ``x if c else y`` and
``_ln_point`` / ``_turn_point`` on a float (numba vectorises these selects, while
``1.0 * (x < c)`` measured 5x slower, the bool converted through memory) and ``np.where``, a
cast and fancy indexing on an array (the ``_array`` functions). The table reads are tuples in
CPython and arrays compiled (sitl.kernels.compiled overloads the two readers: indexing a
tuple of 256 floats compiles to a branch per read and stopped the loops over lanes
vectorising, 343 against 209 ns per estimator vehicle-step); the same doubles either way.
``_frexp_unit`` is math.frexp in CPython and np.frexp on arrays; compiled, it reads the
double's exponent and mantissa fields (libm's frexp is a call; the selects it replaced, six
exact scalings by 2^32 ... 2^1, cost about 5 % of an estimator vehicle-step).

- ``ln_unit(u)``: ln u for u in [2^-63, 1]. u = m 2^ex with m in [1/2, 1) (frexp,
  exact); c, the nearest of the 257 points 1/2 + i/512, is taken out exactly (m - c,
  Sterbenz), r = (m - c) / c by the table's 1/c, |r| <= 2^-9, and
  ln u = ln c + log1p(r) + ex ln 2, log1p by its series to r^6 (the next term is below
  2^-56 |r|); ln c from the table (libm's log, rounded once). No division.
- ``sincos_turns(u)``: (sin 2 pi u, cos 2 pi u) for u in [0, 1) (an angle in turns). The
  nearest 256th of a turn i/256 is taken out exactly (x = 256 u, x - i exact, Sterbenz),
  h = 2 pi (x - i) / 256, |h| <= pi/256; sin h and cos h - 1 by Taylor's series to h^7 and
  h^6, and the angle sum with the table's sin and cos of 2 pi i / 256 (libm's on the first
  eighth turn, the rest by symmetry: the quarter turns exact).

- ``atan2_pos(y, x)``: atan2(y, x) for y, x >= 0 (an error quaternion's |vector part| and
  |scalar part|). The ratio r = min / max in [0, 1]; above tan(pi/8) it is folded,
  atan r = pi/4 + atan((r - 1) / (r + 1)), to |t| <= tan(pi/8); the half-angle identity
  atan t = 2 atan(t / (1 + sqrt(1 + t^2))) takes it to |u| <= tan(pi/16) = 0.199, where
  Taylor's series u (1 - u^2/3 + ... - u^22/23) is exact to the last bit (the next term is
  below 1e-17 relative); pi/2 - a when y > x. NaN in either argument gives NaN.

Accuracy against libm (tests/unit/test_elementary.py): within a few units in the last place.
"""

from __future__ import annotations

import math

import numpy as np

LN2 = 0.6931471805599453  # ln 2, the double nearest
#: Taylor's coefficients: sin (-1)^k / (2k + 1)!, cos (-1)^k / (2k)!, k = 0 .. 3.
_S = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(4))
_C = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(4))
_S0, _S1, _S2, _S3 = _S
_C0, _C1, _C2, _C3 = _C
#: atan's series: (-1)^k / (2k + 1), k = 0 .. 11; tan(pi/8) (rounded: the fold's threshold,
#: any nearby value works), pi/4 and pi/2 (the doubles nearest).
_T = tuple((-1.0) ** k / (2 * k + 1) for k in range(12))
_T0, _T1, _T2, _T3, _T4, _T5, _T6, _T7, _T8, _T9, _T10, _T11 = _T
_TAN_PI_8 = math.sqrt(2.0) - 1.0
_PI_4, _PI_2 = 0.25 * math.pi, 0.5 * math.pi

#: ln_unit's table: the points c_i = 1/2 + i/512 (exact), i = 0 .. 256, their logarithms and
#: reciprocals (the doubles nearest: libm's log, a division), as tuples (CPython) and arrays
#: (numpy; the kernels, sitl.kernels.compiled); ``_ln_point`` reads them.
LN_POINTS = 512
LN_C = tuple(0.5 + i / LN_POINTS for i in range(LN_POINTS // 2 + 1))
LN_LOG = tuple(math.log(c) for c in LN_C)
LN_INV = tuple(1.0 / c for c in LN_C)
#: log1p's series for |r| <= 2^-9: (-1)^(k+1) / k, k = 1 .. 6.
_L1, _L2, _L3, _L4, _L5, _L6 = (1.0, -0.5, 1.0 / 3.0, -0.25, 0.2, -1.0 / 6.0)
#: sincos_turns' table: the sines and cosines of the angles 2 pi i / 256, i = 0 .. 256
#: (``_turn_table``), as tuples and arrays; ``_turn_point`` reads them.
TURN_POINTS = 256


def _turn_table(n: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(sin, cos) of 2 pi i / n, i = 0 .. n (n a multiple of 8): libm's on the first eighth
    turn, the rest by the exact symmetries (swaps and negations), so that every entry is
    within about 1 ulp and the quarter turns are exactly 0 and +-1."""
    q8 = n // 8
    first = [(math.sin(2.0 * math.pi * k / n), math.cos(2.0 * math.pi * k / n))
             for k in range(q8 + 1)]
    quarter = first + [(c, s) for s, c in reversed(first[:-1])]  # 0 .. n/4
    sines, cosines = [], []
    for i in range(n + 1):
        q, k = divmod(i, n // 4)
        s1, c1 = quarter[k]
        s1, c1 = ((s1, c1), (c1, -s1), (-s1, -c1), (-c1, s1), (s1, c1))[q]
        sines.append(s1 + 0.0)  # no negative zeros
        cosines.append(c1 + 0.0)
    return tuple(sines), tuple(cosines)


TURN_SIN, TURN_COS = _turn_table(TURN_POINTS)
_STEP = 2.0 * math.pi / TURN_POINTS
#: The tables as arrays (the same doubles).
LN_C_A, LN_LOG_A, LN_INV_A, TURN_SIN_A, TURN_COS_A = (
    np.array(t) for t in (LN_C, LN_LOG, LN_INV, TURN_SIN, TURN_COS))


def ln_unit(u: float) -> float:
    """The natural logarithm of u in [2^-63, 1] (a unit draw, sitl.kernels.streams.unit)."""
    m, ex = _frexp_unit(u)  # u = m 2^ex, m in [1/2, 1): exact
    c, ln_c, inv_c = _ln_point(int((m - 0.5) * LN_POINTS + 0.5))  # the nearest point
    return _ln_table(m - c, ln_c, inv_c, float(-ex))


def _frexp_unit(u: float) -> tuple[float, int]:
    """math.frexp of a positive normal u: (m, ex), u = m 2^ex, m in [1/2, 1) (exact;
    compiled: the double's exponent field, sitl.kernels.compiled)."""
    return math.frexp(u)


def _ln_point(i: int) -> tuple[float, float, float]:
    """ln_unit's table at i: (c_i, ln c_i, 1 / c_i) (compiled: the arrays, one load each)."""
    return LN_C[i], LN_LOG[i], LN_INV[i]


def ln_unit_array(u: np.ndarray) -> np.ndarray:
    """ln_unit element by element (the same doubles)."""
    m, ex = np.frexp(u)
    i = ((m - 0.5) * LN_POINTS + 0.5).astype(np.int64)
    return _ln_table(m - LN_C_A[i], LN_LOG_A[i], LN_INV_A[i], (-ex).astype(np.float64))


def _ln_table(d, ln_c, inv_c, e):  # floats or arrays
    """ln(u 2^-e) from u = c + d (c the table's point nearest u, d exact), ln c and 1 / c:
    ln c + log1p(d / c) - e ln 2, log1p by its series on r = d (1 / c), |r| <= 2^-9."""
    r = d * inv_c
    p = _L6 * r + _L5
    p = p * r + _L4
    p = p * r + _L3
    p = p * r + _L2
    p = p * r + _L1
    return ln_c + r * p - e * LN2


def sincos_turns(u: float) -> tuple[float, float]:
    """(sin 2 pi u, cos 2 pi u) for u in [0, 1) turns."""
    x = u * TURN_POINTS  # exact
    i = int(x + 0.5)  # the nearest point
    s0, c0 = _turn_point(i)
    return _sincos_table(x - i, s0, c0)


def _turn_point(i: int) -> tuple[float, float]:
    """sincos_turns' table at i: (sin, cos) of 2 pi i / 256 (compiled: the arrays)."""
    return TURN_SIN[i], TURN_COS[i]


def sincos_turns_array(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sincos_turns element by element (the same doubles)."""
    x = u * TURN_POINTS
    i = (x + 0.5).astype(np.int64)
    return _sincos_table(x - i, TURN_SIN_A[i], TURN_COS_A[i])


def _sincos_table(d, s0, c0):  # floats or arrays
    """(sin, cos) of a + h, a = 2 pi i / 256 the table's angle (sine s0, cosine c0) and
    h = 2 pi d / 256 for the exact remainder d = 256 u - i in [-1/2, 1/2]: |h| <= pi/256,
    sin h and cos h - 1 by Taylor's series to h^7 and h^6 (the next terms are below 2e-23
    and 2e-20),
    then the angle sum."""
    h = d * _STEP
    w = h * h
    sh = ((_S3 * w + _S2) * w + _S1) * w * h + h
    ch = ((_C3 * w + _C2) * w + _C1) * w  # cos h - 1
    return s0 + (s0 * ch + c0 * sh), c0 + (c0 * ch - s0 * sh)


def atan2_pos(y: float, x: float) -> float:
    """atan2(y, x) in [0, pi/2] for y, x >= 0 (0.0 when both are 0; NaN when either is)."""
    swap = y > x
    den = y if swap else x
    r = (x if swap else y) / (den if den > 0.0 else 1.0)  # in [0, 1]
    big = 1.0 if r > _TAN_PI_8 else 0.0
    t = _atan_fold(r, big)
    # + 0.0 * (y + x): exact for finite y, x (the result is >= 0), NaN when either is NaN
    # (a NaN x would otherwise pass through the selects above as a finite ratio)
    return _atan_unfold(t, math.sqrt(1.0 + t * t), big, 1.0 if swap else 0.0) + 0.0 * (y + x)


def atan2_pos_array(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """atan2_pos element by element (the same doubles)."""
    swap = y > x
    den = np.where(swap, y, x)
    r = np.where(swap, x, y) / np.where(den > 0.0, den, 1.0)
    big = (r > _TAN_PI_8) * 1.0
    t = _atan_fold(r, big)
    return _atan_unfold(t, np.sqrt(1.0 + t * t), big, swap * 1.0) + 0.0 * (y + x)


def _atan_fold(r, big):  # floats or arrays
    """atan2_pos's fold of r in [0, 1] (big 1.0: r above tan(pi/8)): (r - 1) / (r + 1) or r
    (r / 1.0: exact)."""
    return (r - big) / (1.0 + big * r)


def _atan_unfold(t, s, big, swap):  # floats or arrays
    """atan2_pos from the folded t and s = sqrt(1 + t^2): 2 atan(t / (1 + s)) by Taylor's
    series, pi/4 added back where folded (big 1.0) and pi/2 - a where y > x (swap 1.0)."""
    u = t / (1.0 + s)  # |u| <= tan(pi/16)
    w = u * u
    p = _T11 * w + _T10
    p = p * w + _T9
    p = p * w + _T8
    p = p * w + _T7
    p = p * w + _T6
    p = p * w + _T5
    p = p * w + _T4
    p = p * w + _T3
    p = p * w + _T2
    p = p * w + _T1
    p = p * w + _T0
    a = 2.0 * (u * p) + big * _PI_4
    return (1.0 - swap) * a + swap * (_PI_2 - a)


#: The functions the kernels compile (sitl.kernels.compiled registers each with numba; it
#: overloads the table readers ``_ln_point``, ``_turn_point`` with array reads and
#: ``_frexp_unit`` with the double's bit fields instead).
KERNELS = (ln_unit, _ln_table, sincos_turns, _sincos_table, atan2_pos,
           _atan_fold, _atan_unfold)
