"""The campaign statistics of one run's error history, one plant sample at a time.

The same reductions as sitl.campaign.stats.TraceStats (read its docstring), written once as
scalar functions so that the compiled kernels take them as they integrate (no history is
kept) and the reference runner's histories go through the very same arithmetic
(sitl.campaign.batch.row_of_result): a case's row is then the same bits whichever runner
flew it. The per-sample errors are sitl.metrics.true_errors' formulas in scalar form, with
libm's atan2 (numpy's arctan2 may use SIMD code with other roundings, up to an ulp; that is
why the campaign does not take its statistics from the numpy histories any more).

The accumulator is a tuple of floats (``START``, ``finish`` gives TraceStats' 11 columns):
counts and flags as exact whole floats; maxima propagate NaN as numpy's maximum does.

Two shortcuts give the same bits with less work:

- the hold command Rd = I, Omega_d = 0 (``is_hold``) takes X = R^T Rd = R^T without its
  products with zeros (exact for a finite R, up to the sign of a zero, which only squares
  and sums see);
- theta = atan2(|eR|, 1 - Psi) in [0, pi] is needed only for the maxima, the first and the
  last sample (and the 2-degree box when a design has no ellipse): a sample whose
  (|eR|, 1 - Psi) is at an angle below the current maximum's by more than MARGIN rad (the
  sign of a cross product, with a margin far above its rounding error) cannot raise the
  maximum (libm's atan2 is within an ulp, 4.4e-16 rad at pi, and the degree conversion is
  monotone), so its atan2 is skipped; every other sample takes it. The maxima keep the
  (|eR|, 1 - Psi) they came from.
"""

from __future__ import annotations

import math

from fcu.math import vec
from fcu.math.quat import quat_to_mat  # noqa: F401 - sitl.campaign.batch uses it

RAD2DEG = 180.0 / math.pi  # numpy's degrees multiplies by this (math.degrees divides)
SETTLE_BOX_DEG = 2.0  # sitl.metrics.SETTLE_BOX_DEG
NAN = math.nan
INF = math.inf
#: Relative margin of the cross-product test (far above its rounding error, ~1e-15).
MARGIN = 1e-9
#: The accumulator: first_eR, last |eR|, last 1 - Psi, last_eW, max_eR, its |eR|, its
#: 1 - Psi, max_eW, inside, last_out, win_all_in, win_max_eR, its |eR|, its 1 - Psi,
#: win_max_eW, win_max_q (angles deg, rates deg/s).
START = (NAN, 0.0, 1.0, NAN, -INF, 0.0, 1.0, -INF, 0.0, -1.0, 1.0, -INF, 0.0, 1.0, -INF, -INF)


def nmax(a: float, b: float) -> float:
    """max(a, b), NaN when either is NaN (numpy.maximum)."""
    if a != a or b != b:
        return NAN
    return a if a >= b else b


def is_hold(Rd: tuple[float, ...], Wd: tuple[float, float, float]) -> bool:
    """The command is Rd = I, Omega_d = 0 (the stabilize hold)."""
    return (Rd[0] == 1.0 and Rd[4] == 1.0 and Rd[8] == 1.0 and Rd[1] == Rd[2] == Rd[3]
            == Rd[5] == Rd[6] == Rd[7] == 0.0 and Wd[0] == Wd[1] == Wd[2] == 0.0)


def sample_errors(R: tuple[float, ...], Om: tuple[float, float, float],
                  Rd: tuple[float, ...], Wd: tuple[float, float, float], hold: bool
                  ) -> tuple[float, float, float]:
    """(|eR|, 1 - Psi, |eW| rad/s) of sitl.metrics.true_errors for one sample (theta =
    atan2(|eR|, 1 - Psi)); ``hold``: is_hold(Rd, Wd)."""
    R0, R1, R2, R3, R4, R5, R6, R7, R8 = R
    # the hold's X = R^T needs a finite R: a sum with a non-finite term is not finite (an
    # overflowing sum of finite terms just takes the general products)
    if hold and abs(R0 + R1 + R2 + R3 + R4 + R5 + R6 + R7 + R8) < INF:
        X = vec.transpose(R)
        w0, w1, w2 = Om
    else:
        X = vec.mtm(R, Rd)  # X = R^T Rd
        b = vec.mv(X, Wd)
        w0, w1, w2 = Om[0] - b[0], Om[1] - b[1], Om[2] - b[2]  # (3.12)
    X0, X1, X2, X3, X4, X5, X6, X7, X8 = X
    # A = X^T - X; eR = vee(A) / 2 (3.8), as true_errors writes it
    e0 = 0.5 * ((X5 - X7) - (X7 - X5)) * 0.5
    e1 = 0.5 * ((X6 - X2) - (X2 - X6)) * 0.5
    e2 = 0.5 * ((X1 - X3) - (X3 - X1)) * 0.5
    Psi = 0.5 * (3.0 - (X0 + X4 + X8))  # (3.6)
    return (math.sqrt(e0 * e0 + e1 * e1 + e2 * e2), 1.0 - Psi,
            math.sqrt(w0 * w0 + w1 * w1 + w2 * w2))


