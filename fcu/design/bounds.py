"""The design mathematics of the thesis, in one module (used by the fcu and by the tools).

Everything is vectorised over the gains (kR, kW, c): pass floats or numpy arrays that broadcast
together. Units are SI throughout: kR in N m, kW and c in N m s, inertia in kg m^2, angles in
rad, rates in rad/s, accelerations in rad/s^2, torques in N m, times in s. Degrees appear only in
the error measure e (7.1-7.2), which the thesis defines in degrees and deg/s.

Two readings of the printed Table 5.1 (docs/mathematics.md, "Ambiguities"):

- ``thesis`` (default): c4 = sqrt(c^2 + (c + lm)^2) as printed, b = 1 in M2.
- ``corrected``: c4 = sqrt(c^2 + (c + lM)^2) as (5.37) implies, b = 2/(2 - psi) from (3.44).

Both drop the 1/2 factors of M1 and M2 (they cancel in sqrt(c1/c2)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from fcu.design.lambert import lambert_w0  # re-exported: design.lambert_w0, scipy's W0
from fcu.math.units import DEG  # re-exported: design.DEG

ArrayLike = float | np.ndarray


class Reading(StrEnum):
    """Which reading of the ambiguous Table 5.1 to use (docs/mathematics.md)."""

    THESIS = "thesis"
    CORRECTED = "corrected"


@dataclass(frozen=True)
class Conventions:
    """A reading of the print plus its free parameter psi (the sublevel Psi <= psi < 2, 3.25)."""

    reading: Reading = Reading.THESIS
    psi: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 < self.psi < 2.0:
            raise ValueError(f"psi must be in (0, 2), got {self.psi}")

    @property
    def b(self) -> float:
        """The factor b of M2 (3.46): 1 as printed, 2/(2 - psi) from (3.44) when corrected."""
        return 1.0 if self.reading is Reading.THESIS else 2.0 / (2.0 - self.psi)

    @property
    def name(self) -> str:
        return self.reading.value


@dataclass(frozen=True)
class FlightMode:
    """Bounds (4.6)-(4.8) of a flight mode, in rad/s and rad/s^2."""

    name: str
    Omega_max: float
    Omegad_max: float
    dOmegad_max: float

    @classmethod
    def from_degrees(cls, name: str, omega_dps: float, omegad_dps: float,
                     domegad_dps2: float) -> FlightMode:
        return cls(name, omega_dps * DEG, omegad_dps * DEG, domegad_dps2 * DEG)


#: The three flight modes of ch. 7 (Tables 7.2-7.4).
MODES: dict[str, FlightMode] = {
    "stable": FlightMode.from_degrees("stable", 15.0, 15.0, 60.0),
    "acrobatic": FlightMode.from_degrees("acrobatic", 120.0, 120.0, 180.0),
    "super-acrobatic": FlightMode.from_degrees("super-acrobatic", 750.0, 750.0, 1500.0),
}


@dataclass(frozen=True)
class DesignProblem:
    """What the design needs: inertia bounds, navigation error bounds, a flight mode.

    lambda_min, lambda_max: smallest and largest eigenvalue of J (kg m^2).
    kappa_max: attitude measurement misalignment bound (rad, 4.4).
    chi_max: rate measurement error bound (rad/s, 4.5).
    delta_r: unmodelled torque bound (N m, 4.1); None means deltaE/10 as in Table 7.1.
    """

    lambda_min: float = 0.015
    lambda_max: float = 0.025
    kappa_max: float = 0.7 * DEG
    chi_max: float = 0.3 * DEG
    mode: FlightMode = field(default_factory=lambda: MODES["acrobatic"])
    delta_r: float | None = None
    conventions: Conventions = field(default_factory=Conventions)

    def __post_init__(self) -> None:
        checks = [
            ("lambda_min", self.lambda_min, "a positive inertia eigenvalue in kg m^2"),
            ("lambda_max", self.lambda_max, "a positive inertia eigenvalue in kg m^2"),
        ]
        for name, value, allowed in checks:
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: {value!r} is not allowed; expected {allowed}")
        if self.lambda_min > self.lambda_max:
            raise ValueError(
                f"lambda_min: {self.lambda_min} is above lambda_max {self.lambda_max}; "
                "expected lambda_min <= lambda_max"
            )
        nonneg = [
            ("kappa_max", self.kappa_max), ("chi_max", self.chi_max),
            ("Omega_max", self.mode.Omega_max), ("Omegad_max", self.mode.Omegad_max),
            ("dOmegad_max", self.mode.dOmegad_max),
        ]
        if self.delta_r is not None:
            nonneg.append(("delta_r", self.delta_r))
        for name, value in nonneg:
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: {value!r} is not allowed; expected a finite value >= 0")
        if self.kappa_max >= math.pi:
            raise ValueError(f"kappa_max: {self.kappa_max!r} rad is not allowed; expected < pi")

    def with_(self, **changes: object) -> DesignProblem:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


# --------------------------------------------------------------------------------------------
# Restriction on c and the Lyapunov matrices (ch. 3)
# --------------------------------------------------------------------------------------------

def c_limit(kR: ArrayLike, kW: ArrayLike, lm: float, lM: float) -> np.ndarray:
    """Upper bound on the cross gain c (3.49): min{kW, 4 kW kR lm^2/(kW^2 lM + 4 kR lm^2),
    sqrt(kR lm)}."""
    kR = np.asarray(kR, dtype=float)
    kW = np.asarray(kW, dtype=float)
    middle = 4.0 * kW * kR * lm**2 / (kW**2 * lM + 4.0 * kR * lm**2)
    return np.minimum(np.minimum(kW, middle), np.sqrt(kR * lm))


def W_entries(kR: ArrayLike, kW: ArrayLike, c: ArrayLike, lm: float, lM: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Entries (W11, W12, W22) of the symmetric matrix W (3.38)."""
    kR, kW, c = (np.asarray(v, dtype=float) for v in (kR, kW, c))
    return c * kR / lM, -c * kW / (2.0 * lm), kW - c


