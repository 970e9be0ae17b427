"""sitl.kernels.elementary (the IMU's logarithm, sine and cosine, the estimation errors'
arctangent, in plain arithmetic) against libm (CPython's math, an independent
implementation): within a few units in the last place; and the same doubles on a float, on a
numpy array and compiled (numba)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from sitl.kernels import elementary as el
from sitl.kernels import streams

RNG = random.Random(20261215)
#: Unit draws as sitl.kernels.streams makes them, the edges of ln_unit's range reduction and
#: the midpoints between its table's points (where the nearest point changes), on both sides.
_MID = [0.5 + (i + 0.5) / el.LN_POINTS for i in range(el.LN_POINTS // 2)]
UNITS = ([(RNG.getrandbits(32) + 0.5) * 2.0 ** -32 for _ in range(20_000)]
         + [2.0 ** -33, 2.0 ** -63, 1.0 - 2.0 ** -33, 1.0, 0.5, math.nextafter(1.0, 0.0)]
         + [2.0 ** -s for s in range(1, 34)] + _MID
         + [math.nextafter(m, 0.0) for m in _MID] + [math.nextafter(m, 1.0) for m in _MID])
#: Angles in turns: random, the eighth turns, and the midpoints between sincos_turns' table
#: points on both sides.
_TMID = [(i + 0.5) / el.TURN_POINTS for i in range(el.TURN_POINTS)]
TURNS = ([RNG.random() for _ in range(20_000)] + [k / 8.0 for k in range(8)]
         + [math.nextafter(k / 8.0, 0.0) for k in range(1, 9)] + _TMID
         + [math.nextafter(m, 0.0) for m in _TMID] + [math.nextafter(m, 1.0) for m in _TMID])


def _atan_args() -> list[tuple[float, float]]:
    """(y, x) >= 0 as the estimation errors give them (an error quaternion's |vector part|
    and |scalar part|: y^2 + x^2 = 1, y from 1e-9 to 1), ratios over many decades, and the
    edges of atan2_pos's fold and swap."""
    out = []
    for _ in range(20_000):
        y = 10.0 ** RNG.uniform(-9.0, 0.0)
        out.append((y, math.sqrt(max(0.0, 1.0 - y * y))))
        out.append((RNG.random() * 10.0 ** RNG.uniform(-8, 0),
                    RNG.random() * 10.0 ** RNG.uniform(-8, 0)))
    t = el._TAN_PI_8
    for y, x in ((t, 1.0), (math.nextafter(t, 1.0), 1.0), (math.nextafter(t, 0.0), 1.0),
                 (1.0, 1.0), (1.0, math.nextafter(1.0, 2.0)), (1.0, math.nextafter(1.0, 0.0)),
                 (0.0, 1.0), (1.0, 0.0), (1e-300, 1.0), (1.0, 1e-300), (0.0, 0.0)):
        out.append((y, x))
    return out


ATAN = _atan_args()


def test_ln_unit_is_within_two_ulp_of_libm() -> None:
    worst = max(abs(el.ln_unit(u) - math.log(u)) / math.ulp(math.log(u)) if u != 1.0
                else abs(el.ln_unit(u)) for u in UNITS)
    # the accuracy elementary's docstring states (libm's log is itself within 1 ulp)
    assert worst <= 2.0
    assert el.ln_unit(1.0) == 0.0 and el.ln_unit(0.5) == -math.log(2.0)


def test_sincos_turns_is_within_1e_15_of_libm() -> None:
    # libm's side rounds 2 pi u first: the two differ by that rounding too
    for u in TURNS:
        s, c = el.sincos_turns(u)
        a = 2.0 * math.pi * u
        assert abs(s - math.sin(a)) <= 1e-15 and abs(c - math.cos(a)) <= 1e-15
        # two squares and a sum, each rounded, on values within ~1 ulp: about 2 ulp of 1.0
        assert abs(s * s + c * c - 1.0) <= 4.5e-16
    # the table's quarter turns are exact (its symmetries), and so is h = 0 there
    assert el.sincos_turns(0.0) == (0.0, 1.0)
    assert el.sincos_turns(0.25) == (1.0, 0.0) and el.sincos_turns(0.5) == (0.0, -1.0)
    assert el.sincos_turns(0.75) == (-1.0, 0.0)


