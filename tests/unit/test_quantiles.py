"""sitl.kernels.quantiles against numpy.percentile (method 'linear') and numpy.max, the
definition the campaign table's estimation columns use (sitl.campaign.stats): the same
doubles, bit for bit, interpreted and compiled, on rows that exercise every branch (one
value, ties, constant rows, a histogram bin holding most of the values, negative values,
infinities, NaN, heavy tails, rows of the estimator lanes' length)."""

from __future__ import annotations

import numpy as np
import pytest

from sitl.kernels import quantiles as kq

P = kq.EST_PERCENTILES
# numpy and the kernels both compute inf - inf on the rows with infinities (NaN, as numpy)
pytestmark = pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")


def _numpy(x: np.ndarray) -> np.ndarray:
    if x.size == 0:
        return np.full(len(P) + 1, np.nan)
    return np.append(np.percentile(x, P), np.max(x))


def _rows() -> list[np.ndarray]:
    rng = np.random.default_rng(20261215)
    rows = [np.array([0.0]), np.array([3.5]), np.array([2.0, 1.0]), np.array([1.0, 1.0, 1.0]),
            np.array([5.0, np.inf, 1.0]), np.array([-np.inf, 0.0, 2.0, np.inf]),
            np.array([1.0, np.nan, 2.0]), np.array([np.nan]), np.zeros(0)]
    for n in (2, 3, 4, 5, 7, 10, 19, 20, 21, 99, 100, 101, 1000, 4750, 5001):
        rows.append(rng.standard_normal(n))  # negative and positive
        rows.append(np.abs(rng.standard_normal(n)) * 3.0)  # an angle error's shape
        rows.append(np.round(rng.exponential(2.0, n), 1))  # many ties
        rows.append(np.exp(rng.uniform(-40.0, 40.0, n)))  # 115 octaves: coarse bins
        rows.append(1.0 + rng.integers(0, 3, n) * 2.0 ** -52)  # three adjacent doubles
    big = np.full(5000, 7.25)
    big[::97] = rng.uniform(0.0, 100.0, big[::97].size)  # one bin holds almost every value
    rows += [big, np.full(4999, 0.125), np.concatenate((np.zeros(3000), rng.random(2000)))]
    return rows


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal doubles (NaN equal to NaN; +-0 by their bits too)."""
    return bool(np.array_equal(a, b, equal_nan=True)
                and np.array_equal(np.signbit(a), np.signbit(b)))


def test_interpreted_functions_give_numpys_doubles() -> None:
    for x in _rows():
        if x.size <= 1000:  # CPython loops: the short rows
            assert _same(kq.linear_percentiles(x.copy(), P), _numpy(x)), x


def test_order_stats_are_the_sorted_values_and_leave_the_row_alone() -> None:
    rng = np.random.default_rng(3)
    x = np.round(rng.standard_normal(500), 2)
    before = x.copy()
    ranks = np.array([499, 0, 250, 250, 251, 17], dtype=np.int64)
    assert np.array_equal(kq.order_stats(x, ranks), np.sort(x)[ranks])
    assert np.array_equal(x, before)


def test_compiled_functions_give_numpys_doubles() -> None:
    pytest.importorskip("numba")
    from sitl.kernels import compiled as kc

    rows = _rows()
    n = max(len(x) for x in rows)
    att = np.zeros((len(rows), 2, n))
    for i, x in enumerate(rows):
        att[i, 0, :x.size] = x
        att[i, 1, :x.size] = x[::-1]
    counts = np.array([x.size for x in rows], dtype=np.int64)
    out = np.full((len(rows), kc.NEST), -1.0)
    kc.est_stats_of(att, counts, out)
    m = len(P) + 1
    for i, x in enumerate(rows):
        assert _same(out[i, :m], _numpy(x)), x
        assert _same(out[i, m:], _numpy(x[::-1])), x


def test_a_zero_is_ranked_by_its_sign() -> None:
    """The one documented difference from numpy's partition: -0.0 ranks below +0.0 (numpy
    may return either for a tie between them; the value compares equal either way)."""
    x = np.array([0.0, -0.0, 1.0])
    assert np.signbit(kq.order_stats(x, np.array([0], dtype=np.int64))[0])
    assert not np.signbit(kq.order_stats(x, np.array([1], dtype=np.int64))[0])
