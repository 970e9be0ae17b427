"""The logarithm, sine and cosine that sitl.imu's noise and vibration need, and the
arctangent of the estimation errors' angle (sitl.kernels.estimator_lane), in plain IEEE
arithmetic: the same bits in CPython, in numpy (element by element) and in numba, and
vectorisable by LLVM (no libm call, no branch).

Why not libm: a libm call in a loop over lanes keeps the loop scalar (sitl.kernels.blocks'
rules), and a vector math library rounds differently from CPython's libm, so a lane's noise
would depend on the path that drew it. These functions use only +, -, *, / and comparisons,
each correctly rounded, in a fixed order: every path computes the same double.

Branch-free form: the arithmetic (``_ln_reduced``, ``_sincos_quarters``) runs on floats, on
numpy arrays (the Imu's block draws, sitl.imu) and compiled alike; the choices before it are
selects of exact values, written twice: ``x if c else y`` on a float (``ln_unit``,
``sincos_turns``; numba vectorises these selects, while ``1.0 * (x < c)`` measured 5x slower,
the bool converted through memory) and ``np.where`` or ``(x < c) * 1.0`` on an array (the
``_array`` functions). The quarter-turn choice is a 0.0 / 1.0 weight, and selecting with
weights is exact: x * 1.0 + y * 0.0 == x for the finite x, y here (up to the sign of a zero).

- ``ln_unit(u)``: ln u for u in [2^-63, 1]. u is scaled by exact powers of two into
  m in [sqrt(1/2), sqrt(2)), u = m 2^-e, then ln u = 2 atanh(z) - e ln 2 with
  z = (m - 1) / (m + 1), |z| <= 0.1716, and atanh's series z (1 + z^2/3 + ... + z^18/19)
  (the next term is below 2e-18 relative).
- ``sincos_turns(u)``: (sin 2 pi u, cos 2 pi u) for u in [0, 1) (an angle in turns). The
  nearest quarter turn q/4 is taken out exactly (Sterbenz), x = 2 pi (u - q/4) in
  [-pi/4, pi/4], then Taylor's series of sin x to x^17 and of cos x to x^16 (the next terms
  are below 1e-19), and the quarter turns put back by swapping and negating.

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
_TWO_PI = 2.0 * math.pi
_SQRT_HALF = 0.7071067811865476
#: atanh's series: 1 / (2k + 1), k = 0 .. 9.
_A = tuple(1.0 / (2 * k + 1) for k in range(10))
#: Taylor's coefficients: sin (-1)^k / (2k + 1)!, cos (-1)^k / (2k)!, k = 0 .. 8.
_S = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(9))
_C = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(9))
_A0, _A1, _A2, _A3, _A4, _A5, _A6, _A7, _A8, _A9 = _A
_S0, _S1, _S2, _S3, _S4, _S5, _S6, _S7, _S8 = _S
_C0, _C1, _C2, _C3, _C4, _C5, _C6, _C7, _C8 = _C
#: atan's series: (-1)^k / (2k + 1), k = 0 .. 11; tan(pi/8) (rounded: the fold's threshold,
#: any nearby value works), pi/4 and pi/2 (the doubles nearest).
_T = tuple((-1.0) ** k / (2 * k + 1) for k in range(12))
_T0, _T1, _T2, _T3, _T4, _T5, _T6, _T7, _T8, _T9, _T10, _T11 = _T
_TAN_PI_8 = math.sqrt(2.0) - 1.0
_PI_4, _PI_2 = 0.25 * math.pi, 0.5 * math.pi


#: ln_unit's range reduction, step by step: below 2^-s, scale by 2^s (exact) and count s,
#: s = 32, 16, 8, 4, 2, 1; then below sqrt(1/2), double (into [sqrt(1/2), sqrt(2))).
_LN_STEPS = (*((2.0 ** -s, 2.0 ** s, float(s)) for s in (32, 16, 8, 4, 2, 1)),
             (_SQRT_HALF, 2.0, 1.0))


def ln_unit(u: float) -> float:
    """The natural logarithm of u in [2^-63, 1] (a unit draw, sitl.kernels.streams.unit)."""
    # _LN_STEPS written out (a loop over the tuple is not unrolled for the vectoriser)
    u, e = _scale_below(u, 0.0, *_LN_STEPS[0])
    u, e = _scale_below(u, e, *_LN_STEPS[1])
    u, e = _scale_below(u, e, *_LN_STEPS[2])
    u, e = _scale_below(u, e, *_LN_STEPS[3])
    u, e = _scale_below(u, e, *_LN_STEPS[4])
    u, e = _scale_below(u, e, *_LN_STEPS[5])
    u, e = _scale_below(u, e, *_LN_STEPS[6])
    return _ln_reduced(u, e)


def _scale_below(u: float, e: float, below: float, up: float, s: float) -> tuple[float, float]:
    """One step of ln_unit's range reduction: (u up, e + s) when u < below, else (u, e + 0)
    (up a power of two: exact)."""
    c = u < below
    return u * (up if c else 1.0), e + (s if c else 0.0)


def ln_unit_array(u: np.ndarray) -> np.ndarray:
    """ln_unit element by element (the same doubles)."""
    e = 0.0
    for below, up, s in _LN_STEPS:
        c = u < below
        u = u * np.where(c, up, 1.0)
        e = e + np.where(c, s, 0.0)
    return _ln_reduced(u, e)


def _ln_reduced(m, e):  # floats or arrays
    """ln(m 2^-e) for m in [sqrt(1/2), sqrt(2)): 2 atanh((m - 1) / (m + 1)) - e ln 2."""
    z = (m - 1.0) / (m + 1.0)
    w = z * z
    p = _A9 * w + _A8
    p = p * w + _A7
    p = p * w + _A6
    p = p * w + _A5
    p = p * w + _A4
    p = p * w + _A3
    p = p * w + _A2
    p = p * w + _A1
    p = p * w + _A0
    return 2.0 * z * p - e * LN2


def sincos_turns(u: float) -> tuple[float, float]:
    """(sin 2 pi u, cos 2 pi u) for u in [0, 1) turns."""
    return _sincos_quarters(u, 1.0 if u >= 0.125 else 0.0, 1.0 if u >= 0.375 else 0.0,
                            1.0 if u >= 0.625 else 0.0, 1.0 if u >= 0.875 else 0.0)


def sincos_turns_array(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sincos_turns element by element (the same doubles)."""
    return _sincos_quarters(u, (u >= 0.125) * 1.0, (u >= 0.375) * 1.0, (u >= 0.625) * 1.0,
                            (u >= 0.875) * 1.0)


