"""The plant: a rigid quad-X multirotor (3.1)-(3.4) in NED/FRD, integrated by fixed-step RK4.

State (``PlantState``): attitude quaternion q = (w, x, y, z) of R (body FRD -> NED), body rate
Omega (rad/s), position p (m, NED), velocity v (m/s, NED) and the rotor forces F (N) the motors
actually produce. Dynamics:

- R' = R hat(Omega)                      (3.3), as q' = q (x) (0, Omega) / 2
- J Omega' = -Omega x J Omega + M + DeltaM - d_rot Omega     (3.4) plus optional rotational drag
- m v' = m g e3 - T R e3 - d_lin v,  p' = v  (gravity +z in NED, thrust along -z body)
- rotor i: force F_i in [0, Fmax] along -z body at r_i; torque r_i x (0, 0, -F_i) plus the
  reaction s_i km F_i e3 (s_i = +1 for CCW, -1 for CW rotors), PX4 quad-X order (fcu.math.mixer).
- optional first-order motor lag tau F_i' = Fc_i - F_i, solved exactly across a step.

Time is whole microseconds; the step h_us is an int. The commanded forces and the disturbance
torque are held over a step (the controller is a zero-order hold, its period a multiple of
plant steps or longer); with motor lag the forces at the RK4 stage times are exact. The
quaternion is renormalised after every step, so R stays on SO(3) to rounding.

In attitude-only mode (the thesis's simulator option, 7.5) p and v are not integrated.

The hot path (``step``) is one function on plain floats with the four RK4 stages written out;
``derivative`` is the same model written plainly, and the tests check the two agree.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from fcu.math.quat import Quat, mat_to_quat
from fcu.math.units import G0
from fcu.math.vec import Mat3, Vec3, inv_sym, m3
from fcu.vehicle import Vehicle

#: Standard gravity, m/s^2.

Forces = tuple[float, float, float, float]

#: Rotor geometry of PX4's quad X, in units of d = arm / sqrt(2): (x, y) in FRD and spin
#: (+1 CCW seen from above, -1 CW). Order: 0 front-right, 1 rear-left, 2 front-left, 3 rear-right.
ROTORS: tuple[tuple[float, float, float], ...] = (
    (+1.0, +1.0, +1.0),
    (-1.0, -1.0, +1.0),
    (+1.0, -1.0, -1.0),
    (-1.0, +1.0, -1.0),
)


class PlantError(ValueError):
    """A plant configuration that cannot be simulated; the message is one line."""


@dataclass(frozen=True)
class PlantConfig:
    """Physical parameters of the plant (SI units).

    mass (kg), J (row-major 3x3, kg m^2), arm (m), km (m: yaw N m per N of thrust),
    fmax (N per rotor), motor_tau (s, 0: no lag), drag_lin (N per m/s), drag_rot (N m per
    rad/s), g (m/s^2), attitude_only (position and velocity are not integrated).
    """

    mass: float
    J: Mat3
    arm: float
    km: float
    fmax: float
    motor_tau: float = 0.0
    drag_lin: float = 0.0
    drag_rot: float = 0.0
    g: float = G0
    attitude_only: bool = True

    def __post_init__(self) -> None:
        for name in ("mass", "arm", "km", "fmax", "g"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise PlantError(f"plant: {name} = {v!r} must be finite and positive")
        for name in ("motor_tau", "drag_lin", "drag_rot"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise PlantError(f"plant: {name} = {v!r} must be finite and >= 0")
        if len(self.J) != 9 or not all(math.isfinite(x) for x in self.J):
            raise PlantError("plant: J must be a 3x3 matrix of finite numbers in kg m^2")

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle, attitude_only: bool = True,
                     g: float = G0) -> PlantConfig:
        """The plant of a vehicle file (unset motor lag and drag: off)."""
        return cls(mass=vehicle.mass_kg, J=m3(vehicle.inertia_kgm2), arm=vehicle.arm_m,
                   km=vehicle.km_m, fmax=vehicle.fmax_n,
                   motor_tau=getattr(vehicle, "motor_tau_s", None) or 0.0,
                   drag_lin=getattr(vehicle, "drag_lin_nspm", None) or 0.0,
                   drag_rot=getattr(vehicle, "drag_rot_nms", None) or 0.0,
                   g=g, attitude_only=attitude_only)

    @property
    def hover_force(self) -> float:
        """Force per rotor that balances gravity, N."""
        return self.mass * self.g / 4.0

    def check_can_lift(self) -> None:
        """Raise PlantError unless four rotors at Fmax lift the vehicle with a margin."""
        if not 4.0 * self.fmax > self.mass * self.g:
            raise PlantError(
                f"plant: 4 rotors of fmax_n = {self.fmax:g} N give {4 * self.fmax:g} N, which "
                f"cannot lift mass_kg = {self.mass:g} kg ({self.mass * self.g:.4g} N)")


class PlantState(NamedTuple):
    """Plant state: q (w, x, y, z) of R body->NED, Omega (rad/s, body), p (m, NED),
    v (m/s, NED), F rotor forces actually produced (N)."""

    q: Quat
    Omega: Vec3
    p: Vec3
    v: Vec3
    F: Forces


class Plant:
    """The rigid body, its rotors and an RK4 integrator with a fixed step of ``step_us`` us."""

    def __init__(self, config: PlantConfig, step_us: int) -> None:
        if isinstance(step_us, bool) or not isinstance(step_us, int) or step_us <= 0:
            raise PlantError(f"plant step = {step_us!r} us: expected a positive whole number")
        self.config = config
        self.step_us = step_us
        self.h = step_us * 1e-6  # s
        try:
            self.J_inv: Mat3 = inv_sym(config.J)
        except ValueError:
            raise PlantError("plant: J is singular") from None
        d = config.arm / math.sqrt(2.0)
        # Per-rotor torque per newton, from r_i x (0, 0, -1) + s_i km e3 (3.4 with the rotors).
        self.rotor_torque: tuple[Vec3, ...] = tuple(
            (-(y * d), x * d, s * config.km) for (x, y, s) in ROTORS)
        tau = config.motor_tau
        self._lag_half = math.exp(-0.5 * self.h / tau) if tau > 0.0 else 0.0
        self._lag_full = math.exp(-self.h / tau) if tau > 0.0 else 0.0
        self._step = self._make_step()
        #: The step function itself (what ``step`` calls), for hot loops.
        self.step_fn: Callable[[PlantState, Forces, Vec3], PlantState] = self._step

    # -- helpers ------------------------------------------------------------------------------

    def initial_state(self, R: Mat3 | None = None, Omega: Vec3 = (0.0, 0.0, 0.0),
                      p: Vec3 = (0.0, 0.0, 0.0), v: Vec3 = (0.0, 0.0, 0.0),
                      F: Forces | None = None) -> PlantState:
        """A state from R (row-major, default I), Omega (rad/s), p, v; F defaults to hover."""
        q = (1.0, 0.0, 0.0, 0.0) if R is None else mat_to_quat(R)
        hf = min(self.config.hover_force, self.config.fmax)
        return PlantState(q, tuple(map(float, Omega)), tuple(map(float, p)),  # type: ignore[arg-type]
                          tuple(map(float, v)), F if F is not None else (hf, hf, hf, hf))

    def forces_from_controls(self, u: tuple[float, ...]) -> Forces:
        """Rotor force commands (N) from actuator commands u in [0, 1]: F = Fmax u^2
        (HIL_ACTUATOR_CONTROLS convention, docs/architecture.md); u is clipped to [0, 1]."""
        return forces_of_controls(u, self.config.fmax)

    def wrench(self, F: Forces) -> tuple[float, Vec3]:
        """Collective thrust (N, along -z body) and rotor torque (N m, body) of forces F."""
        t0, t1, t2, t3 = self.rotor_torque
        f0, f1, f2, f3 = F
        return (f0 + f1 + f2 + f3,
                (t0[0] * f0 + t1[0] * f1 + t2[0] * f2 + t3[0] * f3,
                 t0[1] * f0 + t1[1] * f1 + t2[1] * f2 + t3[1] * f3,
                 t0[2] * f0 + t1[2] * f1 + t2[2] * f2 + t3[2] * f3))

    def derivative(self, s: PlantState, F: Forces, dM: Vec3
                   ) -> tuple[Quat, Vec3, Vec3, Vec3]:
        """(q', Omega', p', v') at state s with rotor forces F (N) and disturbance dM (N m).

        The plain statement of the model; ``step`` is the same model unrolled for speed."""
        c = self.config
        q0, q1, q2, q3 = s.q
        wx, wy, wz = s.Omega
        T, M = self.wrench(F)
        J = c.J
        Jw = (J[0] * wx + J[1] * wy + J[2] * wz, J[3] * wx + J[4] * wy + J[5] * wz,
              J[6] * wx + J[7] * wy + J[8] * wz)
        gyro = (wy * Jw[2] - wz * Jw[1], wz * Jw[0] - wx * Jw[2], wx * Jw[1] - wy * Jw[0])
        net = tuple(M[i] + dM[i] - gyro[i] - c.drag_rot * s.Omega[i] for i in range(3))
        Ji = self.J_inv
        dW = (Ji[0] * net[0] + Ji[1] * net[1] + Ji[2] * net[2],
              Ji[3] * net[0] + Ji[4] * net[1] + Ji[5] * net[2],
              Ji[6] * net[0] + Ji[7] * net[1] + Ji[8] * net[2])  # (3.4)
        dq = (0.5 * (-q1 * wx - q2 * wy - q3 * wz), 0.5 * (q0 * wx + q2 * wz - q3 * wy),
              0.5 * (q0 * wy - q1 * wz + q3 * wx), 0.5 * (q0 * wz + q1 * wy - q2 * wx))  # (3.3)
        if c.attitude_only:
            return dq, dW, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        return dq, dW, s.v, self._accel(s.q, s.v, T)

    def _accel(self, q: Quat, v: Vec3, T: float) -> Vec3:
        """NED acceleration (m/s^2): g e3 - (T/m) R e3 - (d_lin/m) v."""
        c = self.config
        q0, q1, q2, q3 = q
        k = T / c.mass
        dl = c.drag_lin / c.mass
        return (-k * 2.0 * (q1 * q3 + q0 * q2) - dl * v[0],
                -k * 2.0 * (q2 * q3 - q0 * q1) - dl * v[1],
                c.g - k * (1.0 - 2.0 * (q1 * q1 + q2 * q2)) - dl * v[2])

    def acceleration(self, s: PlantState) -> Vec3:
        """NED acceleration of the body (m/s^2) at s, with the forces s.F; zero in
        attitude-only mode (the body is held in place)."""
        if self.config.attitude_only:
            return (0.0, 0.0, 0.0)
        return self._accel(s.q, s.v, sum(s.F))

    def rotor_forces_over_step(self, F0: Forces, Fc: Forces) -> tuple[Forces, Forces]:
        """Exact first-order-lag rotor forces at h/2 and h from F0 towards Fc (N)."""
        if self.config.motor_tau <= 0.0:
            return Fc, Fc
        a, b = self._lag_half, self._lag_full
        return (tuple(fc + (f0 - fc) * a for f0, fc in zip(F0, Fc, strict=True)),  # type: ignore[return-value]
                tuple(fc + (f0 - fc) * b for f0, fc in zip(F0, Fc, strict=True)))

    # -- the hot path -------------------------------------------------------------------------

    def step(self, s: PlantState, F_cmd: Forces, dM: Vec3) -> PlantState:
        """The state one step (h = step_us) later under held force commands F_cmd (N,
        clipped to [0, Fmax]) and a held disturbance torque dM (N m, body)."""
        return self._step(s, F_cmd, dM)

    def _make_step(self) -> Callable[[PlantState, Forces, Vec3], PlantState]:
        """The RK4 step (``rk4_step``) as a closure over the model's constants."""
        c = step_constants(self.config, self.h, self.rotor_torque, self.J_inv, self._lag_half,
                           self._lag_full)
        rk4 = rk4_step
        State = PlantState
        new = tuple.__new__  # PlantState(...) without the Python-level __new__ frame

        def step(s: PlantState, F_cmd: Forces, dM: Vec3) -> PlantState:
            return new(State, rk4(c, s.q, s.Omega, s.p, s.v, s.F, F_cmd,
                                  dM))  # type: ignore[return-value]

        return step


