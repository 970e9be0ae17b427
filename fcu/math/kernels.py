"""The arithmetic of one control tick, written once, as scalar functions on floats and tuples.

These functions are the single source of the errors of Table 3.1, the geometric law (3.21),
the robust term (4.30) of the law (4.13), the quad-X mixer and the actuator commands. They are
plain Python: the fcu runs them in CPython (fcu.math.laws, fcu.math.mixer and
fcu.math.controller are thin classes around them) and never imports numba.

The SITL compiles the very same function objects: ``sitl.kernels.compiled`` registers every
name of ``KERNELS`` with ``numba.extending.register_jitable``, which teaches numba to compile a
call to the plain Python function wherever jitted code makes one (the function object itself
is left unchanged, so this module stays numba-free). Calls between the functions below resolve
through this module's globals, hence to the registered versions.

Rules for code in this module (they keep it compilable by numba in nopython mode and keep the
two paths bit for bit equal):

- arguments and results are floats, bools and (nested) tuples of floats; no classes, no
  numpy, no exceptions on the hot path (the callers check finiteness);
- only ``math`` functions, ``min``/``max``/``abs`` of floats and calls to functions of this
  module (the same order of IEEE operations in both paths; numba compiles without fastmath,
  so it neither reassociates nor contracts to FMA);
- R, Rd and J are row-major 9-tuples, vectors 3-tuples (fcu.math.vec's Mat3 and Vec3).
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Mat3 = tuple[float, float, float, float, float, float, float, float, float]


def attitude_errors(R: Mat3, Om: Vec3, Rd: Mat3, Wd: Vec3, dWd: Vec3
                    ) -> tuple[float, Vec3, Vec3, Vec3]:
    """(Psi, eR, eW, alpha_d) of Table 3.1 for attitude R, rate Om (rad/s) and the command
    (Rd, Omega_d rad/s, dOmega_d rad/s^2): (3.6), (3.8), (3.12), (3.19)."""
    R0, R1, R2, R3, R4, R5, R6, R7, R8 = R
    D0, D1, D2, D3, D4, D5, D6, D7, D8 = Rd
    # X = R^T Rd (fcu.math.vec.mtm's order of operations)
    X0 = R0 * D0 + R3 * D3 + R6 * D6
    X1 = R0 * D1 + R3 * D4 + R6 * D7
    X2 = R0 * D2 + R3 * D5 + R6 * D8
    X3 = R1 * D0 + R4 * D3 + R7 * D6
    X4 = R1 * D1 + R4 * D4 + R7 * D7
    X5 = R1 * D2 + R4 * D5 + R7 * D8
    X6 = R2 * D0 + R5 * D3 + R8 * D6
    X7 = R2 * D1 + R5 * D4 + R8 * D7
    X8 = R2 * D2 + R5 * D5 + R8 * D8
    w0, w1, w2 = Om
    d0, d1, d2 = Wd
    b0 = X0 * d0 + X1 * d1 + X2 * d2  # R^T Rd Omega_d
    b1 = X3 * d0 + X4 * d1 + X5 * d2
    b2 = X6 * d0 + X7 * d1 + X8 * d2
    eR = (0.5 * (X5 - X7), 0.5 * (X6 - X2), 0.5 * (X1 - X3))  # (3.8): vee(X^T - X) / 2
    eW = (w0 - b0, w1 - b1, w2 - b2)  # (3.12)
    c0 = w1 * b2 - w2 * b1  # Omega x R^T Rd Omega_d
    c1 = w2 * b0 - w0 * b2
    c2 = w0 * b1 - w1 * b0
    a0, a1, a2 = dWd
    alpha = (X0 * a0 + X1 * a1 + X2 * a2 - c0, X3 * a0 + X4 * a1 + X5 * a2 - c1,
             X6 * a0 + X7 * a1 + X8 * a2 - c2)  # (3.19)
    Psi = 0.5 * (3.0 - (X0 + X4 + X8))  # (3.6)
    return Psi, eR, eW, alpha


def geometric_torque(Om: Vec3, eR: Vec3, eW: Vec3, alpha: Vec3, J: Mat3, kR: float,
                     kW: float) -> Vec3:
    """M = -kR eR - kW eW + Omega x J Omega + J alpha_d (3.21), N m."""
    J0, J1, J2, J3, J4, J5, J6, J7, J8 = J
    w0, w1, w2 = Om
    j0 = J0 * w0 + J1 * w1 + J2 * w2
    j1 = J3 * w0 + J4 * w1 + J5 * w2
    j2 = J6 * w0 + J7 * w1 + J8 * w2
    a0, a1, a2 = alpha
    return (-kR * eR[0] - kW * eW[0] + (w1 * j2 - w2 * j1) + (J0 * a0 + J1 * a1 + J2 * a2),
            -kR * eR[1] - kW * eW[1] + (w2 * j0 - w0 * j2) + (J3 * a0 + J4 * a1 + J5 * a2),
            -kR * eR[2] - kW * eW[2] + (w0 * j1 - w1 * j0) + (J6 * a0 + J7 * a1 + J8 * a2))


def robust_mu(eR: Vec3, eW: Vec3, J_inv: Mat3, c: float, deltaR: float, deltaE: float,
              a: float) -> Vec3:
    """mu = -(deltaR + deltaE) eA / (|eA| + a) (4.30), eA = eW + c J^-1 eR (4.25); N m."""
    I0, I1, I2, I3, I4, I5, I6, I7, I8 = J_inv
    r0, r1, r2 = eR
    e0 = eW[0] + c * (I0 * r0 + I1 * r1 + I2 * r2)
    e1 = eW[1] + c * (I3 * r0 + I4 * r1 + I5 * r2)
    e2 = eW[2] + c * (I6 * r0 + I7 * r1 + I8 * r2)
    k = -(deltaR + deltaE) / (math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) + a)
    return (k * e0, k * e1, k * e2)


def robust_torque(Om: Vec3, eR: Vec3, eW: Vec3, alpha: Vec3, J: Mat3, J_inv: Mat3, kR: float,
                  kW: float, c: float, deltaR: float, deltaE: float, a: float) -> Vec3:
    """M_bar of the robust law (4.13): the geometric law (3.21) plus mu (4.30), N m."""
    M = geometric_torque(Om, eR, eW, alpha, J, kR, kW)
    mu = robust_mu(eR, eW, J_inv, c, deltaR, deltaE, a)
    return (M[0] + mu[0], M[1] + mu[1], M[2] + mu[2])


def mix(thrust: float, tx: float, ty: float, tz: float, fmax: float, k_rp: float,
        k_yaw: float) -> tuple[float, float, float, float, float, float, bool]:
    """Quad-X rotor forces in [0, fmax] (N) for a finite thrust (N) and torque (N m), with
    the priority roll/pitch > thrust > yaw (fcu.math.mixer's docstring); k_rp = 1/(4 d),
    k_yaw = 1/(4 km). Returns (f0, f1, f2, f3, rp_scale, yaw_scale, saturated)."""
    rx, ry, rz = tx * k_rp, ty * k_rp, tz * k_yaw
    # Roll/pitch part of each rotor: _ROLL * rx + _PITCH * ry; a1 = -a0 and a3 = -a2.
    a0, a2 = ry - rx, rx + ry
    a1, a3 = -a0, -a2
    # 1. Roll and pitch: scale down only if their spread alone exceeds [0, Fmax].
    m = max(abs(a0), abs(a2))  # the spread is 2 m (the parts come in +- pairs)
    rp_scale = 1.0 if 2.0 * m <= fmax else fmax / (2.0 * m)
    if rp_scale < 1.0:
        a0, a1, a2, a3 = a0 * rp_scale, a1 * rp_scale, a2 * rp_scale, a3 * rp_scale
    lo, hi = min(min(min(a0, a1), a2), a3), max(max(max(a0, a1), a2), a3)
    # 2. Collective, then 3. yaw. Rotor i gets t + a_i + s F_yaw_i with the per-rotor
    # offset t and the yaw fraction s in [0, 1]. Thrust outranks yaw: t is the value
    # nearest thrust/4 for which some s keeps every rotor in [0, Fmax] (yaw can make room,
    # so a request that fits is never changed); then s is the largest that fits at t.
    tau = thrust / 4.0
    Y = abs(rz)  # the yaw part has the same size on every rotor
    if Y == 0.0:
        t = min(max(tau, -lo), fmax - hi)
        s = 1.0
    else:
        # rotors the yaw pushes up (u) and down (d): 0, 1 for rz > 0, else 2, 3
        if rz > 0.0:
            lo_u, hi_u, lo_d, hi_d = min(a0, a1), max(a0, a1), min(a2, a3), max(a2, a3)
        else:
            lo_u, hi_u, lo_d, hi_d = min(a2, a3), max(a2, a3), min(a0, a1), max(a0, a1)
        # For a given s, t lies in [max(-lo_u - sY, -lo_d + sY), min(fmax - hi_u - sY,
        # fmax - hi_d + sY)], non-empty for s Y <= (fmax + lo_d - hi_u)/2.
        s_feas = min(1.0, max(0.0, (fmax + lo_d - hi_u) / (2.0 * Y)))
        s_a = min(max((lo_d - lo_u) / (2.0 * Y), 0.0), s_feas)  # minimises the lower end
        s_b = min(max((hi_d - hi_u) / (2.0 * Y), 0.0), s_feas)  # maximises the upper end
        t_lo = max(-lo_u - s_a * Y, -lo_d + s_a * Y)
        t_hi = min(fmax - hi_u - s_b * Y, fmax - hi_d + s_b * Y)
        t = min(max(tau, t_lo), t_hi)
        s = max(0.0, min(min(1.0, (fmax - t - hi_u) / Y), (t + lo_d) / Y))
    y = s * rz
    f0 = min(fmax, max(0.0, t + a0 + y))
    f1 = min(fmax, max(0.0, t + a1 + y))
    f2 = min(fmax, max(0.0, t + a2 - y))
    f3 = min(fmax, max(0.0, t + a3 - y))
    saturated = rp_scale < 1.0 or s < 1.0 or abs(t - tau) > 1e-12
    return f0, f1, f2, f3, rp_scale, s, saturated


def controls(f0: float, f1: float, f2: float, f3: float, fmax: float
             ) -> tuple[float, float, float, float]:
    """Actuator commands u in [0, 1] for rotor forces (N): F = Fmax u^2."""
    return (math.sqrt(min(fmax, max(0.0, f0)) / fmax), math.sqrt(min(fmax, max(0.0, f1)) / fmax),
            math.sqrt(min(fmax, max(0.0, f2)) / fmax), math.sqrt(min(fmax, max(0.0, f3)) / fmax))


#: The functions the SITL compiles (sitl.kernels.compiled registers each with numba).
def control(Rb: Mat3, Ob: Vec3, Rd: Mat3, Wd: Vec3, dWd: Vec3, robust: bool, J: Mat3,
            J_inv: Mat3, kR: float, kW: float, c: float, deltaR: float, deltaE: float,
            a: float, thrust: float, fmax: float, k_rp: float, k_yaw: float
            ) -> tuple[float, Vec3, Vec3, Vec3, tuple[float, float, float, float], bool,
                       tuple[float, float, float, float], bool]:
    """One controller update on the measurement (Rb, Ob rad/s) for the command (Rd, Omega_d,
    dOmega_d): the errors (Table 3.1), the torque of the law (3.21) or, ``robust``, (4.13)
    (N m), the quad-X mixer (rotor forces N, saturation) and the actuator commands (0..1),
    in fcu.math.controller.AttitudeController.tick's order. Returns (Psi, eR, eW, M, F_mix,
    saturated, u, ok); ok is False (forces and commands zero) for a non-finite thrust or
    torque, which the mixer refuses (the callers halt the run with NAN)."""
    Psi, eR, eW, al = attitude_errors(Rb, Ob, Rd, Wd, dWd)
    if robust:
        M = robust_torque(Ob, eR, eW, al, J, J_inv, kR, kW, c, deltaR, deltaE, a)
    else:
        M = geometric_torque(Ob, eR, eW, al, J, kR, kW)
    ok = (math.isfinite(thrust) and math.isfinite(M[0]) and math.isfinite(M[1])
          and math.isfinite(M[2]))
    # A request the mixer refuses is mixed as zeros and its result zeroed: one return and
    # no early exit, so the compiled lanes (sitl.kernels.compiled) flow through without a
    # branch on tuples and vectorise across lanes.
    if ok:
        th, t0, t1, t2 = thrust, M[0], M[1], M[2]
    else:
        th = t0 = t1 = t2 = 0.0
    f0, f1, f2, f3, _, _, sat = mix(th, t0, t1, t2, fmax, k_rp, k_yaw)
    u = controls(f0, f1, f2, f3, fmax)
    if not ok:
        f0 = f1 = f2 = f3 = 0.0
        sat = False
        u = (0.0, 0.0, 0.0, 0.0)
    return Psi, eR, eW, M, (f0, f1, f2, f3), sat, u, ok


KERNELS = (attitude_errors, geometric_torque, robust_mu, robust_torque, mix, controls, control)
