"""The logarithm, sine and cosine that sitl.imu's noise and vibration need, in plain IEEE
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


#: The functions the kernels compile (sitl.kernels.compiled registers each with numba).
KERNELS = (ln_unit, _scale_below, _ln_reduced, sincos_turns, _sincos_quarters)