def step_constants(config: PlantConfig, h: float, rotor_torque: tuple[Vec3, ...],
                   J_inv: Mat3, lag_half: float, lag_full: float) -> tuple[float, ...]:
    """The constants ``rk4_step`` takes, as one tuple of floats (flags as 0.0 / 1.0; the last:
    J and J^-1 are diagonal)."""
    c = config
    h2 = 0.5 * h
    r = tuple(x for t in rotor_torque for x in t)
    return (c.fmax, 1.0 if c.motor_tau > 0.0 else 0.0, lag_half, lag_full, *r, *c.J, *J_inv,
            c.drag_rot, h, h2, 0.5 * h2, 0.5 * h, h / 12.0, h / 6.0,
            1.0 if c.attitude_only else 0.0, c.mass, c.g, c.drag_lin / c.mass,
            1.0 if is_diagonal(c.J) and is_diagonal(J_inv) else 0.0)


def is_diagonal(A: Mat3) -> bool:
    """A row-major 3x3 with zero off-diagonal entries."""
    return A[1] == A[2] == A[3] == A[5] == A[6] == A[7] == 0.0


def rk4_step(c: tuple[float, ...], q: Quat, Om: Vec3, p: Vec3, v: Vec3, F: Forces,
             F_cmd: Forces, dM: Vec3) -> tuple[Quat, Vec3, Vec3, Vec3, Forces]:
    """One RK4 step of the plant: the state (q, Omega, p, v, F) one step h later under held
    force commands F_cmd (N, clipped to [0, Fmax]) and a held disturbance torque dM (N m).

    ``c`` is ``step_constants``' tuple. The single source of the plant's integrator: Plant.step
    runs it in CPython, sitl.kernels.compiled compiles the same function with numba (plain
    floats and tuples only; the four stages written out).

    A diagonal J and J^-1 (``c``'s last flag) skip the products with their zero entries:
    for finite operands ``x + 0 * y`` is ``x`` up to the sign of a zero result, so this is
    the full product's value (the sign of a zero state component reaches no output: the
    plant, the law and the statistics only square, add or multiply state components), and
    both runners take the same branch. Only when a stage overflows does it differ, and then
    Omega is not finite either way (the overflow reaches it through the RK4 sum)."""
    (fm, lag, lag_half, lag_full, r0x, r0y, r0z, r1x, r1y, r1z, r2x, r2y, r2z, r3x, r3y, r3z,
     J0, J1, J2, J3, J4, J5, J6, J7, J8, I0, I1, I2, I3, I4, I5, I6, I7, I8, dr, h, h2, h4, hq,
     g6, h6, attitude_only, m, gz, dl, diag) = c
    # h4: h/2 times the 1/2 of (3.3); hq: h times it; g6: h/6 times it.
    dg = diag != 0.0
    f0, f1, f2, f3 = F_cmd
    # Rotor forces limited to [0, Fmax].
    if f0 < 0.0:
        f0 = 0.0
    elif f0 > fm:
        f0 = fm
    if f1 < 0.0:
        f1 = 0.0
    elif f1 > fm:
        f1 = fm
    if f2 < 0.0:
        f2 = 0.0
    elif f2 > fm:
        f2 = fm
    if f3 < 0.0:
        f3 = 0.0
    elif f3 > fm:
        f3 = fm
    dx, dy, dz = dM
    if lag != 0.0:
        # Exact first-order lag at the stage times 0, h/2, h.
        a0, a1, a2, a3 = F
        m0, m1, m2, m3_ = (f0 + (a0 - f0) * lag_half, f1 + (a1 - f1) * lag_half,
                           f2 + (a2 - f2) * lag_half, f3 + (a3 - f3) * lag_half)
        b0, b1, b2, b3 = (f0 + (a0 - f0) * lag_full, f1 + (a1 - f1) * lag_full,
                          f2 + (a2 - f2) * lag_full, f3 + (a3 - f3) * lag_full)
        Ta = a0 + a1 + a2 + a3
        Max = r0x * a0 + r1x * a1 + r2x * a2 + r3x * a3 + dx
        May = r0y * a0 + r1y * a1 + r2y * a2 + r3y * a3 + dy
        Maz = r0z * a0 + r1z * a1 + r2z * a2 + r3z * a3 + dz
        Tm = m0 + m1 + m2 + m3_
        Mmx = r0x * m0 + r1x * m1 + r2x * m2 + r3x * m3_ + dx
        Mmy = r0y * m0 + r1y * m1 + r2y * m2 + r3y * m3_ + dy
        Mmz = r0z * m0 + r1z * m1 + r2z * m2 + r3z * m3_ + dz
        Tb = b0 + b1 + b2 + b3
        Mbx = r0x * b0 + r1x * b1 + r2x * b2 + r3x * b3 + dx
        Mby = r0y * b0 + r1y * b1 + r2y * b2 + r3y * b3 + dy
        Mbz = r0z * b0 + r1z * b1 + r2z * b2 + r3z * b3 + dz
        Fb = (b0, b1, b2, b3)
    else:
        Ta = Tm = Tb = f0 + f1 + f2 + f3
        Max = Mmx = Mbx = r0x * f0 + r1x * f1 + r2x * f2 + r3x * f3 + dx
        May = Mmy = Mby = r0y * f0 + r1y * f1 + r2y * f2 + r3y * f3 + dy
        Maz = Mmz = Mbz = r0z * f0 + r1z * f1 + r2z * f2 + r3z * f3 + dz
        Fb = (f0, f1, f2, f3)
    q0, q1, q2, q3 = q
    wx, wy, wz = Om

    # Stage 1 at (q, Omega); k0..k3 = 2 q' (3.3), kx..kz = Omega' (3.4).
    if dg:  # a diagonal J: its zero products are not formed
        Jx, Jy, Jz = J0 * wx, J4 * wy, J8 * wz
    else:
        Jx = J0 * wx + J1 * wy + J2 * wz
        Jy = J3 * wx + J4 * wy + J5 * wz
        Jz = J6 * wx + J7 * wy + J8 * wz
    ax = Max - wy * Jz + wz * Jy - dr * wx
    ay = May - wz * Jx + wx * Jz - dr * wy
    az = Maz - wx * Jy + wy * Jx - dr * wz
    k0 = -q1 * wx - q2 * wy - q3 * wz
    k1 = q0 * wx + q2 * wz - q3 * wy
    k2 = q0 * wy - q1 * wz + q3 * wx
    k3 = q0 * wz + q1 * wy - q2 * wx
    if dg:
        kx, ky, kz = I0 * ax, I4 * ay, I8 * az
    else:
        kx = I0 * ax + I1 * ay + I2 * az
        ky = I3 * ax + I4 * ay + I5 * az
        kz = I6 * ax + I7 * ay + I8 * az
    s0, s1, s2, s3, sx, sy, sz = k0, k1, k2, k3, kx, ky, kz
    p0, p1, p2, p3 = q0, q1, q2, q3
    c0x = c0y = c0z = c1x = c1y = c1z = c2x = c2y = c2z = 0.0  # used in 6 DOF only
    if attitude_only == 0.0:  # third column of R at stage 1 (thrust direction)
        c0x, c0y, c0z = 2.0 * (p1 * p3 + p0 * p2), 2.0 * (p2 * p3 - p0 * p1), \
            1.0 - 2.0 * (p1 * p1 + p2 * p2)

    # Stage 2 at t + h/2 with the stage-1 slopes.
    p0 = q0 + h4 * k0
    p1 = q1 + h4 * k1
    p2 = q2 + h4 * k2
    p3 = q3 + h4 * k3
    vx = wx + h2 * kx
    vy = wy + h2 * ky
    vz = wz + h2 * kz
    if dg:  # a diagonal J: its zero products are not formed
        Jx, Jy, Jz = J0 * vx, J4 * vy, J8 * vz
    else:
        Jx = J0 * vx + J1 * vy + J2 * vz
        Jy = J3 * vx + J4 * vy + J5 * vz
        Jz = J6 * vx + J7 * vy + J8 * vz
    ax = Mmx - vy * Jz + vz * Jy - dr * vx
    ay = Mmy - vz * Jx + vx * Jz - dr * vy
    az = Mmz - vx * Jy + vy * Jx - dr * vz
    k0 = -p1 * vx - p2 * vy - p3 * vz
    k1 = p0 * vx + p2 * vz - p3 * vy
    k2 = p0 * vy - p1 * vz + p3 * vx
    k3 = p0 * vz + p1 * vy - p2 * vx
    if dg:
        kx, ky, kz = I0 * ax, I4 * ay, I8 * az
    else:
        kx = I0 * ax + I1 * ay + I2 * az
        ky = I3 * ax + I4 * ay + I5 * az
        kz = I6 * ax + I7 * ay + I8 * az
    s0 += 2.0 * k0
    s1 += 2.0 * k1
    s2 += 2.0 * k2
    s3 += 2.0 * k3
    sx += 2.0 * kx
    sy += 2.0 * ky
    sz += 2.0 * kz
    if attitude_only == 0.0:
        c1x, c1y, c1z = 2.0 * (p1 * p3 + p0 * p2), 2.0 * (p2 * p3 - p0 * p1), \
            1.0 - 2.0 * (p1 * p1 + p2 * p2)

    # Stage 3 at t + h/2 with the stage-2 slopes.
    p0 = q0 + h4 * k0
    p1 = q1 + h4 * k1
    p2 = q2 + h4 * k2
    p3 = q3 + h4 * k3
    vx = wx + h2 * kx
    vy = wy + h2 * ky
    vz = wz + h2 * kz
    if dg:  # a diagonal J: its zero products are not formed
        Jx, Jy, Jz = J0 * vx, J4 * vy, J8 * vz
    else:
        Jx = J0 * vx + J1 * vy + J2 * vz
        Jy = J3 * vx + J4 * vy + J5 * vz
        Jz = J6 * vx + J7 * vy + J8 * vz
    ax = Mmx - vy * Jz + vz * Jy - dr * vx
    ay = Mmy - vz * Jx + vx * Jz - dr * vy
    az = Mmz - vx * Jy + vy * Jx - dr * vz
    k0 = -p1 * vx - p2 * vy - p3 * vz
    k1 = p0 * vx + p2 * vz - p3 * vy
    k2 = p0 * vy - p1 * vz + p3 * vx
    k3 = p0 * vz + p1 * vy - p2 * vx
    if dg:
        kx, ky, kz = I0 * ax, I4 * ay, I8 * az
    else:
        kx = I0 * ax + I1 * ay + I2 * az
        ky = I3 * ax + I4 * ay + I5 * az
        kz = I6 * ax + I7 * ay + I8 * az
    s0 += 2.0 * k0
    s1 += 2.0 * k1
    s2 += 2.0 * k2
    s3 += 2.0 * k3
    sx += 2.0 * kx
    sy += 2.0 * ky
    sz += 2.0 * kz
    if attitude_only == 0.0:
        c2x, c2y, c2z = 2.0 * (p1 * p3 + p0 * p2), 2.0 * (p2 * p3 - p0 * p1), \
            1.0 - 2.0 * (p1 * p1 + p2 * p2)

    # Stage 4 at t + h with the stage-3 slopes.
    p0 = q0 + hq * k0
    p1 = q1 + hq * k1
    p2 = q2 + hq * k2
    p3 = q3 + hq * k3
    vx = wx + h * kx
    vy = wy + h * ky
    vz = wz + h * kz
    if dg:  # a diagonal J: its zero products are not formed
        Jx, Jy, Jz = J0 * vx, J4 * vy, J8 * vz
    else:
        Jx = J0 * vx + J1 * vy + J2 * vz
        Jy = J3 * vx + J4 * vy + J5 * vz
        Jz = J6 * vx + J7 * vy + J8 * vz
    ax = Mbx - vy * Jz + vz * Jy - dr * vx
    ay = Mby - vz * Jx + vx * Jz - dr * vy
    az = Mbz - vx * Jy + vy * Jx - dr * vz
    k0 = -p1 * vx - p2 * vy - p3 * vz
    k1 = p0 * vx + p2 * vz - p3 * vy
    k2 = p0 * vy - p1 * vz + p3 * vx
    k3 = p0 * vz + p1 * vy - p2 * vx
    if dg:
        kx, ky, kz = I0 * ax, I4 * ay, I8 * az
    else:
        kx = I0 * ax + I1 * ay + I2 * az
        ky = I3 * ax + I4 * ay + I5 * az
        kz = I6 * ax + I7 * ay + I8 * az

    n0 = q0 + g6 * (s0 + k0)
    n1 = q1 + g6 * (s1 + k1)
    n2 = q2 + g6 * (s2 + k2)
    n3 = q3 + g6 * (s3 + k3)
    inv = 1.0 / math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)  # back onto SO(3)
    qn = (n0 * inv, n1 * inv, n2 * inv, n3 * inv)
    On = (wx + h6 * (sx + kx), wy + h6 * (sy + ky), wz + h6 * (sz + kz))
    if attitude_only != 0.0:
        return qn, On, p, v, Fb

    # Translation, RK4 with the stage attitudes: v' = g e3 - (T/m) R e3 - (d/m) v,
    # p' = v (the stage-4 attitude is the stage-4 quaternion p0..p3).
    c3x, c3y, c3z = 2.0 * (p1 * p3 + p0 * p2), 2.0 * (p2 * p3 - p0 * p1), \
        1.0 - 2.0 * (p1 * p1 + p2 * p2)
    ka, kmid, kb = Ta / m, Tm / m, Tb / m
    ux, uy, uz = v
    a1x = -ka * c0x - dl * ux
    a1y = -ka * c0y - dl * uy
    a1z = gz - ka * c0z - dl * uz
    u2x, u2y, u2z = ux + h2 * a1x, uy + h2 * a1y, uz + h2 * a1z
    a2x = -kmid * c1x - dl * u2x
    a2y = -kmid * c1y - dl * u2y
    a2z = gz - kmid * c1z - dl * u2z
    u3x, u3y, u3z = ux + h2 * a2x, uy + h2 * a2y, uz + h2 * a2z
    a3x = -kmid * c2x - dl * u3x
    a3y = -kmid * c2y - dl * u3y
    a3z = gz - kmid * c2z - dl * u3z
    u4x, u4y, u4z = ux + h * a3x, uy + h * a3y, uz + h * a3z
    a4x = -kb * c3x - dl * u4x
    a4y = -kb * c3y - dl * u4y
    a4z = gz - kb * c3z - dl * u4z
    px, py, pz = p
    pn = (px + h6 * (ux + 2.0 * (u2x + u3x) + u4x),
         py + h6 * (uy + 2.0 * (u2y + u3y) + u4y),
         pz + h6 * (uz + 2.0 * (u2z + u3z) + u4z))
    vn = (ux + h6 * (a1x + 2.0 * (a2x + a3x) + a4x),
         uy + h6 * (a1y + 2.0 * (a2y + a3y) + a4y),
         uz + h6 * (a1z + 2.0 * (a2z + a3z) + a4z))
    return qn, On, pn, vn, Fb


def forces_of_controls(u: tuple[float, ...], fm: float) -> Forces:
    """Rotor force commands (N) from actuator commands u in [0, 1], F = Fmax u^2, u clipped
    to [0, 1] (Plant.forces_from_controls; compiled into the kernels too)."""
    u0, u1, u2, u3 = u
    u0 = 0.0 if u0 < 0.0 else (1.0 if u0 > 1.0 else u0)
    u1 = 0.0 if u1 < 0.0 else (1.0 if u1 > 1.0 else u1)
    u2 = 0.0 if u2 < 0.0 else (1.0 if u2 > 1.0 else u2)
    u3 = 0.0 if u3 < 0.0 else (1.0 if u3 > 1.0 else u3)
    return (fm * u0 * u0, fm * u1 * u1, fm * u2 * u2, fm * u3 * u3)
