"""The principal branch W0 of the Lambert function (w e^w = x) for TsMAX (5.16), plain numpy.

The same arithmetic as scipy.special.lambertw(x, 0) (scipy's xsf/lambertw.h, tol 1e-8) for
real x, operation for operation, so that the results are scipy's to the bit
(tests/unit/test_lambert.py checks every argument the gain searches of the three flight modes
pass, and random ones from -1/e to 1e300): the fcu and ``sitl run`` need no scipy, and the
gain search (SLSQP, sensitive to last-bit changes of its objective) finds the same designs.

- Initial guess: the branch-point series in p = sqrt(2 (e x + 1)) for |x + 1/e| < 0.3, the
  (2, 2) Pade approximant around 0 for x < 1.5, else log x - log log x; scipy evaluates the
  two polynomials in Knuth's form with two fused multiply-adds, emulated here exactly
  (``fma``: Dekker's product, Boldo and Melquiond's round-to-odd sum).
- Halley's iteration (Corless et al. 1996, 5.9), in the overflow-safe form with exp(-w) when
  the initial guess is >= 0, until |w_{n+1} - w_n| <= 1e-8 |w_{n+1}| (then w_{n+1}).
- exp and log are the C library's (math.exp, math.log, math.log1p: what scipy's complex
  exp and log call for a real argument, glibc's clog with its log1p form for 0.5 <= x < 2),
  element by element; numpy's own vectorised exp differs from it in the last bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

EXPN1 = 0.36787944117144232159553  # exp(-1), scipy's constant
OMEGA = 0.56714329040978387299997  # W0(1), returned for x = 1 as scipy does
TOL = 1e-8  # scipy.special.lambertw's default
_SPLIT = 134217729.0  # 2^27 + 1: Veltkamp's splitting constant for binary64
_PADE_NUM = (12.85106382978723404255, 12.34042553191489361902, 1.0)
_PADE_DEN = (32.53191489361702127660, 14.34042553191489361702, 1.0)
_BRANCH = (-1.0 / 3.0, 1.0, -1.0)


def _elementwise(f: Callable[[float], float]) -> Callable[[np.ndarray], np.ndarray]:
    uf = np.frompyfunc(f, 1, 1)
    return lambda x: np.asarray(uf(x), dtype=float)


_exp, _log, _log1p = _elementwise(math.exp), _elementwise(math.log), _elementwise(math.log1p)


def _two_sum(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """s = fl(a + b) and its exact error (Knuth's TwoSum)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _two_prod(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """p = fl(a b) and its exact error (Dekker's product with Veltkamp's splitting)."""
    p = a * b
    ca, cb = _SPLIT * a, _SPLIT * b
    ah, bh = ca - (ca - a), cb - (cb - b)
    al, bl = a - ah, b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def fma(a: ArrayLike, b: ArrayLike, c: ArrayLike) -> np.ndarray:
    """a b + c rounded once (C's fma), elementwise, for finite arguments without overflow:
    the exact product as a pair, TwoSum with c, the low parts added with rounding to odd,
    then one rounding to nearest (Boldo and Melquiond 2008)."""
    a, b, c = (np.asarray(v, dtype=float) for v in (a, b, c))
    uh, ul = _two_prod(a, b)
    th, tl = _two_sum(c, uh)
    s, e = _two_sum(tl, ul)
    inexact_even = (e != 0.0) & ((s.view(np.int64) & 1) == 0)
    odd = np.where(inexact_even, np.nextafter(s, np.where(e > 0.0, np.inf, -np.inf)), s)
    return th + odd


def _poly2(c: tuple[float, float, float], x: np.ndarray) -> np.ndarray:
    """c0 x^2 + c1 x + c2 as scipy's cevalpoly evaluates it at a real x (Knuth 4.6.4 (3))."""
    b = fma(-(x * x), c[0], c[2])
    a = fma(2.0 * x, c[0], c[1])
    return x * a + b


def _clog_re(x: np.ndarray) -> np.ndarray:
    """log x for x > 0 as glibc's clog computes the real part of log(x + 0i)."""
    mid = ((x > 1.0) & (x < 2.0)) | ((x >= 0.5) & (x < 1.0))
    with np.errstate(over="ignore"):
        d2m1 = np.where(mid, (x - 1.0) * (x + 1.0), 0.0)
    plain = _log(np.where(mid | ~(x > 0.0), 1.0, x))
    return np.where(x == 1.0, 0.0, np.where(mid, _log1p(d2m1) / 2.0, plain))


def lambert_w0(x: ArrayLike) -> np.ndarray:
    """W0(x) (w e^w = x, w >= -1) for real x >= -1/e, elementwise: scipy.special.lambertw
    (x, 0).real to the bit (module docstring); NaN below -1/e and for NaN, inf for inf."""
    x = np.asarray(x, dtype=float)
    with np.errstate(all="ignore"):
        ok = np.isfinite(x) & (x >= -EXPN1)
        xs = np.where(ok, x, 1.0)
        branch = np.abs(xs + EXPN1) < 0.3
        pade = ~branch & (xs < 1.5)
        p = np.sqrt(np.where(branch, 2.0 * (math.e * xs + 1.0), 0.0))
        w = np.where(branch, _poly2(_BRANCH, p), 0.0)
        xp = np.where(pade, xs, 0.0)
        w = np.where(pade, (xp * _poly2(_PADE_NUM, xp)) / _poly2(_PADE_DEN, xp), w)
        asy = ~branch & ~pade
        la = _clog_re(np.where(asy, xs, 2.0))
        w = np.where(asy, la - _clog_re(np.where(asy, la, 2.0)), w)
        pos = w >= 0.0
        special = (xs == 0.0) | (xs == 1.0)
        res = np.where(xs == 0.0, xs, OMEGA)
        done = ~ok | special
        for _ in range(100):  # bounded, as scipy's (cubic convergence: a few steps)
            if bool(np.all(done)):
                break
            e = _exp(np.where(pos, -w, w))
            wez = np.where(pos, w - xs * e, w * e - xs)  # (w - x e^-w) or (w e^w - x)
            lead = np.where(pos, w + 1.0, w * e + e)
            wn = w - wez / (lead - (w + 2.0) * wez / (2.0 * w + 2.0))
            conv = ~done & (np.abs(wn - w) <= TOL * np.abs(wn))
            res = np.where(conv, wn, res)
            done = done | conv
            w = np.where(done, w, wn)
        res = np.where(done, res, np.nan)  # scipy: NaN when the iteration does not converge
    out = np.where(ok, res, np.where(x == np.inf, np.inf, np.nan))
    return out if out.ndim else np.float64(out)