def test_atan2_pos_is_within_four_ulp_of_libm() -> None:
    # the accuracy elementary's docstring states ("a few ulp"), held to at 4: its reduction
    # (the ratio, the fold, the half angle) rounds a few times before a series exact to the
    # last bit; 4 was also the worst seen over these and 200,000 random pairs, against libm's
    # atan2 (itself within 1 ulp)
    worst = max(abs(el.atan2_pos(y, x) - math.atan2(y, x)) / math.ulp(math.atan2(y, x))
                for y, x in ATAN if y > 0.0)
    assert worst <= 4.0
    assert el.atan2_pos(0.0, 0.0) == 0.0 and el.atan2_pos(0.0, 1.0) == 0.0
    assert el.atan2_pos(1.0, 1.0) == math.pi / 4 and el.atan2_pos(1.0, 0.0) == math.pi / 2
    assert math.isnan(el.atan2_pos(math.nan, 1.0)) and math.isnan(el.atan2_pos(1.0, math.nan))


def test_arrays_give_the_same_doubles() -> None:
    u = np.array(UNITS)
    assert np.array_equal(el.ln_unit_array(u), [el.ln_unit(x) for x in UNITS])
    v = np.array(TURNS)
    s, c = el.sincos_turns_array(v)
    assert list(zip(s.tolist(), c.tolist(), strict=True)) == [el.sincos_turns(x) for x in TURNS]
    # what the Imu draws: counter-based unit draws on an array (sitl.imu.block_normals)
    b = streams.base_word(3, 5, np.arange(1000, dtype=np.uint64))
    d = streams.unit(b, 0)
    assert np.array_equal(el.ln_unit_array(d), [el.ln_unit(x) for x in d.tolist()])
    y, x = np.array(ATAN).T
    assert el.atan2_pos_array(y, x).tolist() == [el.atan2_pos(a, c) for a, c in ATAN]


def test_compiled_gives_the_same_doubles() -> None:
    numba = pytest.importorskip("numba")
    from sitl.kernels import compiled  # noqa: F401 - registers elementary's functions

    @numba.njit(error_model="numpy")
    def both(u, v, y, x, out):  # pragma: no cover - compiled
        for i in range(u.shape[0]):  # a loop over an array: the vectorised code path
            out[i, 0] = el.ln_unit(u[i])
            out[i, 1], out[i, 2] = el.sincos_turns(v[i])
            out[i, 3] = el.atan2_pos(y[i], x[i])

    n = min(len(UNITS), len(TURNS), len(ATAN))
    u, v = np.array(UNITS[:n]), np.array(TURNS[:n])
    y, x = np.array(ATAN[:n]).T
    out = np.zeros((n, 4))
    both(u, v, np.ascontiguousarray(y), np.ascontiguousarray(x), out)
    assert out[:, 0].tolist() == [el.ln_unit(x) for x in UNITS[:n]]
    assert list(zip(out[:, 1].tolist(), out[:, 2].tolist(), strict=True)) == [
        el.sincos_turns(x) for x in TURNS[:n]]
    assert out[:, 3].tolist() == [el.atan2_pos(a, c) for a, c in ATAN[:n]]


def test_compiled_frexp_is_math_frexp() -> None:
    numba = pytest.importorskip("numba")
    from sitl.kernels import compiled  # noqa: F401 - overloads elementary's frexp

    @numba.njit
    def fields(u, m, e):  # pragma: no cover - compiled
        for i in range(u.shape[0]):
            m[i], e[i] = el._frexp_unit(u[i])

    # unit draws, every power of two of ln_unit's range, their neighbours, and doubles of
    # other magnitudes (any positive normal double)
    u = np.array(UNITS + [math.nextafter(2.0 ** -k, 1.0) for k in range(64)]
                 + [math.nextafter(2.0 ** -k, 0.0) for k in range(64)]
                 + [1e-300, 3.7, 1e300, 2.0 ** -1022, math.ulp(1.0)])
    m, e = np.zeros_like(u), np.zeros(u.shape, dtype=np.int64)
    fields(u, m, e)
    assert list(zip(m.tolist(), e.tolist(), strict=True)) == [math.frexp(x) for x in u.tolist()]