def _eig2(a11: np.ndarray, a12: np.ndarray, a22: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest and largest eigenvalue of the symmetric 2x2 [[a11, a12], [a12, a22]]."""
    mean = 0.5 * (a11 + a22)
    rad = np.sqrt((0.5 * (a11 - a22)) ** 2 + a12**2)
    return mean - rad, mean + rad


def lyapunov_matrices(kR: ArrayLike, kW: ArrayLike, c: ArrayLike, lm: float, lM: float,
                      b: float = 1.0) -> dict[str, np.ndarray]:
    """M1 (3.45), M2 (3.46) and W (3.38) as arrays of shape (..., 2, 2)."""
    kR, kW, c = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (kR, kW, c)))
    W11, W12, W22 = W_entries(kR, kW, c, lm, lM)
    def mat(a11, a12, a22):  # noqa: ANN001, ANN202 - local helper
        m = np.empty(a11.shape + (2, 2))
        m[..., 0, 0], m[..., 0, 1], m[..., 1, 0], m[..., 1, 1] = a11, a12, a12, a22
        return m
    return {
        "M1": mat(kR, -c, np.full_like(kR, lm)),
        "M2": mat(b * kR, c, np.full_like(kR, lM)),
        "W": mat(W11, W12, W22),
    }


# --------------------------------------------------------------------------------------------
# Robustness bounds and the ellipse (ch. 4)
# --------------------------------------------------------------------------------------------

def deltaE(kR: ArrayLike, kW: ArrayLike, p: DesignProblem) -> np.ndarray:
    """Bound on the torque error propagated from the measurements, N m (4.22)."""
    m = p.mode
    s = 2.0 * math.sin(p.kappa_max / 2.0)
    kR = np.asarray(kR, dtype=float)
    kW = np.asarray(kW, dtype=float)
    return (s * (kR + kW * m.Omegad_max
                 + p.lambda_max * (m.Omega_max * m.Omegad_max + m.dOmegad_max))
            + (p.lambda_max * (m.Omega_max + m.Omegad_max) + kW) * p.chi_max)  # (4.22)


def deltaR(dE: ArrayLike, p: DesignProblem) -> np.ndarray:
    """Unmodelled torque bound, N m: the given one, or deltaE/10 (Table 7.1)."""
    dE = np.asarray(dE, dtype=float)
    return dE / 10.0 if p.delta_r is None else np.full_like(dE, p.delta_r)


def a_bound(c: ArrayLike, p: DesignProblem) -> np.ndarray:
    """Bound a on |eA_bar - eA|, rad/s (4.27): 2 sin(kappa/2) Wd + (c/lm) chi."""
    c = np.asarray(c, dtype=float)
    return 2.0 * math.sin(p.kappa_max / 2.0) * p.mode.Omegad_max + c / p.lambda_min * p.chi_max


def ellipse_extremes(W11: np.ndarray, W12: np.ndarray, W22: np.ndarray, r: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Extremal points of the ellipse z^T W z = r (4.38): x_max = sqrt(r (W^-1)_11) (|eR|,
    unitless) and y_max = sqrt(r (W^-1)_22) (|eW|, rad/s). NaN where W is not positive
    definite."""
    det = W11 * W22 - W12**2
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = (det > 0.0) & (W11 > 0.0)
        x_max = np.where(ok, np.sqrt(np.abs(r * W22 / det)), np.nan)
        y_max = np.where(ok, np.sqrt(np.abs(r * W11 / det)), np.nan)
    return x_max, y_max


def error_measure(x_max: ArrayLike, y_max: ArrayLike, k1: float = 1.0, k2: float = 1.0
                  ) -> np.ndarray:
    """Error e in degrees (7.1-7.2): sqrt((k1 asin(x_max))^2 + (k2 y_max)^2), x in deg and y in
    deg/s; k2 in s. NaN where x_max >= 1 (the ellipse leaves |eR| <= 1)."""
    x_max = np.asarray(x_max, dtype=float)
    y_max = np.asarray(y_max, dtype=float)
    with np.errstate(invalid="ignore"):
        x_deg = np.where(x_max < 1.0, np.degrees(np.arcsin(np.minimum(x_max, 1.0))), np.nan)
    return np.sqrt((k1 * x_deg) ** 2 + (k2 * np.degrees(y_max)) ** 2)


# --------------------------------------------------------------------------------------------
# Sample-time bound (ch. 5)
# --------------------------------------------------------------------------------------------

def table51(kR: ArrayLike, kW: ArrayLike, c: ArrayLike, lm: float, lM: float,
            conv: Conventions) -> dict[str, np.ndarray]:
    """The constants L, T, c1..c4 of Table 5.1 (5.26, 5.30-5.33, 5.39)."""
    kR, kW, c = (np.asarray(v, dtype=float) for v in (kR, kW, c))
    L = np.sqrt(kR**2 + kW**2) / lm  # (5.30)
    T = np.sqrt((kR / lm) ** 2 + (1.0 + kW / lm) ** 2)  # (5.26)
    c1, _ = _eig2(kR, -c, np.full_like(kR, lm))  # (5.31) lambda_min(M1)
    _, c2 = _eig2(conv.b * kR, c, np.full_like(kR, lM))  # (5.32) lambda_max(M2)
    c3, _ = _eig2(*W_entries(kR, kW, c, lm, lM))  # (5.33) lambda_min(W)
    lam4 = lm if conv.reading is Reading.THESIS else lM
    c4 = np.sqrt(c**2 + (c + lam4) ** 2)  # (5.39) as printed / (5.37) corrected
    return {"L": L, "T": T, "c1": c1, "c2": c2, "c3": c3, "c4": c4}


def ts_max_from(L: np.ndarray, T: np.ndarray, c1: np.ndarray, c2: np.ndarray,
                c3: np.ndarray, c4: np.ndarray) -> np.ndarray:
    """TsMAX = sup{d : d exp(L d) <= K} = W0(L K)/L, K = (1/(L T)) (c3/c4) sqrt(c1/c2) (5.16).

    Seconds; NaN where a constant is not positive (the bound does not exist)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = (c1 > 0) & (c2 > 0) & (c3 > 0) & (c4 > 0) & (L > 0) & (T > 0)
        K = np.where(ok, (c3 / c4) * np.sqrt(np.abs(c1 / c2)) / (L * T), np.nan)
        LK = np.where(ok, L * K, 0.0)
        ts = lambert_w0(LK) / np.where(ok, L, 1.0)
    return np.where(ok, ts, np.nan)


def ts_max(kR: ArrayLike, kW: ArrayLike, c: ArrayLike, p: DesignProblem) -> np.ndarray:
    """TsMAX of the non-robust law, s (Table 5.1, 5.16)."""
    k = table51(kR, kW, c, p.lambda_min, p.lambda_max, p.conventions)
    return ts_max_from(**k)


def ts_max_robust(kR: ArrayLike, kW: ArrayLike, c: ArrayLike, p: DesignProblem,
                  xmin_factor: float = math.sqrt(2.0)) -> np.ndarray:
    """TsMAX of the robust law, s (Table 5.2: L' 5.46, T' 5.48, c3' 5.42).

    xmin is free in the thesis beyond (5.41); we take xmin = xmin_factor * sqrt(r / c3) with
    r = 3 a (deltaR + deltaE), so that c3' = c3 (1 - 1/xmin_factor^2) (c3/2 by default).
    """
    if not xmin_factor > 1.0:
        raise ValueError("xmin_factor must be > 1 (5.41 is a strict inequality)")
    lm, lM = p.lambda_min, p.lambda_max
    k = table51(kR, kW, c, lm, lM, p.conventions)
    dE = deltaE(kR, kW, p)
    D = deltaR(dE, p) + dE
    a = a_bound(c, p)
    kR, kW = np.asarray(kR, dtype=float), np.asarray(kW, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        Lr = np.sqrt((kR + D / a) ** 2 + (kW + D / (a * lm)) ** 2) / lm  # (5.46)
        Tr = np.sqrt((kR + D / a) ** 2 + (lm + kW + D / (a * lm)) ** 2) / lm  # (5.48)
        c3r = k["c3"] * (1.0 - 1.0 / xmin_factor**2)  # (5.42) with our xmin
    return ts_max_from(Lr, Tr, k["c1"], k["c2"], c3r, k["c4"])


# --------------------------------------------------------------------------------------------
# One evaluation of a design
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Evaluation:
    """Everything the thesis says about gains (kR, kW, c) for a problem; arrays broadcast."""

    kR: np.ndarray
    kW: np.ndarray
    c: np.ndarray
    c_max: np.ndarray
    deltaE: np.ndarray
    deltaR: np.ndarray
    a: np.ndarray
    r: np.ndarray  # ellipse level 3 (deltaR + deltaE) a (4.37)
    x_max: np.ndarray  # |eR| extreme of the ellipse (unitless)
    y_max: np.ndarray  # |eW| extreme of the ellipse (rad/s)
    error_deg: np.ndarray  # (7.1-7.2)
    ts_max: np.ndarray  # s
    ts_max_robust: np.ndarray  # s
    admissible: np.ndarray  # bool

    def reason(self) -> str | None:
        """Why a scalar design is not admissible (None when it is)."""
        if bool(np.all(self.admissible)):
            return None
        return inadmissible_reason(float(self.kR), float(self.kW), float(self.c),
                                   float(self.c_max), float(self.x_max), float(self.ts_max))


def inadmissible_reason(kR: float, kW: float, c: float, c_max: float, x_max: float,
                        ts: float) -> str | None:
    """One line saying why scalar gains are not a valid design, or None."""
    for name, v in (("kR", kR), ("kW", kW), ("c", c)):
        if not (math.isfinite(v) and v > 0.0):
            return f"{name} = {v!r} must be a finite positive number"
    if not c < c_max:
        return f"c = {c:.6g} is outside (3.49): it must be below {c_max:.6g} for kR, kW and J"
    if not (math.isfinite(x_max) and x_max < 1.0):
        return (f"the error ellipse (4.37) leaves |eR| <= 1 (x_max = {x_max:.3g}): "
                "no valid design for these bounds")
    if not (math.isfinite(ts) and ts > 0.0):
        return "the sample-time bound (5.16) does not exist for these gains"
    return None


def evaluate(kR: ArrayLike, kW: ArrayLike, c: ArrayLike, p: DesignProblem,
             k1: float = 1.0, k2: float = 1.0) -> Evaluation:
    """Evaluate gains: bounds (4.22, 4.27), ellipse (4.37), error (7.1), TsMAX (5.16)."""
    kR, kW, c = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (kR, kW, c)))
    lm, lM = p.lambda_min, p.lambda_max
    cmax = c_limit(kR, kW, lm, lM)
    dE = deltaE(kR, kW, p)
    dR = deltaR(dE, p)
    a = a_bound(c, p)
    r = 3.0 * (dR + dE) * a  # (4.37)
    x_max, y_max = ellipse_extremes(*W_entries(kR, kW, c, lm, lM), r)
    err = error_measure(x_max, y_max, k1, k2)
    ts = ts_max(kR, kW, c, p)
    tsr = ts_max_robust(kR, kW, c, p)
    with np.errstate(invalid="ignore"):
        ok = ((kR > 0) & (kW > 0) & (c > 0) & (c < cmax) & (x_max < 1.0)
              & np.isfinite(err) & (ts > 0))
    return Evaluation(kR, kW, c, cmax, dE, dR, a, r, x_max, y_max, err, ts, tsr, ok)


# --------------------------------------------------------------------------------------------
# Flight envelope helpers (7.3-7.5)
# --------------------------------------------------------------------------------------------

def domega_max(arm: float, fmax: float, lambda_max: float, k: float = math.sqrt(2.0)) -> float:
    """Largest angular acceleration, rad/s^2 (7.3): k l Fmax / lM; k = sqrt(2) for a quad-X."""
    return k * arm * fmax / lambda_max


def flip_time_bang_bang(dOmegad_max: float) -> float:
    """Time of a full flip at the acceleration limit only, s (7.4): sqrt(4 * 2 pi / dWd).

    The print reads "4 . 360 / dWd" under a root whose extent the PDF text lost; the thesis
    says this flip takes 1 s at 1500 deg/s^2 (peak rate 750 deg/s), which is sqrt(4*360/1500),
    not 4 sqrt(360/1500) = 1.96 s. We follow the self-consistent reading."""
    return math.sqrt(4.0 * 2.0 * math.pi / dOmegad_max)


def flip_time_rate_limited(Omegad_max: float, dOmegad_max: float) -> float:
    """Time of a full flip with a rate limit, s (7.5): 2 pi / Wd + Wd / dWd."""
    return 2.0 * math.pi / Omegad_max + Omegad_max / dOmegad_max