def window_start(w0: float, h_us: int, n: int) -> int:
    """The first sample k (0..n) of the final window, (k h_us) / 1e6 >= w0 (monotone in k);
    n + 1 when none."""
    k = int(w0 * 1e6 / h_us) if w0 == w0 and 0.0 <= w0 < 1e15 else 0
    k = min(max(k, 0), n + 1)
    while k > 0 and ((k - 1) * h_us) / 1e6 >= w0:
        k -= 1
    while k <= n and not ((k * h_us) / 1e6 >= w0):
        k += 1
    return k


def below(y: float, x: float, ym: float, xm: float) -> bool:
    """The angle of (x, y) is below that of (xm, ym) by more than MARGIN rad (angles in
    [0, pi], y, ym >= 0; False for NaN)."""
    cross = y * xm - x * ym
    return cross < -MARGIN * ((abs(y) + abs(x)) * (abs(ym) + abs(xm)))


def may_raise(m: float, my: float, mx: float, y: float, x: float) -> bool:
    """Whether the sample (y, x) may raise the maximum m of (my, mx): raise_max needs its
    angle (not for a NaN maximum, nor for a sample below it by more than MARGIN)."""
    return m == m and (m == -INF or not below(y, x, my, mx))


def raise_max(m: float, my: float, mx: float, y: float, x: float, e: float
              ) -> tuple[float, float, float]:
    """nmax(m, e) with the (y, x) of the maximum, e = theta(y, x) deg; e is read only where
    may_raise(m, my, mx, y, x) (elsewhere it may be any number)."""
    if not may_raise(m, my, mx, y, x):
        r, ry, rx = m, my, mx
    elif e != e:
        r, ry, rx = NAN, y, x
    elif e > m:
        r, ry, rx = e, y, x
    else:
        r, ry, rx = m, my, mx
    return r, ry, rx


def angle_needed(st: tuple[float, ...], k: int, y: float, x: float, exists: bool,
                 in_win: bool) -> bool:
    """Whether update_at reads the sample's angle theta = atan2(y, x) (the first sample, the
    2-degree box of a design without an ellipse, a maximum it may raise)."""
    return (k == 0 or not exists or may_raise(st[4], st[5], st[6], y, x)
            or (in_win and may_raise(st[11], st[12], st[13], y, x)))


def update(st: tuple[float, ...], k: int, y: float, x: float, nW: float, W11: float,
           W12: float, W22: float, r: float, exists: bool, in_win: bool
           ) -> tuple[float, ...]:
    """The accumulator after plant sample k (|eR| = y, 1 - Psi = x, |eW| = nW rad/s; its
    ellipse coordinates are (|eR|, |eW|)) of a run with ellipse (W11, W12, W22, r, exists);
    in_win: the final window has begun (k >= window_start). theta's atan2 is taken only
    where angle_needed says update_at reads it."""
    e = 0.0
    if angle_needed(st, k, y, x, exists, in_win):
        e = math.atan2(y, x) * RAD2DEG
    return update_at(st, k, y, x, e, nW, W11, W12, W22, r, exists, in_win)


def update_at(st: tuple[float, ...], k: int, y: float, x: float, e: float, nW: float,
              W11: float, W12: float, W22: float, r: float, exists: bool, in_win: bool
              ) -> tuple[float, ...]:
    """update with the sample's angle e = atan2(y, x) in degrees already taken where
    angle_needed(st, k, y, x, exists, in_win) (e is read nowhere else): no call, no early
    return, so the compiled lanes vectorise it across lanes."""
    (first, _, _, _, mx_R, mRy, mRx, mx_W, inside, last_out, win_in, wR, wRy, wRx, wW,
     wq) = st
    eW_dps = nW * RAD2DEG
    q = W11 * y * y + 2.0 * W12 * y * nW + W22 * nW * nW  # Ellipse.inside's rounding
    ins = exists and q <= r
    in_region = ins if exists else (e <= SETTLE_BOX_DEG and eW_dps <= SETTLE_BOX_DEG)
    if k == 0:
        first = e
    mx_R, mRy, mRx = raise_max(mx_R, mRy, mRx, y, x, e)
    mx_W = nmax(mx_W, eW_dps)
    if ins:
        inside += 1.0
    if not in_region:
        last_out = float(k)
    if in_win:
        if not in_region:
            win_in = 0.0
        wR, wRy, wRx = raise_max(wR, wRy, wRx, y, x, e)
        wW = nmax(wW, eW_dps)
        wq = nmax(wq, q)
    return (first, y, x, eW_dps, mx_R, mRy, mRx, mx_W, inside, last_out, win_in, wR, wRy, wRx,
            wW, wq)


def finish(st: tuple[float, ...]) -> tuple[float, ...]:
    """TraceStats' columns of an accumulator after >= 1 sample: first_eR, last_eR, last_eW,
    max_eR, max_eW, inside, last_out, win_all_in, win_max_eR, win_max_eW, win_max_q."""
    (first, ly, lx, lW, mx_R, _, _, mx_W, inside, last_out, win_in, wR, _, _, wW, wq) = st
    return (first, math.atan2(ly, lx) * RAD2DEG, lW, mx_R, mx_W, inside, last_out, win_in, wR,
            wW, wq)


#: The functions the kernels compile (sitl.kernels.compiled registers each with numba).
KERNELS = (nmax, is_hold, sample_errors, window_start, below, may_raise, raise_max,
           angle_needed, update, update_at, finish)
