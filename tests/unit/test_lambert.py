"""fcu.design.lambert: W0 without scipy, scipy.special.lambertw's result to the bit.

Checked on every argument the gain searches pass to W0 (TsMAX (5.16) of the ceiling and the
10 ms designs of the three flight modes under both readings), on random arguments over the
whole real domain (branch-point, Pade and asymptotic starts) and on the special values; the
emulated fma against exact rational arithmetic; and the designs themselves: the same gains
with scipy's W0 and with ours.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from fcu.design import bounds, lambert, search
from fcu.design.search import InfeasibleError
from fcu.vehicle import thesis_vehicle
from sitl.scenarios import problem_for

scipy_special = pytest.importorskip("scipy.special")

PROBLEMS = [problem_for(thesis_vehicle(), m, r) for m in ("stable", "acrobatic",
                                                          "super-acrobatic")
            for r in ("thesis", "corrected")]


def _scipy_w0(x: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"):
        return np.real(scipy_special.lambertw(x, 0))


def _bits(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=float).view(np.int64)


def _designs(monkeypatch: pytest.MonkeyPatch, w0) -> tuple[list[np.ndarray], list]:  # noqa: ANN001
    """The W0 arguments and the designs of the searches of PROBLEMS, with W0 = w0."""
    seen: list[np.ndarray] = []

    def spy(x: np.ndarray) -> np.ndarray:
        seen.append(np.array(x, dtype=float).ravel())
        return w0(x)

    monkeypatch.setattr(bounds, "lambert_w0", spy)
    out = []
    for p in PROBLEMS:
        for ask in (lambda p=p: search.ceiling(p), lambda p=p: search.best_for_ts(p, 0.01)):
            try:
                d = ask()
                out.append((d.kR, d.kW, d.c, d.ts_max))
            except InfeasibleError as exc:
                out.append(str(exc))
    return seen, out


def test_the_design_arguments_give_scipy_s_bits_and_so_the_same_designs(
        monkeypatch: pytest.MonkeyPatch) -> None:
    seen, ours = _designs(monkeypatch, lambert.lambert_w0)
    x = np.concatenate(seen)
    assert x.size > 10_000
    assert np.array_equal(_bits(lambert.lambert_w0(x)), _bits(_scipy_w0(x)))
    _, theirs = _designs(monkeypatch, _scipy_w0)
    assert ours == theirs


def test_random_arguments_over_the_domain_give_scipy_s_bits() -> None:
    rng = np.random.default_rng(11)
    x = np.concatenate([rng.uniform(-math.exp(-1.0), 1.5, 100_000),  # branch point, Pade
                        np.exp(rng.uniform(math.log(1.5), math.log(1e300), 50_000)),  # asy
                        10.0 ** rng.uniform(-300.0, -1.0, 20_000),
                        [0.0, -0.0, 1.0, 0.5, 1.5, 2.0, -0.36787944117144233, math.inf]])
    assert np.array_equal(_bits(lambert.lambert_w0(x)), _bits(_scipy_w0(x)))
    w = lambert.lambert_w0(x[:1000])
    assert np.allclose(w * np.exp(w), x[:1000], rtol=1e-14, atol=1e-300)


def test_the_python_float_path_gives_the_same_bits() -> None:
    """A few arguments (the searches' scalar evaluations) go through Python floats."""
    rng = np.random.default_rng(12)
    x = np.concatenate([rng.uniform(-math.exp(-1.0), 1.5, 3000),
                        np.exp(rng.uniform(math.log(1.5), math.log(1e300), 1000)),
                        [0.0, -0.0, 1.0, 0.5, 2.0, -0.36787944117144233, math.inf, math.nan,
                         -1.0]])
    one_by_one = np.array([lambert.lambert_w0(v) for v in x])
    assert len(x) > lambert.FLOAT_PATH_MAX
    assert np.array_equal(_bits(one_by_one), _bits(lambert.lambert_w0(x)))
    small = x[:lambert.FLOAT_PATH_MAX]
    assert np.array_equal(_bits(lambert.lambert_w0(small)), _bits(_scipy_w0(small)))


def test_outside_the_domain_is_nan() -> None:
    assert np.all(np.isnan(lambert.lambert_w0(np.array([-1.0, -0.368, math.nan, -math.inf]))))
    assert isinstance(lambert.lambert_w0(0.5), np.float64)


def test_the_emulated_fma_rounds_once() -> None:
    rng = np.random.default_rng(5)
    a = rng.normal(size=5000) * 10.0 ** rng.uniform(-8, 8, 5000)
    b = rng.normal(size=5000)
    c = rng.normal(size=5000) * 10.0 ** rng.uniform(-8, 8, 5000)
    exact = [float(Fraction(x) * Fraction(y) + Fraction(z)) for x, y, z in zip(a, b, c,
                                                                              strict=True)]
    assert np.array_equal(_bits(lambert.fma(a, b, c)), _bits(np.array(exact)))
    # a case where a b + c rounded twice differs from once
    x = 1.0 + 2.0 ** -30
    assert float(lambert.fma(x, x, -1.0)) == float(Fraction(x) ** 2 - 1)
    assert float(lambert.fma(x, x, -1.0)) != x * x - 1.0
