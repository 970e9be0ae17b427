"""Attitude error functions (Table 3.1) and the control laws (3.21) and (4.13).

Units: R, Rd rotation matrices (body FRD -> NED); Omega in rad/s in body axes, Omega_d in rad/s
in the desired body axes, dOmega_d in rad/s^2; J in kg m^2; torques in N m; kR in N m, kW and c
in N m s.

The hot path runs on plain Python floats (fcu.math.vec): R and Rd are row-major 9-tuples, vectors
3-tuples. Inputs may be numpy arrays or sequences; they are converted once per call. The
arithmetic itself is fcu.math.kernels' (written once; the SITL compiles the same functions).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

from fcu.design import bounds as design
from fcu.math import kernels as kern
from fcu.math.vec import EYE, ZERO, Mat3, Vec3, dot, inv_sym, m3, mv, v3


@functools.lru_cache(maxsize=256)
def _c_max(kR: float, kW: float, lambda_min: float, lambda_max: float) -> float:
    """(3.49)'s bound on c for these gains and inertia bounds (a batch checks the same design
    for each of its cases: computed once)."""
    return float(design.c_limit(kR, kW, lambda_min, lambda_max))


@dataclass(frozen=True)
class Gains:
    """Controller gains: kR (N m), kW (N m s) and the cross gain c (N m s) of (3.24)."""

    kR: float
    kW: float
    c: float

    def check(self, lambda_min: float, lambda_max: float) -> None:
        """Raise ValueError unless the gains are positive and c satisfies (3.49)."""
        for name in ("kR", "kW", "c"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} = {v!r}: gains must be finite and positive")
        c_max = _c_max(self.kR, self.kW, lambda_min, lambda_max)
        if not self.c < c_max:
            raise ValueError(
                f"c = {self.c:.6g} is outside (3.49): it must be below {c_max:.6g} "
                f"for kR = {self.kR:.6g}, kW = {self.kW:.6g} and the inertia bounds"
            )


@dataclass(frozen=True)
class Command:
    """Attitude command: Rd (row-major 9-tuple), Omega_d (rad/s), dOmega_d (rad/s^2)."""

    Rd: Mat3 = EYE
    Omega_d: Vec3 = ZERO
    dOmega_d: Vec3 = ZERO

    @classmethod
    def of(cls, Rd: Any = None, Omega_d: Any = None, dOmega_d: Any = None) -> Command:
        """Build from numpy arrays or sequences (None: identity / zero)."""
        return cls(EYE if Rd is None else m3(Rd), ZERO if Omega_d is None else v3(Omega_d),
                   ZERO if dOmega_d is None else v3(dOmega_d))


class AttitudeErrors(NamedTuple):
    """The errors of Table 3.1 for one (R, Omega, command)."""

    Psi: float  # (3.6) 1 - cos(theta)
    eR: Vec3  # (3.8) |eR| = sin(theta)
    eW: Vec3  # (3.12) rad/s
    alpha_d: Vec3  # (3.19) rad/s^2


def attitude_errors(R: Any, Omega: Any, cmd: Command) -> AttitudeErrors:
    """Psi, eR, eW and alpha_d of Table 3.1 from attitude R and rate Omega (rad/s)."""
    R = m3(R) if not (isinstance(R, tuple) and len(R) == 9) else R
    Om = v3(Omega) if not isinstance(Omega, tuple) else Omega
    return AttitudeErrors._make(kern.attitude_errors(R, Om, cmd.Rd, cmd.Omega_d, cmd.dOmega_d))


class GeometricLaw:
    """The geometric law M = -kR eR - kW eW + Omega x J Omega + J alpha_d (3.21)."""

    def __init__(self, gains: Gains, J: Any) -> None:
        self.gains = gains
        self.J: Mat3 = m3(J)
        if len(self.J) != 9:
            raise ValueError("J must be a 3x3 inertia matrix in kg m^2")

    def torque_from_errors(self, Omega: Vec3, err: AttitudeErrors) -> Vec3:
        """Torque (N m) of (3.21) for errors already computed."""
        g = self.gains
        return kern.geometric_torque(Omega, err.eR, err.eW, err.alpha_d, self.J, g.kR,
                                  g.kW)  # (3.21)

    def torque(self, R: Any, Omega: Any, cmd: Command) -> Vec3:
        """Torque (N m) from attitude R and rate Omega (rad/s)."""
        Om = v3(Omega)
        return self.torque_from_errors(Om, attitude_errors(R, Om, cmd))


@dataclass(frozen=True)
class RobustBounds:
    """The bounds the robust term needs: deltaR, deltaE (N m) and a (rad/s)."""

    deltaR: float
    deltaE: float
    a: float

    @classmethod
    def for_design(cls, gains: Gains, problem: design.DesignProblem) -> RobustBounds:
        """deltaE (4.22), deltaR (Table 7.1 or given) and a (4.27) of the gains."""
        ev = design.evaluate(gains.kR, gains.kW, gains.c, problem)
        return cls(float(ev.deltaR), float(ev.deltaE), float(ev.a))


class RobustLaw(GeometricLaw):
    """The robust law (4.13): the geometric law on measured values plus mu of (4.30).

    M_bar = -kR eR_bar - kW eW_bar + Omega_bar x J Omega_bar + J alpha_d_bar + mu,
    mu = -(deltaR + deltaE) eA_bar / (|eA_bar| + a),  eA_bar = eW_bar + c J^-1 eR_bar (4.25).
    """

    def __init__(self, gains: Gains, J: Any, bounds: RobustBounds) -> None:
        super().__init__(gains, J)
        if not (bounds.a > 0.0 and bounds.deltaR >= 0.0 and bounds.deltaE >= 0.0):
            raise ValueError("robust bounds need a > 0 and deltaR, deltaE >= 0")
        self.bounds = bounds
        self.J_inv: Mat3 = inv_sym(self.J)

    def mu(self, err: AttitudeErrors) -> Vec3:
        """Robustising term (4.30), N m."""
        b = self.bounds
        return kern.robust_mu(err.eR, err.eW, self.J_inv, self.gains.c, b.deltaR, b.deltaE,
                           b.a)  # (4.25), (4.30)

    def torque_from_errors(self, Omega: Vec3, err: AttitudeErrors) -> Vec3:
        """Torque (N m) of (4.13) for measured errors already computed."""
        M = super().torque_from_errors(Omega, err)
        mu = self.mu(err)
        return (M[0] + mu[0], M[1] + mu[1], M[2] + mu[2])  # (4.13)


def lyapunov_V(err: AttitudeErrors, J: Any, gains: Gains) -> float:
    """V = eW.J eW/2 + kR Psi + c eW.eR (3.24)."""
    Jm = m3(J)
    return 0.5 * dot(err.eW, mv(Jm, err.eW)) + gains.kR * err.Psi + gains.c * dot(err.eW, err.eR)
