"""numpy.percentile's linear percentiles, reproduced to the bit, for the kernels.

The campaign table keeps p50, p95, p99 and the max of each estimator run's estimation errors
(sitl.campaign.stats: ``numpy.percentile``, method 'linear'). The estimator blocks
(sitl.kernels.estimator_blocks) take them in the kernel, per lane, on the core that flew the
lane, instead of handing every error sample back to numpy (82 MB and about 0.3 s of one core
for 1024 lanes of 5 s). The definition stays numpy's; this module computes the same doubles:

- numpy's virtual index (n - 1) q, q = p / 100 (numpy.percentile divides by 100 first), its
  floor i and i + 1 as the two neighbours (both the last index when the virtual index is at
  or above n - 1, the weight then taken from -1, as numpy's ``_get_gamma`` does), the weight
  g = index - i, and numpy's ``_lerp``: a + (b - a) g, or b - (b - a) (1 - g) when g >= 0.5;
- the neighbours are order statistics, and those are the same numbers whichever algorithm
  selects them (numpy's introselect, or ``order_stats`` here: a histogram of the values'
  bit patterns, then a quickselect inside the one bin that holds the rank). One exception,
  which cannot change a result's value, only a zero's sign: -0.0 and +0.0 compare equal,
  numpy returns whichever its partition leaves in place, ``order_stats`` ranks -0.0 first.
  The estimation errors are an angle and a norm, never -0.0;
- a row with a NaN gives NaN for all four, as numpy gives (its partition puts NaNs last).

Plain functions on numpy arrays (CPython runs them too, slowly; sitl.kernels.compiled
registers them with numba). Tested against numpy.percentile, bit for bit, on random, tied,
constant, infinite, negative and NaN rows (tests/unit/test_quantiles.py).
"""

from __future__ import annotations

import math

import numpy as np

#: The percentiles the campaign table keeps of the estimation errors (sitl.campaign.stats).
EST_PERCENTILES: tuple[int, ...] = (50, 95, 99)
#: Bins of order_stats' histogram (a power of two).
NB = 4096
_LOW63 = 0x7FFFFFFFFFFFFFFF


def _key(bits: int) -> int:
    """A float64's bit pattern (as int64) mapped to an int64 in the floats' order (negative
    floats reversed below the positive ones; -0.0 just below +0.0)."""
    return bits if bits >= 0 else ~(bits & _LOW63)


def order_stats(x: np.ndarray, ranks: np.ndarray) -> np.ndarray:
    """The ranks[j]-th smallest values of x (0-based ranks, any order; x a contiguous 1-d
    float64 array without NaN, at least one value; x is left as it was)."""
    n = x.shape[0]
    k = x.view(np.int64)
    lo = hi = _key(k[0])
    for i in range(1, n):
        v = _key(k[i])
        lo = v if v < lo else lo
        hi = v if v > hi else hi
    s = 1  # the bins: keys >> s, fewer than NB of them (s >= 1: hi - lo may not fit in 63 bits)
    while (hi >> s) - (lo >> s) >= NB:
        s += 1
    base = lo >> s
    b = np.empty(n, dtype=np.int64)
    cum = np.zeros(NB + 1, dtype=np.int64)
    for i in range(n):
        bi = (_key(k[i]) >> s) - base
        b[i] = bi
        cum[bi + 1] += 1
    for j in range(NB):
        cum[j + 1] += cum[j]
    out = np.empty(ranks.shape[0])
    buf = np.empty(n)
    held = -1  # the bin whose values buf holds
    for j in range(ranks.shape[0]):
        r = ranks[j]
        bi = np.searchsorted(cum, r, side="right") - 1  # cum[bi] <= r < cum[bi + 1]
        m = cum[bi + 1] - cum[bi]
        if bi != held:
            c = 0
            for i in range(n):
                if b[i] == bi:
                    buf[c] = x[i]
                    c += 1
            held = bi
        out[j] = _select(buf, m, r - cum[bi])
    return out


def _select(a: np.ndarray, m: int, r: int) -> float:
    """The r-th smallest of a[:m] (Hoare's quickselect, median-of-three pivot; a permuted)."""
    lo, hi = 0, m - 1
    while lo < hi:
        x, y, z = a[lo], a[(lo + hi) >> 1], a[hi]
        p = max(min(x, y), min(max(x, y), z))
        i, j = lo, hi
        while i <= j:
            while a[i] < p:
                i += 1
            while a[j] > p:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if r <= j:
            hi = j
        elif r >= i:
            lo = i
        else:
            return a[r]
    return a[r]


def linear_percentiles(x: np.ndarray, percents: tuple[float, ...]) -> np.ndarray:
    """numpy.percentile(x, percents) (method 'linear', ascending percents in [0, 100]) and
    then numpy.max(x): len(percents) + 1 doubles, all NaN for an empty x or one with a NaN."""
    n = x.shape[0]
    m = len(percents)
    out = np.full(m + 1, np.nan)
    if n == 0:
        return out
    top = x[0]
    for i in range(n):
        v = x[i]
        if v != v:
            return out
        top = v if v > top else top
    ranks = np.empty(2 * m, dtype=np.int64)
    gamma = np.empty(m)
    for j in range(m):
        v = (n - 1) * (percents[j] / 100.0)  # numpy: q / 100, then (n - 1) * q
        prev = -1.0 if v >= n - 1 else math.floor(v)  # numpy's _get_indexes
        gamma[j] = v - prev  # numpy's _get_gamma, from the index it will take
        ranks[2 * j] = n - 1 if prev < 0.0 else int(prev)
        ranks[2 * j + 1] = n - 1 if prev < 0.0 else int(prev) + 1
    ab = order_stats(x, ranks)
    for j in range(m):
        a, b, g = ab[2 * j], ab[2 * j + 1], gamma[j]
        d = b - a  # numpy's _lerp
        out[j] = b - d * (1.0 - g) if g >= 0.5 else a + d * g
    out[m] = top
    return out


#: The functions the kernels compile (sitl.kernels.compiled registers each with numba).
KERNELS = (_key, order_stats, _select, linear_percentiles)
