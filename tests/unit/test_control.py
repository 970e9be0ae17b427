"""The thesis's claims about the errors (Table 3.1), the geometric law (3.21), its Lyapunov
function (3.24)-(3.39) and the robust law (4.13), tested on fcu.math.laws.

Independent references: a numpy reimplementation of the errors and of (3.21) written from
docs/mathematics.md (below, prefixed ``np_``), scipy's expm for rotations, scipy's solve_ivp for the
closed loop, and identities derived in the docstrings.

Gains used for the closed-loop checks: kR = 0.046 N m, kW = 0.0142 N m s, c = 0.002 N m s with
J = diag(0.015, 0.015, 0.025) kg m^2 (the thesis vehicle, lm = 0.015, lM = 0.025). By (3.49)
c must be below min{kW, 4 kW kR lm^2/(kW^2 lM + 4 kR lm^2), sqrt(kR lm)} = min{0.0142,
0.0126586..., 0.026268...} = 0.0126586..., so c = 0.002 is admissible.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from fcu.design import bounds as design
from fcu.math.controller import AttitudeController
from fcu.math.laws import (
    AttitudeErrors,
    Command,
    Gains,
    GeometricLaw,
    RobustBounds,
    RobustLaw,
    attitude_errors,
    lyapunov_V,
)
from fcu.math.mixer import QuadXMixer
from fcu.vehicle import thesis_vehicle

FAST = settings(max_examples=150, deadline=None)

J_THESIS = np.diag([0.015, 0.015, 0.025])
LM, LMAX = 0.015, 0.025
GAINS = Gains(kR=0.046, kW=0.0142, c=0.002)


# --------------------------------------------------------------------------------------------
# Independent numpy reference (from docs/mathematics.md, not from fcu)
# --------------------------------------------------------------------------------------------

def np_hat(s: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -s[2], s[1]], [s[2], 0.0, -s[0]], [-s[1], s[0], 0.0]])


def np_vee(S: np.ndarray) -> np.ndarray:
    """Inverse of np_hat for a skew matrix."""
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def np_expm(s: np.ndarray) -> np.ndarray:
    return scipy.linalg.expm(np_hat(s))


def np_errors(R, Rd, Om, Wd, dWd):  # noqa: ANN001, ANN201 - test helper
    """Psi (3.6), eR (3.8), eW (3.12), alpha_d (3.19) as written in docs/mathematics.md."""
    Psi = 0.5 * np.trace(np.eye(3) - Rd.T @ R)
    eR = 0.5 * np_vee(Rd.T @ R - R.T @ Rd)
    eW = Om - R.T @ Rd @ Wd
    alpha_d = -np_hat(Om) @ R.T @ Rd @ Wd + R.T @ Rd @ dWd
    return Psi, eR, eW, alpha_d


def np_torque(R, Rd, Om, Wd, dWd, J, kR, kW):  # noqa: ANN001, ANN201 - test helper
    """(3.21): M = -kR eR - kW eW + Omega x J Omega + J alpha_d."""
    _, eR, eW, alpha_d = np_errors(R, Rd, Om, Wd, dWd)
    return -kR * eR - kW * eW + np.cross(Om, J @ Om) + J @ alpha_d


def np_V(R, Rd, Om, Wd, J, g: Gains) -> float:  # noqa: ANN001 - test helper
    """(3.24): V = eW.J eW/2 + kR Psi + c eW.eR."""
    Psi, eR, eW, _ = np_errors(R, Rd, Om, Wd, np.zeros(3))
    return float(0.5 * eW @ J @ eW + g.kR * Psi + g.c * eW @ eR)


# --------------------------------------------------------------------------------------------
# Strategies
# --------------------------------------------------------------------------------------------

def _rot(q: tuple[float, ...]) -> np.ndarray:
    return Rotation.from_quat(q).as_matrix()


rotations = st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 4).filter(
    lambda q: np.linalg.norm(q) > 0.1).map(_rot)
unit_vectors = st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 3).filter(
    lambda v: np.linalg.norm(v) > 0.1).map(lambda v: np.array(v) / np.linalg.norm(v))


def _vec(bound: float) -> st.SearchStrategy[np.ndarray]:
    f = st.floats(-bound, bound, allow_nan=False)
    return st.tuples(f, f, f).map(np.array)


rates = _vec(15.0)  # rad/s, beyond the super-acrobatic 750 deg/s
accels = _vec(30.0)  # rad/s^2


def _spd(t: tuple[float, ...]) -> np.ndarray:
    A = np.array(t).reshape(3, 3)
    return 0.02 * (A @ A.T) + np.diag([0.01, 0.012, 0.02])


inertias = st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 9).map(_spd)
positive = st.floats(1e-4, 1.0)


# --------------------------------------------------------------------------------------------
# Errors (3.6)-(3.12): the thesis's claims (3.10), (3.11)
# --------------------------------------------------------------------------------------------

@FAST
@given(rotations, unit_vectors, st.floats(0.0, math.pi))
def test_eR_is_sin_theta_and_Psi_is_one_minus_cos_theta(R: np.ndarray, n: np.ndarray,
                                                       theta: float) -> None:
    """(3.10)-(3.11): with Rd = R exp(theta n), so that Rd^T R = exp(-theta n) rotates by
    theta, Psi = 1 - cos(theta) and |eR| = sin(theta). Direction (derived): eR =
    vee(exp(-theta n) - exp(theta n))/2 = -sin(theta) n by Rodrigues (2.23)."""
    Rd = R @ np_expm(theta * n)
    err = attitude_errors(R, np.zeros(3), Command.of(Rd))
    assert err.Psi == pytest.approx(1.0 - math.cos(theta), abs=1e-12)
    assert math.hypot(*err.eR) == pytest.approx(math.sin(theta), abs=1e-12)
    np.testing.assert_allclose(err.eR, -math.sin(theta) * n, rtol=0, atol=1e-12)


@FAST
@given(rotations, rates, accels)
def test_errors_vanish_at_R_equals_Rd(R: np.ndarray, Wd: np.ndarray, dWd: np.ndarray) -> None:
    """At R = Rd and Omega = Omega_d (the body rates coincide): Psi = 0, eR = 0, eW = 0, and
    alpha_d = dOmega_d (since -Omega x Omega_d = 0)."""
    err = attitude_errors(R, Wd, Command.of(R, Wd, dWd))
    assert err.Psi == pytest.approx(0.0, abs=1e-14)
    np.testing.assert_allclose(err.eR, 0.0, atol=1e-14)
    np.testing.assert_allclose(err.eW, 0.0, atol=1e-13)
    np.testing.assert_allclose(err.alpha_d, dWd, rtol=0, atol=1e-12)


@FAST
@given(rotations, rotations, rates, rates, accels, inertias, positive, positive)
def test_law_3_21_matches_an_independent_numpy_implementation(
        R: np.ndarray, Rd: np.ndarray, Om: np.ndarray, Wd: np.ndarray, dWd: np.ndarray,
        J: np.ndarray, kR: float, kW: float) -> None:
    """The plain-float errors and torque agree with np_errors/np_torque (written from
    docs/mathematics.md) for full (non-diagonal) inertias, whatever the input form (numpy,
    nested lists, tuples)."""
    law = GeometricLaw(Gains(kR, kW, 1e-6), J)
    cmd = Command.of(Rd, Wd, dWd)
    Psi, eR, eW, alpha_d = np_errors(R, Rd, Om, Wd, dWd)
    err = attitude_errors(R, Om, cmd)
    assert err.Psi == pytest.approx(Psi, abs=1e-13)
    np.testing.assert_allclose(err.eR, eR, rtol=0, atol=1e-13)
    np.testing.assert_allclose(err.eW, eW, rtol=0, atol=1e-12)
    np.testing.assert_allclose(err.alpha_d, alpha_d, rtol=0, atol=1e-10)
    expected = np_torque(R, Rd, Om, Wd, dWd, J, kR, kW)
    for R_in, Om_in in ((R, Om), (R.tolist(), Om.tolist()),
                        (tuple(R.ravel().tolist()), tuple(Om.tolist()))):
        np.testing.assert_allclose(law.torque(R_in, Om_in, cmd), expected, rtol=0, atol=1e-11)
    assert lyapunov_V(err, J, GAINS) == pytest.approx(np_V(R, Rd, Om, Wd, J, GAINS),
                                                      rel=1e-12, abs=1e-13)


@FAST
@given(rotations, rotations, rates, rates, inertias)
def test_V_lies_between_the_quadratic_bounds_3_47(R: np.ndarray, Rd: np.ndarray,
                                                  Om: np.ndarray, Wd: np.ndarray,
                                                  J: np.ndarray) -> None:
    """(3.43)-(3.44), i.e. (3.47) with the 1/2 factors kept: z^T M1 z/2 <= V <= z^T M2 z/2 with
    b = 2/(2 - psi), for Psi <= psi < 2 (here psi = Psi itself), z = (|eR|, |eW|), M1, M2 of
    (3.45)-(3.46) from fcu.design.bounds with lm, lM the extreme eigenvalues of J. Derivation: Psi =
    |eR|^2/(2 - Psi) by (3.41), so |eR|^2/2 <= Psi <= |eR|^2/(2 - psi) (3.42), and
    |c eW.eR| <= c |eW||eR|."""
    err = attitude_errors(R, Om, Command.of(Rd, Wd))
    if err.Psi > 2.0 - 1e-6:
        return
    lam = np.linalg.eigvalsh(J)
    g = Gains(0.046, 0.0142, 0.002)
    value = lyapunov_V(err, J, g)
    z = np.array([math.hypot(*err.eR), math.hypot(*err.eW)])
    m = design.lyapunov_matrices(g.kR, g.kW, g.c, lam[0], lam[-1], b=2.0 / (2.0 - err.Psi))
    tol = 1e-12 * (1.0 + value)
    assert 0.5 * z @ m["M1"] @ z <= value + tol
    assert value <= 0.5 * z @ m["M2"] @ z + tol


# --------------------------------------------------------------------------------------------
# Closed loop with exact measurements
# --------------------------------------------------------------------------------------------

def command(t: float, Rd0: np.ndarray, w1: np.ndarray, w2: np.ndarray):  # noqa: ANN201
    """A time-varying command Rd(t) = Rd0 exp(t w1) exp(t w2).

    Derived: Rd^T Rd' = exp(-t w2)^ w1^ exp(t w2) + w2^, so Omega_d = exp(-t w2) w1 + w2, and
    dOmega_d = -w2 x exp(-t w2) w1 = -w2 x Omega_d (nonzero and time-varying unless w1 || w2).
    test_command_is_consistent checks this by finite differences.
    """
    B = np_expm(t * w2)
    Rd = Rd0 @ np_expm(t * w1) @ B
    Wd = B.T @ w1 + w2
    return Rd, Wd, -np.cross(w2, Wd)


def plant_rhs(law: GeometricLaw, J: np.ndarray, cmd_args: tuple):  # noqa: ANN201
    """R' = R hat(Omega), J Omega' = -Omega x J Omega + M (3.3-3.4) with M = law at (R, Omega)
    recomputed continuously (no sampling, no measurement error)."""
    J_inv = np.linalg.inv(J)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        R = y[:9].reshape(3, 3)
        Om = y[9:]
        Rd, Wd, dWd = command(t, *cmd_args)
        M = np.array(law.torque(R, Om, Command.of(Rd, Wd, dWd)))
        dOm = J_inv @ (-np.cross(Om, J @ Om) + M)
        return np.concatenate([(R @ np_hat(Om)).ravel(), dOm])

    return rhs


def _scenario(seed: int, J: np.ndarray, psi0: float, rate: float):  # noqa: ANN202
    """Random initial state with Psi(0) = psi0 and a random time-varying command."""
    rng = np.random.default_rng(seed)
    Rd0 = Rotation.random(random_state=rng).as_matrix()
    w1, w2 = rng.normal(size=3) * 0.5, rng.normal(size=3) * 0.3
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    R0 = Rd0 @ np_expm(math.acos(1.0 - psi0) * n)  # Psi = 1 - cos(theta)
    Om0 = rng.normal(size=3) * rate
    return np.concatenate([R0.ravel(), Om0]), (Rd0, w1, w2)


def test_command_is_consistent() -> None:
    """The command of ``command`` satisfies Rd' = Rd hat(Omega_d) and Omega_d' = dOmega_d
    (central differences, h = 1e-5: truncation ~h^2 = 1e-10, round-off ~1e-16/h = 1e-11)."""
    rng = np.random.default_rng(3)
    args = (Rotation.random(random_state=rng).as_matrix(), rng.normal(size=3),
            rng.normal(size=3))
    h, t = 1e-5, 0.7
    Rd, Wd, dWd = command(t, *args)
    Rp, Wp, _ = command(t + h, *args)
    Rm, Wm, _ = command(t - h, *args)
    np.testing.assert_allclose((Rp - Rm) / (2 * h), Rd @ np_hat(Wd), atol=1e-8)
    np.testing.assert_allclose((Wp - Wm) / (2 * h), dWd, atol=1e-8)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("J", [J_THESIS, _spd(tuple(np.linspace(-0.9, 0.8, 9)))],
                         ids=["thesis-J", "full-J"])
def test_error_dynamics_3_29_and_3_18(seed: int, J: np.ndarray) -> None:
    """With exact measurements the closed loop obeys J eW' = -kR eR - kW eW (3.29), and also
    eR' = E eW with E = (tr(Rd^T R) I - R^T Rd)/2 (3.18, Table 3.1) and Psi' = eR.eW (3.15).

    Check: integrate the plant (3.3-3.4) under GeometricLaw for a time-varying command with
    solve_ivp (DOP853, rtol = atol = 1e-13) from a random state at t0 to t0 +- h, t0 +- 2h,
    h = 1e-3 s, and differentiate eW, eR, Psi (computed with the numpy reference) by the
    five-point stencil. Its truncation error is h^4 f^(5)/30 ~ 1e-13 here, the integration
    error contributes ~1e-13/h = 1e-10; the derivatives are O(1..100) rad/s^2, so a 1e-7
    absolute tolerance is loose for the method yet far below any modelling error (a sign slip
    in alpha_d changes eW' by 2 |Omega x Omega_d| ~ 1 rad/s^2)."""
    law = GeometricLaw(GAINS, J)
    y0, args = _scenario(seed, J, psi0=1.2, rate=1.5)
    rhs = plant_rhs(law, J, args)
    t0, h = 0.3, 1e-3
    fwd = solve_ivp(rhs, (t0, t0 + 2 * h), y0, method="DOP853", rtol=1e-13, atol=1e-13,
                    t_eval=[t0 + h, t0 + 2 * h])
    bwd = solve_ivp(rhs, (t0, t0 - 2 * h), y0, method="DOP853", rtol=1e-13, atol=1e-13,
                    t_eval=[t0 - h, t0 - 2 * h])
    states = [bwd.y[:, 1], bwd.y[:, 0], y0, fwd.y[:, 0], fwd.y[:, 1]]
    times = [t0 - 2 * h, t0 - h, t0, t0 + h, t0 + 2 * h]

    def errs(t: float, y: np.ndarray):  # noqa: ANN202
        Rd, Wd, dWd = command(t, *args)
        return np_errors(y[:9].reshape(3, 3), Rd, y[9:], Wd, dWd)

    series = [errs(t, y) for t, y in zip(times, states, strict=True)]

    def d5(k: int) -> np.ndarray:
        f = [np.asarray(s[k]) for s in series]
        return (f[0] - 8 * f[1] + 8 * f[3] - f[4]) / (12 * h)

    Psi, eR, eW, _ = series[2]
    R = y0[:9].reshape(3, 3)
    Rd = command(t0, *args)[0]
    expected_dW = np.linalg.solve(J, -GAINS.kR * eR - GAINS.kW * eW)
    assert np.linalg.norm(expected_dW) > 0.1  # the check is not vacuous
    np.testing.assert_allclose(d5(2), expected_dW, rtol=0, atol=1e-7)
    E = 0.5 * (np.trace(Rd.T @ R) * np.eye(3) - R.T @ Rd)
    np.testing.assert_allclose(d5(1), E @ eW, rtol=0, atol=1e-8)
    assert float(d5(0)) == pytest.approx(float(eR @ eW), abs=1e-8)


def _V_rate(law: GeometricLaw, J: np.ndarray, t: float, y: np.ndarray, args: tuple,
            h: float = 1e-5) -> float:
    """dV/dt along the exact closed-loop vector field at (t, y), by a central difference on the
    curve s -> (R exp(s Omega), Omega + s Omega', t + s), which passes through the state with
    velocity (R hat(Omega), Omega', 1). V from fcu (attitude_errors + lyapunov_V). Error
    ~h^2 V''' + 1e-17/h: below 1e-11 for these magnitudes."""
    R, Om = y[:9].reshape(3, 3), y[9:]
    dOm = plant_rhs(law, J, args)(t, y)[9:]

    def V(s: float) -> float:
        Rd, Wd, dWd = command(t + s, *args)
        err = attitude_errors(R @ np_expm(s * Om), Om + s * dOm, Command.of(Rd, Wd, dWd))
        return lyapunov_V(err, J, law.gains)

    return (V(h) - V(-h)) / (2 * h)


def _zWz(y: np.ndarray, t: float, args: tuple) -> float:
    Rd, Wd, dWd = command(t, *args)
    _, eR, eW, _ = np_errors(y[:9].reshape(3, 3), Rd, y[9:], Wd, dWd)
    z = np.array([np.linalg.norm(eR), np.linalg.norm(eW)])
    W = design.lyapunov_matrices(GAINS.kR, GAINS.kW, GAINS.c, LM, LMAX)["W"]
    return float(z @ W @ z)


@pytest.mark.parametrize("seed,psi0,rate", [(10, 0.5, 0.5), (11, 1.5, 1.0), (12, 1.95, 2.0),
                                            (13, 1.0, 3.0)])
def test_V_decreases_along_the_closed_loop(seed: int, psi0: float, rate: float) -> None:
    """(3.39): for admissible gains (c < c_limit, checked) V decreases along every trajectory
    of the exact closed loop; and at sampled points dV/dt <= -z^T W z (W of 3.38 from
    fcu.design.bounds.lyapunov_matrices). Random initial states with Psi(0) in [0.5, 1.95] (< 2) and
    rates up to a few rad/s, time-varying command, solve_ivp (DOP853, rtol 1e-10) over 6 s.

    Tolerances: V is O(0.01..0.1) J and integration error ~1e-10 relative, so consecutive
    samples must satisfy V[k+1] <= V[k] + 1e-12; the rate bound is checked to 1e-10 W (the
    finite-difference error of _V_rate is below 1e-11)."""
    GAINS.check(LM, LMAX)
    law = GeometricLaw(GAINS, J_THESIS)
    y0, args = _scenario(seed, J_THESIS, psi0, rate)
    rhs = plant_rhs(law, J_THESIS, args)
    ts = np.linspace(0.0, 6.0, 121)
    sol = solve_ivp(rhs, (0.0, 6.0), y0, method="DOP853", rtol=1e-10, atol=1e-12, t_eval=ts)
    assert sol.success
    V = []
    for t, y in zip(sol.t, sol.y.T, strict=True):
        Rd, Wd, dWd = command(t, *args)
        V.append(lyapunov_V(attitude_errors(y[:9].reshape(3, 3), y[9:],
                                            Command.of(Rd, Wd, dWd)), J_THESIS, GAINS))
    V = np.array(V)
    assert V[0] > 0.0
    assert np.all(np.diff(V) <= 1e-12), f"V increased: max step {np.diff(V).max():.3g}"
    assert V[-1] < 0.9 * V[0]
    for k in range(0, len(ts), 10):
        y, t = sol.y[:, k], sol.t[k]
        rate_V = _V_rate(law, J_THESIS, t, y, args)
        bound = -_zWz(y, t, args)
        assert bound < 0.0
        assert rate_V <= bound + 1e-10, (t, rate_V, bound)


@settings(max_examples=100, deadline=None)
@given(rotations, rotations, rates, _vec(1.0), _vec(1.0), st.floats(0.0, 5.0))
def test_V_rate_bound_3_39_at_random_states(R: np.ndarray, Rd0: np.ndarray, Om: np.ndarray,
                                            w1: np.ndarray, w2: np.ndarray, t: float) -> None:
    """dV/dt <= -z^T W z (3.36-3.39) holds at every state of the exact closed loop, not only
    on the trajectories above: the derivation uses only |E| <= 1 (3.28) and the eigenvalue
    bounds of J. Random R, Omega (up to 15 rad/s) and time-varying commands; same
    tolerance reasoning as above (scaled by the size of z^T W z)."""
    args = (Rd0, w1, w2)
    y = np.concatenate([R.ravel(), Om])
    law = GeometricLaw(GAINS, J_THESIS)
    zWz = _zWz(y, t, args)
    assert _V_rate(law, J_THESIS, t, y, args, h=1e-6) <= -zWz + 1e-10 + 1e-7 * zWz


# --------------------------------------------------------------------------------------------
# The robust law (4.13), (4.30)
# --------------------------------------------------------------------------------------------

def _errors(eR: np.ndarray, eW: np.ndarray) -> AttitudeErrors:
    return AttitudeErrors(0.5, tuple(eR), tuple(eW), (0.0, 0.0, 0.0))


@FAST
@given(_vec(1.0), rates, inertias, st.floats(0.0, 1.0), st.floats(0.0, 1.0),
       st.floats(1e-6, 1.0))
@example(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.diag([0.01, 0.012, 0.02]), 0.0,
         9.413401477658171e-161, 1e-6)  # a bound whose squares are subnormal (CI, 2026-12-15)
def test_mu_is_bounded_by_deltaR_plus_deltaE(eR: np.ndarray, eW: np.ndarray, J: np.ndarray,
                                             dR: float, dE: float, a: float) -> None:
    """(4.30): mu = -(deltaR + deltaE) eA/(|eA| + a), eA = eW + c J^-1 eR (4.24/4.25), so
    |mu| = (deltaR + deltaE) |eA|/(|eA| + a) < deltaR + deltaE for a > 0, and mu opposes eA.
    Reference eA from numpy."""
    g = Gains(0.046, 0.0142, 0.002)
    law = RobustLaw(g, J, RobustBounds(dR, dE, a))
    mu = np.array(law.mu(_errors(eR, eW)))
    eA = eW + g.c * np.linalg.solve(J, eR)
    D = dR + dE
    expected = -D * eA / (np.linalg.norm(eA) + a)
    np.testing.assert_allclose(mu, expected, rtol=1e-12, atol=1e-15)
    # |mu| by math.hypot (scaled): numpy's norm squares first, and for bounds near 1e-160
    # the squares are subnormal and lose digits (|mu| came out above D by 1e-5 relative)
    if D > 0.0:
        assert math.hypot(*mu) < D
    else:
        assert math.hypot(*mu) == 0.0


def test_mu_approaches_its_bound_for_large_errors() -> None:
    """|mu| -> deltaR + deltaE as |eA|/a -> infinity: with |eA| = 1e6 a, |mu| = D/(1 + 1e-6)."""
    a = 1e-3
    law = RobustLaw(GAINS, J_THESIS, RobustBounds(0.01, 0.1, a))
    mu = law.mu(_errors(np.zeros(3), np.array([1e3, 0.0, 0.0])))
    assert math.hypot(*mu) == pytest.approx(0.11 / (1.0 + 1e-6), rel=1e-12)


@FAST
@given(rotations, rotations, rates, rates, accels, inertias, st.floats(1e-6, 1.0))
def test_robust_law_reduces_to_geometric_without_bounds(
        R: np.ndarray, Rd: np.ndarray, Om: np.ndarray, Wd: np.ndarray, dWd: np.ndarray,
        J: np.ndarray, a: float) -> None:
    """With deltaR = deltaE = 0 the robust term vanishes and (4.13) is (3.21) exactly; with
    nonzero bounds the difference is exactly mu."""
    cmd = Command.of(Rd, Wd, dWd)
    M_geo = GeometricLaw(GAINS, J).torque(R, Om, cmd)
    assert RobustLaw(GAINS, J, RobustBounds(0.0, 0.0, a)).torque(R, Om, cmd) == M_geo
    robust = RobustLaw(GAINS, J, RobustBounds(0.02, 0.2, a))
    mu = robust.mu(attitude_errors(R, Om, cmd))
    np.testing.assert_allclose(np.subtract(robust.torque(R, Om, cmd), M_geo), mu, rtol=1e-9,
                               atol=1e-15)


def test_robust_bounds_refused_when_invalid() -> None:
    for bounds in (RobustBounds(0.1, 0.1, 0.0), RobustBounds(-0.1, 0.1, 0.1),
                   RobustBounds(0.1, -0.1, 0.1)):
        with pytest.raises(ValueError, match="a > 0"):
            RobustLaw(GAINS, J_THESIS, bounds)


def test_robust_bounds_for_the_thesis_design() -> None:
    """RobustBounds.for_design: deltaE of (4.22) computed by hand for the acrobatic mode
    (120 deg/s, 120 deg/s, 180 deg/s^2), kappa = 0.7 deg, chi = 0.3 deg/s, lM = 0.025;
    deltaR = deltaE/10 (Table 7.1); a of (4.27)."""
    d = math.pi / 180
    W, Wd, dWd, kap, chi = 120 * d, 120 * d, 180 * d, 0.7 * d, 0.3 * d
    g = GAINS
    dE = (2 * math.sin(kap / 2) * (g.kR + g.kW * Wd + 0.025 * (W * Wd + dWd))
          + (0.025 * (W + Wd) + g.kW) * chi)
    a = 2 * math.sin(kap / 2) * Wd + g.c / 0.015 * chi
    b = RobustBounds.for_design(g, design.DesignProblem())
    assert b.deltaE == pytest.approx(dE, rel=1e-12)
    assert b.deltaR == pytest.approx(dE / 10, rel=1e-12)
    assert b.a == pytest.approx(a, rel=1e-12)


# --------------------------------------------------------------------------------------------
# Gains.check (3.49)
# --------------------------------------------------------------------------------------------

def _c_limit_by_hand(kR: float, kW: float, lm: float, lM: float) -> float:
    """(3.49) written out: min{kW, 4 kW kR lm^2/(kW^2 lM + 4 kR lm^2), sqrt(kR lm)}."""
    return min(kW, 4 * kW * kR * lm**2 / (kW**2 * lM + 4 * kR * lm**2), math.sqrt(kR * lm))


def test_c_limit_of_the_example_gains() -> None:
    """For kR = 0.046, kW = 0.0142, lm = 0.015, lM = 0.025 the middle term of (3.49) binds:
    5.8788e-7/4.6441e-5 = 0.01265864 (< kW = 0.0142 < sqrt(kR lm) = 0.02627)."""
    limit = float(design.c_limit(0.046, 0.0142, LM, LMAX))
    assert limit == pytest.approx(_c_limit_by_hand(0.046, 0.0142, LM, LMAX), rel=1e-14)
    assert limit == pytest.approx(0.01265864, rel=1e-6)


@FAST
@given(st.floats(1e-4, 10.0), st.floats(1e-4, 10.0), st.floats(1e-3, 1.0),
       st.floats(1.0, 3.0), st.floats(0.0, 2.0))
def test_gains_check_enforces_3_49(kR: float, kW: float, lm: float, ratio: float,
                                   frac: float) -> None:
    """c < c_limit passes, c >= c_limit is refused with a message naming c and (3.49)."""
    lM = lm * ratio
    limit = _c_limit_by_hand(kR, kW, lm, lM)
    c = frac * limit
    if c <= 0.0:
        return
    g = Gains(kR, kW, c)
    if frac < 1.0 - 1e-9:
        g.check(lm, lM)
    elif frac > 1.0 + 1e-9:
        with pytest.raises(ValueError, match=r"^c = .*\(3\.49\)"):
            g.check(lm, lM)


def test_gains_check_refuses_c_at_the_limit() -> None:
    """(3.49) is strict: c equal to the limit is refused."""
    limit = float(design.c_limit(0.046, 0.0142, LM, LMAX))
    with pytest.raises(ValueError, match=r"\(3\.49\)"):
        Gains(0.046, 0.0142, limit).check(LM, LMAX)
    Gains(0.046, 0.0142, limit * (1 - 1e-12)).check(LM, LMAX)


@pytest.mark.parametrize("field", ["kR", "kW", "c"])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, -math.inf])
def test_gains_check_refuses_non_positive_gains(field: str, bad: float) -> None:
    """Non-positive or non-finite gains are refused with a message that starts with the
    field's name."""
    values = {"kR": 0.046, "kW": 0.0142, "c": 0.002}
    values[field] = bad
    with pytest.raises(ValueError, match=rf"^{field} = .*positive"):
        Gains(**values).check(LM, LMAX)


# --------------------------------------------------------------------------------------------
# One controller tick (fcu.math.controller)
# --------------------------------------------------------------------------------------------

@settings(max_examples=50, deadline=None)
@given(rotations, rates)
def test_tick_is_law_then_mixer_then_controls(R: np.ndarray, Om: np.ndarray) -> None:
    """AttitudeController.tick = GeometricLaw torque -> QuadXMixer.mix -> controls, on the
    thesis vehicle at hover thrust m g = 9.81 N."""
    v = thesis_vehicle()
    law = GeometricLaw(GAINS, v.J)
    mixer = QuadXMixer(v.arm_m, v.km_m, v.fmax_n)
    cmd = Command.of(np.eye(3))
    out = AttitudeController(law, mixer).tick(R, Om, cmd, 9.81)
    M = law.torque(R, Om, cmd)
    assert out.torque == M
    assert out.mix == mixer.mix(9.81, M)
    np.testing.assert_allclose(mixer.forces_from_controls(out.controls), out.mix.forces,
                               rtol=1e-12, atol=1e-12)