def _sincos_quarters(u, q1, q2, q3, q4):  # floats or arrays
    """sincos_turns with u's quarter-turn weights: q_i = 1.0 when u >= (2 i - 1) / 8."""
    x = _TWO_PI * (u - 0.25 * (q1 + q2 + q3 + q4))  # in [-pi/4, pi/4]; u - q/4 exact
    w = x * x
    s = _S8 * w + _S7
    s = s * w + _S6
    s = s * w + _S5
    s = s * w + _S4
    s = s * w + _S3
    s = s * w + _S2
    s = s * w + _S1
    s = (s * w + _S0) * x
    c = _C8 * w + _C7
    c = c * w + _C6
    c = c * w + _C5
    c = c * w + _C4
    c = c * w + _C3
    c = c * w + _C2
    c = c * w + _C1
    c = c * w + _C0
    odd = (q1 - q2) + (q3 - q4)  # one or three quarter turns: sine and cosine swap
    even = 1.0 - odd
    neg_s = q2 - q4  # quarter turns 2, 3: the sine negated
    neg_c = q1 - q3  # quarter turns 1, 2: the cosine negated
    return ((1.0 - 2.0 * neg_s) * (s * even + c * odd),
            (1.0 - 2.0 * neg_c) * (c * even + s * odd))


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


#: The functions the kernels compile (sitl.kernels.compiled registers each with numba).
KERNELS = (ln_unit, _scale_below, _ln_reduced, sincos_turns, _sincos_quarters, atan2_pos,
           _atan_fold, _atan_unfold)
