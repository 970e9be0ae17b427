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

Arrays go through numpy, each step on the elements that need it; a few arguments (the
gain search's scalar evaluations) through the same steps on Python floats (``_w0_float``),
about 20 us each instead of numpy's per-call overhead.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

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


def _two_sum(a: Any, b: Any) -> tuple[Any, Any]:
    """s = fl(a + b) and its exact error (Knuth's TwoSum); floats or arrays."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _two_prod(a: Any, b: Any) -> tuple[Any, Any]:
    """p = fl(a b) and its exact error (Dekker's product, Veltkamp's splitting); floats or
    arrays."""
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


def fma_float(a: float, b: float, c: float) -> float:
    """``fma`` on Python floats."""
    uh, ul = _two_prod(a, b)
    th, tl = _two_sum(c, uh)
    s, e = _two_sum(tl, ul)
    if e != 0.0 and not struct.unpack("<q", struct.pack("<d", s))[0] & 1:
        s = math.nextafter(s, math.inf if e > 0.0 else -math.inf)
    return th + s


def _poly2(c: tuple[float, float, float], x: Any, fma_fn: Callable[..., Any] = fma) -> Any:
    """c0 x^2 + c1 x + c2 as scipy's cevalpoly evaluates it at a real x (Knuth 4.6.4 (3))."""
    b = fma_fn(-(x * x), c[0], c[2])
    a = fma_fn(2.0 * x, c[0], c[1])
    return x * a + b


def _clog_re(x: np.ndarray) -> np.ndarray:
    """log x for x > 0 as glibc's clog computes the real part of log(x + 0i)."""
    mid = ((x > 1.0) & (x < 2.0)) | ((x >= 0.5) & (x < 1.0))
    out = np.zeros_like(x)  # x = 1: 0
    xm = x[mid]
    out[mid] = _log1p((xm - 1.0) * (xm + 1.0)) / 2.0
    rest = ~mid & (x != 1.0)
    out[rest] = _log(x[rest])
    return out


def _clog_re_float(x: float) -> float:
    """``_clog_re`` on a Python float."""
    if x == 1.0:
        return 0.0
    if 1.0 < x < 2.0 or 0.5 <= x < 1.0:
        return math.log1p((x - 1.0) * (x + 1.0)) / 2.0
    return math.log(x)


def _halley(w: Any, x: Any, pos: Any, e: Any) -> Any:
    """One Halley step (Corless et al. 5.9) from w, with e = exp(-w) where pos (w >= 0 at
    the start) else exp(w), in scipy's operation order; floats or arrays."""
    wez = np.where(pos, w - x * e, w * e - x)  # (w - x e^-w) or (w e^w - x)
    lead = np.where(pos, w + 1.0, w * e + e)
    return w - wez / (lead - (w + 2.0) * wez / (2.0 * w + 2.0))


def _w0_float(x: float) -> float:
    """``lambert_w0`` of one Python float."""
    if not x >= -EXPN1:
        return math.nan
    if x == math.inf:
        return math.inf
    if x == 0.0:
        return x
    if x == 1.0:
        return OMEGA
    if abs(x + EXPN1) < 0.3:
        w = _poly2(_BRANCH, math.sqrt(2.0 * (math.e * x + 1.0)), fma_float)
    elif x < 1.5:
        w = (x * _poly2(_PADE_NUM, x, fma_float)) / _poly2(_PADE_DEN, x, fma_float)
    else:
        la = _clog_re_float(x)
        w = la - _clog_re_float(la)
    pos = w >= 0.0
    with np.errstate(all="ignore"):  # 0/0 at the branch point, as in scipy: NaN
        for _ in range(100):  # bounded, as scipy's (cubic convergence: a few steps)
            wn = float(_halley(w, x, pos, math.exp(-w if pos else w)))
            if abs(wn - w) <= TOL * abs(wn):
                return wn
            w = wn
    return math.nan  # scipy: NaN when the iteration does not converge


#: Up to this many arguments, lambert_w0 takes the Python-float path.
FLOAT_PATH_MAX = 8


def lambert_w0(x: ArrayLike) -> np.ndarray:
    """W0(x) (w e^w = x, w >= -1) for real x >= -1/e, elementwise: scipy.special.lambertw
    (x, 0).real to the bit (module docstring); NaN below -1/e and for NaN, inf for inf."""
    x = np.asarray(x, dtype=float)
    if x.size <= FLOAT_PATH_MAX:
        out = np.array([_w0_float(v) for v in x.ravel().tolist()], dtype=float).reshape(x.shape)
        return out if out.ndim else np.float64(out)
    flat = x.ravel()
    out = np.full(flat.shape, np.nan)
    out[flat == np.inf] = np.inf
    out[flat == 0.0] = flat[flat == 0.0]
    out[flat == 1.0] = OMEGA
    with np.errstate(all="ignore"):
        idx = np.flatnonzero(np.isfinite(flat) & (flat >= -EXPN1) & (flat != 0.0)
                             & (flat != 1.0))
        xs = flat[idx]
        w = np.empty_like(xs)
        branch = np.abs(xs + EXPN1) < 0.3
        pade = ~branch & (xs < 1.5)
        asy = ~branch & ~pade
        w[branch] = _poly2(_BRANCH, np.sqrt(2.0 * (math.e * xs[branch] + 1.0)))
        xp = xs[pade]
        w[pade] = (xp * _poly2(_PADE_NUM, xp)) / _poly2(_PADE_DEN, xp)
        la = _clog_re(xs[asy])
        w[asy] = la - _clog_re(la)
        pos = w >= 0.0
        res = np.full(xs.shape, np.nan)  # scipy: NaN when the iteration does not converge
        active = np.arange(len(xs))
        for _ in range(100):  # bounded, as scipy's (cubic convergence: a few steps)
            if not active.size:
                break
            wa, pa = w[active], pos[active]
            wn = _halley(wa, xs[active], pa, _exp(np.where(pa, -wa, wa)))
            conv = np.abs(wn - wa) <= TOL * np.abs(wn)
            res[active[conv]] = wn[conv]
            w[active] = wn
            active = active[~conv]
    out[idx] = res
    out = out.reshape(x.shape)
    return out if out.ndim else np.float64(out)
