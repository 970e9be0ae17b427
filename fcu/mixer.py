"""Quad-X mixer: collective thrust and body torque <-> four rotor forces.

Motor order and spin as PX4's generic quadrotor X (DESIGN.md):

==== =========== ===== ====================== =====================
 i    position    spin  position in FRD (m)    yaw torque per N
==== =========== ===== ====================== =====================
 0    front-right CCW   (+d, +d, 0)            +km
 1    rear-left   CCW   (-d, -d, 0)            +km
 2    front-left  CW    (+d, -d, 0)            -km
 3    rear-right  CW    (-d, +d, 0)            -km
==== =========== ===== ====================== =====================

with d = arm / sqrt(2). Each rotor pushes along -z body (up) with force F_i >= 0 N, so its
torque is r_i x (0, 0, -F_i) = (-y_i F_i, x_i F_i, 0); a CCW rotor (seen from above) turns the
body clockwise seen from above, which is +z in FRD. Collective thrust T = sum F_i (N, along -z).

Saturation to [0, Fmax] keeps, in this order of priority: roll and pitch torque (scaled down
only if they alone do not fit), then collective thrust (shifted as little as possible), then
yaw torque (scaled down to what still fits).

Actuator commands: HIL_ACTUATOR_CONTROLS.controls[i] = u_i in [0, 1] with F_i = Fmax u_i^2
(thrust proportional to the square of the command, as PX4-style simulators treat it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: Roll-, pitch- and yaw-sign pattern of the four motors (PX4 quad X order).
_ROLL = (-1.0, 1.0, 1.0, -1.0)
_PITCH = (1.0, -1.0, 1.0, -1.0)
_YAW = (1.0, 1.0, -1.0, -1.0)

Forces = tuple[float, float, float, float]


@dataclass(frozen=True)
class MixerOutput:
    """Rotor forces (N) after saturation, the wrench they really produce, and what was cut."""

    forces: Forces  # N, each in [0, Fmax]
    thrust: float  # N, achieved
    torque: tuple[float, float, float]  # N m, achieved
    rp_scale: float  # fraction of the roll/pitch torque kept (1 = all)
    yaw_scale: float  # fraction of the yaw torque kept (1 = all)
    saturated: bool


class QuadXMixer:
    """Allocation for a quad-X with arm length ``arm`` (m), yaw moment coefficient ``km``
    (N m of yaw per N of thrust, i.e. metres) and rotor force limit ``fmax`` (N).

    The sign patterns are orthogonal with squared norm 4, so the exact inverse is
    F_i = T/4 + roll_i Mx/(4 d) + pitch_i My/(4 d) + yaw_i Mz/(4 km).
    """

    def __init__(self, arm: float, km: float, fmax: float) -> None:
        for name, v in (("arm", arm), ("km", km), ("fmax", fmax)):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} = {v!r}: must be finite and positive")
        self.arm, self.km, self.fmax = float(arm), float(km), float(fmax)
        self.d = self.arm / math.sqrt(2.0)

    def wrench(self, forces: Any) -> tuple[float, tuple[float, float, float]]:
        """Collective thrust (N) and body torque (N m) produced by rotor forces (N)."""
        f = [float(x) for x in forces]
        d, km = self.d, self.km
        return (f[0] + f[1] + f[2] + f[3],
                (d * sum(s * x for s, x in zip(_ROLL, f, strict=True)),
                 d * sum(s * x for s, x in zip(_PITCH, f, strict=True)),
                 km * sum(s * x for s, x in zip(_YAW, f, strict=True))))

    def _parts(self, torque: Any) -> tuple[Forces, Forces]:
        rx, ry = torque[0] / (4.0 * self.d), torque[1] / (4.0 * self.d)
        rz = torque[2] / (4.0 * self.km)
        rp = tuple(_ROLL[i] * rx + _PITCH[i] * ry for i in range(4))
        yw = tuple(_YAW[i] * rz for i in range(4))
        return rp, yw  # type: ignore[return-value]

    def allocate(self, thrust: float, torque: Any) -> Forces:
        """Unsaturated rotor forces (N) for a thrust (N) and torque (N m): the exact inverse."""
        rp, yw = self._parts(torque)
        t = thrust / 4.0
        return tuple(t + rp[i] + yw[i] for i in range(4))  # type: ignore[return-value]

    def mix(self, thrust: float, torque: Any) -> MixerOutput:
        """Rotor forces in [0, Fmax] with the priority roll/pitch > thrust > yaw."""
        fmax = self.fmax
        tq = (float(torque[0]), float(torque[1]), float(torque[2]))
        if not (math.isfinite(thrust) and all(math.isfinite(x) for x in tq)):
            raise ValueError("thrust and torque must be finite")
        F_rp, F_yaw = self._parts(tq)
        # 1. Roll and pitch: scale down only if their spread alone exceeds [0, Fmax].
        lo, hi = min(F_rp), max(F_rp)
        spread = hi - lo
        rp_scale = 1.0 if spread <= fmax else fmax / spread
        if rp_scale < 1.0:
            F_rp = tuple(rp_scale * x for x in F_rp)  # type: ignore[assignment]
            lo, hi = lo * rp_scale, hi * rp_scale
        # 2. Collective, then 3. yaw. Rotor i gets t + F_rp[i] + s F_yaw[i] with the per-rotor
        # offset t and the yaw fraction s in [0, 1]. Thrust outranks yaw: t is the value
        # nearest thrust/4 for which some s keeps every rotor in [0, Fmax] (yaw can make room,
        # so a request that fits is never changed); then s is the largest that fits at t.
        tau = thrust / 4.0
        Y = abs(F_yaw[0])  # the yaw part has the same size on every rotor
        if Y == 0.0:
            t = min(max(tau, -lo), fmax - hi)
            s = 1.0
        else:
            up = [F_rp[i] for i in range(4) if F_yaw[i] > 0.0]  # rotors the yaw pushes up
            dn = [F_rp[i] for i in range(4) if F_yaw[i] < 0.0]
            lo_u, hi_u, lo_d, hi_d = min(up), max(up), min(dn), max(dn)
            # For a given s, t lies in [max(-lo_u - sY, -lo_d + sY), min(fmax - hi_u - sY,
            # fmax - hi_d + sY)], non-empty for s Y <= (fmax + lo_d - hi_u)/2.
            s_feas = min(1.0, max(0.0, (fmax + lo_d - hi_u) / (2.0 * Y)))
            s_a = min(max((lo_d - lo_u) / (2.0 * Y), 0.0), s_feas)  # minimises the lower end
            s_b = min(max((hi_d - hi_u) / (2.0 * Y), 0.0), s_feas)  # maximises the upper end
            t_lo = max(-lo_u - s_a * Y, -lo_d + s_a * Y)
            t_hi = min(fmax - hi_u - s_b * Y, fmax - hi_d + s_b * Y)
            t = min(max(tau, t_lo), t_hi)
            s = max(0.0, min(1.0, (fmax - t - hi_u) / Y, (t + lo_d) / Y))
        base = [x + t for x in F_rp]
        forces = tuple(min(fmax, max(0.0, base[i] + s * F_yaw[i])) for i in range(4))
        T, M = self.wrench(forces)
        saturated = rp_scale < 1.0 or s < 1.0 or abs(t - thrust / 4.0) > 1e-12
        return MixerOutput(forces, T, M, rp_scale, s, saturated)  # type: ignore[arg-type]

    def controls(self, forces: Any) -> Forces:
        """Actuator commands u in [0, 1] for rotor forces (N): F = Fmax u^2."""
        fmax = self.fmax
        return tuple(math.sqrt(min(fmax, max(0.0, float(f))) / fmax)
                     for f in forces)  # type: ignore[return-value]

    def forces_from_controls(self, u: Any) -> Forces:
        """Rotor forces (N) for actuator commands u (clipped to [0, 1])."""
        return tuple(self.fmax * min(1.0, max(0.0, float(x))) ** 2
                     for x in u)  # type: ignore[return-value]
