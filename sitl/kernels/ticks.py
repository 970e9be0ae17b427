"""The controller updates of a single-vehicle kernel run, recomputed compiled (numba).

sitl.kernel_run rebuilds sitl.runner.run's result from the kernel's (q, Omega) history. For
the in-process side on the navigation model (sitl.runner.InProcessSide: hover thrust, a
constant attitude command, nav none/random/bias) this module does it in one compiled loop
over the update instants, with the very functions the interpreter runs (registered with numba
by sitl.kernels.compiled, compiled without fastmath: the interpreter's bits): the state checks
of sitl.loop.state_lost, the navigation draw and R_bar = R z, Omega_bar = Omega + chi
(sitl.navigation.Navigation.measure, (4.2)-(4.5)), the errors, the law (3.21)/(4.13), the
mixer and the controls (fcu.math.controller.AttitudeController.tick), the actuator model;
and the rotor forces applied at every plant sample (clipped commands, or the exact
first-order lag of sitl.plant.rk4_step). Other sides (the estimator's) are replayed in
CPython by sitl.kernel_run.

Outputs, one row per update (``COLUMNS``: name and width), the applied forces (samples, 4)
and the stop: code (``STOP_*``) and the sample index where the run ended.
"""

from __future__ import annotations

import numba
import numpy as np

from fcu.math import kernels as fk
from fcu.math import quat, so3, vec
from sitl import plant as sp
from sitl.kernels import compiled, streams

#: How the replayed run ended: flown to the end, a non-finite state, |Omega| over the spin
#: limit (sitl.loop.state_lost), a non-finite control (the mixer refuses it: sitl.runner's
#: side halts with NAN).
STOP_NONE, STOP_NAN_STATE, STOP_SPIN, STOP_NAN_CONTROL = 0, 1, 2, 3
#: The per-update columns (UpdateRecord's fields, sitl.loop), in order, with their widths.
COLUMNS = (("t_us", 1), ("R", 9), ("Omega", 3), ("R_bar", 9), ("Omega_bar", 3), ("phi", 3),
           ("chi", 3), ("eR_bar", 3), ("eW_bar", 3), ("Psi_bar", 1), ("torque", 3), ("F_mix", 4),
           ("controls", 4), ("saturated", 1), ("F_cmd", 4))
WIDTH = sum(w for _, w in COLUMNS)
assert compiled.CACHE_DIR  # the kernels' cache folder and registrations come first


@numba.njit(cache=True)
def _clip(f, fmax):  # pragma: no cover - compiled
    """A rotor force command limited to [0, fmax] as sitl.plant.rk4_step limits it."""
    if f < 0.0:
        return 0.0
    if f > fmax:
        return fmax
    return f


@numba.njit(cache=True)
def _put(row, i, xs):  # pragma: no cover - compiled
    """Write the floats of tuple xs into row from column i; the next column."""
    for x in xs:
        row[i] = x
        i += 1
    return i


@numba.njit(cache=True)
def replay(hist, n, ts_us, h_us, n_steps, kind, k0, k1, kappa, chim, Rd, Wd, dWd, J, Ji,
           robust, kR, kW, c, dR, dE, a, thrust, fmax, k_rp, k_yaw, lag, lag_full, F0, spin2,
           out, F_app):  # pragma: no cover - compiled
    """Replay the updates of a kernel run: ``hist`` (n used rows: q, Omega per plant sample)
    on the ZOH grid of Ts ``ts_us`` (plant step ``h_us``, ``n_steps`` steps); rows of ``out``
    (COLUMNS) per update, ``F_app`` (n, 4) the applied rotor forces from ``F0``. Returns
    (updates, stop code, sample index of the stop)."""
    F = F0
    for j in range(4):
        F_app[0, j] = F0[j]
    m = 0
    k = 0
    n_meas = 0
    while k < n_steps:
        if k >= n:
            return m, -1, k  # the history ends before this update: a disagreement
        q = (hist[k, 0], hist[k, 1], hist[k, 2], hist[k, 3])
        w = (hist[k, 4], hist[k, 5], hist[k, 6])
        R = quat.quat_to_mat(q)
        t = k * h_us
        sR = 0.0
        for j in range(9):
            sR += R[j]
        if not (np.isfinite(sR) and np.isfinite(w[0] + w[1] + w[2])):
            return m, STOP_NAN_STATE, k
        if w[0] * w[0] + w[1] * w[1] + w[2] * w[2] > spin2:
            return m, STOP_SPIN, k
        if kind == streams.NAV_NONE:
            Rb = R
            Ob = w
            phi = (0.0, 0.0, 0.0)
            chi = (0.0, 0.0, 0.0)
        else:
            phi, chi = streams.nav_errors(kind, k0, k1, n_meas, kappa, chim)
            if kind == streams.NAV_RANDOM:
                n_meas += 1
            Rb = vec.mm(R, so3.rodrigues(phi))
            Ob = (w[0] + chi[0], w[1] + chi[1], w[2] + chi[2])
        Psi, eR, eW, al = fk.attitude_errors(Rb, Ob, Rd, Wd, dWd)
        if robust:
            M = fk.robust_torque(Ob, eR, eW, al, J, Ji, kR, kW, c, dR, dE, a)
        else:
            M = fk.geometric_torque(Ob, eR, eW, al, J, kR, kW)
        if not (np.isfinite(thrust) and np.isfinite(M[0]) and np.isfinite(M[1])
                and np.isfinite(M[2])):
            return m, STOP_NAN_CONTROL, k
        f0, f1, f2, f3, _, _, sat = fk.mix(thrust, M[0], M[1], M[2], fmax, k_rp, k_yaw)
        u = fk.controls(f0, f1, f2, f3, fmax)
        Fc = sp.forces_of_controls(u, fmax)
        row = out[m]
        row[0] = t
        i = _put(row, 1, R)
        i = _put(row, i, w)
        i = _put(row, i, Rb)
        i = _put(row, i, Ob)
        i = _put(row, i, phi)
        i = _put(row, i, chi)
        i = _put(row, i, eR)
        i = _put(row, i, eW)
        row[i] = Psi
        i = _put(row, i + 1, M)
        i = _put(row, i, (f0, f1, f2, f3))
        i = _put(row, i, u)
        row[i] = 1.0 if sat else 0.0
        _put(row, i + 1, Fc)
        m += 1
        next_t = (t // ts_us + 1) * ts_us  # fcu.math.sampling.ZeroOrderHold
        k_next = (next_t + h_us - 1) // h_us  # the first plant sample at or after it
        # the forces rk4_step applies over the steps k .. k_next - 1 (its Fb)
        g0, g1, g2, g3 = _clip(Fc[0], fmax), _clip(Fc[1], fmax), _clip(Fc[2], fmax), \
            _clip(Fc[3], fmax)
        last = min(k_next, n_steps, n - 1)
        for kk in range(k + 1, last + 1):
            if lag:
                F = (g0 + (F[0] - g0) * lag_full, g1 + (F[1] - g1) * lag_full,
                     g2 + (F[2] - g2) * lag_full, g3 + (F[3] - g3) * lag_full)
            else:
                F = (g0, g1, g2, g3)
            F_app[kk, 0], F_app[kk, 1], F_app[kk, 2], F_app[kk, 3] = F
        if last == k:
            return m, -1, k  # the history ends at this update, yet the run goes on
        k = k_next
    return m, STOP_NONE, n_steps


def buffers(n_updates: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Empty outputs of ``replay`` for at most n_updates updates and n samples."""
    return np.zeros((n_updates, WIDTH)), np.zeros((n, 4))
