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
first-order lag of sitl.plant.rk4_step). For the estimator's side (sitl.runner.EstimatorSide,
``--nav estimator``) ``replay_estimator`` does the same with the stand and, every IMU period,
the IMU and the estimator of the kernels' estimator lanes (sitl.kernels.estimator_lane), its
state carrying the estimator's counters and health flags (fcu.math.estimator.update_state),
and the law at each Ts on the estimate. Other sides are replayed in CPython by
sitl.kernel_run.

Outputs, one row per update (``COLUMNS``: name and width), the applied forces (samples, 4)
and the stop: code (``STOP_*``) and the sample index where the run ended.
"""

from __future__ import annotations

import numba
import numpy as np

from fcu.math import estimator as fe
from fcu.math import kernels as fk
from fcu.math import quat, so3, vec
from sitl import plant as sp
from sitl.kernels import compiled, estimator_lane, start, streams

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


@numba.njit(inline="always")
def _state(hist, k):  # pragma: no cover - compiled
    """Plant sample k of a kernel history: q (w-first), Omega (rad/s), R (row-major)."""
    q = (hist[k, 0], hist[k, 1], hist[k, 2], hist[k, 3])
    return q, (hist[k, 4], hist[k, 5], hist[k, 6]), quat.quat_to_mat(q)


@numba.njit(inline="always")
def _lost(R, w, spin2):  # pragma: no cover - compiled
    """sitl.loop.state_lost's test: STOP_NAN_STATE, STOP_SPIN or STOP_NONE."""
    sR = 0.0
    for j in range(9):
        sR += R[j]
    if not (np.isfinite(sR) and np.isfinite(w[0] + w[1] + w[2])):
        return STOP_NAN_STATE
    if w[0] * w[0] + w[1] * w[1] + w[2] * w[2] > spin2:
        return STOP_SPIN
    return STOP_NONE


@numba.njit(inline="always")
def _tick(row, t, R, w, Rb, Ob, phi, chi, Rd, Wd, dWd, J, Ji, robust, kR, kW, c, dR, dE, a,
          thrust, fmax, k_rp, k_yaw):  # pragma: no cover - compiled
    """One controller update at t (us) on the measurement (Rb, Ob; errors phi, chi applied)
    of the true (R, w): the errors, the law (3.21)/(4.13), the mixer and the controls
    (fcu.math.controller.AttitudeController.tick), the actuator model; its COLUMNS into row.
    Returns (the rotor force commands F_cmd (N), False for a non-finite control)."""
    Psi, eR, eW, M, Fm, sat, u, ok = fk.control(Rb, Ob, Rd, Wd, dWd, robust, J, Ji, kR, kW, c,
                                                 dR, dE, a, thrust, fmax, k_rp, k_yaw)
    if not ok:
        return (0.0, 0.0, 0.0, 0.0), False
    Fc = sp.forces_of_controls(u, fmax)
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
    i = _put(row, i, Fm)
    i = _put(row, i, u)
    row[i] = 1.0 if sat else 0.0
    _put(row, i + 1, Fc)
    return Fc, True


@numba.njit(inline="always")
def _hold(F_app, F, Fc, k, last, fmax, lag, lag_full):  # pragma: no cover - compiled
    """The forces rk4_step applies (its Fb) over the steps k .. last - 1 under the held
    command Fc (N): clipped, or the exact first-order lag from F; rows k + 1 .. last of
    F_app. Returns the forces at sample last."""
    g0, g1, g2, g3 = _clip(Fc[0], fmax), _clip(Fc[1], fmax), _clip(Fc[2], fmax), \
        _clip(Fc[3], fmax)
    for kk in range(k + 1, last + 1):
        if lag:
            F = (g0 + (F[0] - g0) * lag_full, g1 + (F[1] - g1) * lag_full,
                 g2 + (F[2] - g2) * lag_full, g3 + (F[3] - g3) * lag_full)
        else:
            F = (g0, g1, g2, g3)
        F_app[kk, 0], F_app[kk, 1], F_app[kk, 2], F_app[kk, 3] = F
    return F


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
        q, w, R = _state(hist, k)
        t = k * h_us
        code = _lost(R, w, spin2)
        if code != STOP_NONE:
            return m, code, k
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
        Fc, ok = _tick(out[m], t, R, w, Rb, Ob, phi, chi, Rd, Wd, dWd, J, Ji, robust, kR, kW,
                       c, dR, dE, a, thrust, fmax, k_rp, k_yaw)
        if not ok:
            return m, STOP_NAN_CONTROL, k
        m += 1
        next_t = (t // ts_us + 1) * ts_us  # fcu.math.sampling.ZeroOrderHold
        k_next = (next_t + h_us - 1) // h_us  # the first plant sample at or after it
        last = min(k_next, n_steps, n - 1)
        F = _hold(F_app, F, Fc, k, last, fmax, lag, lag_full)
        if last == k:
            return m, -1, k  # the history ends at this update, yet the run goes on
        k = k_next
    return m, STOP_NONE, n_steps


#: The estimator replay's rows (sitl.estimation.EstimationRecord.add): run time (us), the
#: true and the estimated attitude (w-first), the true rate and the bias-corrected gyro.
EST_COLUMNS = (("t_us", 1), ("q_true", 4), ("q_est", 4), ("w_true", 3), ("w_est", 3))
EST_WIDTH = sum(w for _, w in EST_COLUMNS)


@numba.njit(cache=True)
def stand(ist, est, q, k0, k1, imf, per, ek, em, period, grid, min_us,
          limit):  # pragma: no cover - compiled
    """sitl.runner.EstimatorSide.stand compiled: sitl.kernels.estimator_lane.stand_aligned."""
    return estimator_lane.stand_aligned(ist, est, q, k0, k1, imf, per, ek, em, period, grid,
                                        min_us, limit)


@numba.njit(cache=True)
def replay_estimator(hist, n, ts_us, h_us, n_steps, period, t0, ist, est, ik0, ik1, imf, per,
                     ek, em, Rd, Wd, dWd, J, Ji, robust, kR, kW, c, dR, dE, a, thrust, fmax,
                     k_rp, k_yaw, lag, lag_full, F0, spin2, out, est_out,
                     F_app):  # pragma: no cover - compiled
    """``replay`` for sitl.runner.EstimatorSide after its stand (``stand``: the IMU's and
    the estimator's states ``ist``, ``est`` at the release, sensor time t0 us): every IMU
    ``period`` (us) the state checks, the IMU and the estimator at sensor time t0 + t, a row
    of ``est_out`` (EST_COLUMNS) per gyro sample, and at each Ts the law on the estimate (a
    row of ``out``); the held command between. Returns (updates, estimation rows, stop code,
    sample index of the stop, the estimator's final state)."""
    F = F0
    for j in range(4):
        F_app[0, j] = F0[j]
    m = 0
    n_est = 0
    Fc = (0.0, 0.0, 0.0, 0.0)  # EstimatorSide._F before the first update
    next_z = 0  # fcu.math.sampling.ZeroOrderHold: the first call is due
    k = 0
    while k < n_steps:
        if k >= n:
            return m, n_est, -1, k, est
        q, w, R = _state(hist, k)
        t = k * h_us
        code = _lost(R, w, spin2)
        if code != STOP_NONE:
            return m, n_est, code, k, est
        ist, est, took = estimator_lane.sense(ist, est, t0 + t, q, w, F, ik0, ik1, imf, per,
                                              ek, em)
        qe, we = est[0], est[2]
        if took:  # EstimationRecord.add
            row = est_out[n_est]
            row[0] = t
            _put(row, _put(row, _put(row, _put(row, 1, q), qe), w), we)
            n_est += 1
        if t >= next_z:  # EstimatorSide.update at a Ts: the law on est.R, est.rate
            next_z = (t // ts_us + 1) * ts_us
            Rb = quat.quat_to_mat(qe)
            chi = (we[0] - w[0], we[1] - w[1], we[2] - w[2])
            Fc, ok = _tick(out[m], t, R, w, Rb, we, fe.rotvec_between(q, qe), chi, Rd, Wd,
                           dWd, J, Ji, robust, kR, kW, c, dR, dE, a, thrust, fmax, k_rp,
                           k_yaw)
            if not ok:
                return m, n_est, STOP_NAN_CONTROL, k, est
            m += 1
        k_next = (t + period + h_us - 1) // h_us  # the first plant sample at t + period
        last = min(k_next, n_steps, n - 1)
        F = _hold(F_app, F, Fc, k, last, fmax, lag, lag_full)
        if last == k:
            return m, n_est, -1, k, est
        k = k_next
    return m, n_est, STOP_NONE, n_steps, est


def ready() -> None:
    """numba's one-time set-up in this process (its CPU target: the numpy support it imports
    on the first call of any compiled function, about 0.2 s), done by calling the smallest
    kernel here, the collector paused and numba's BLAS probe answered without importing
    scipy.linalg (sitl.kernels.start.first_dispatch): afterwards a run's wall time is its
    own (sitl.kernel_run)."""
    with start.first_dispatch():
        _clip(0.0, 1.0)


def buffers(n_updates: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Empty outputs of ``replay`` for at most n_updates updates and n samples."""
    return np.zeros((n_updates, WIDTH)), np.zeros((n, 4))


def estimation_buffer(n_samples: int) -> np.ndarray:
    """Empty estimation rows of ``replay_estimator`` for at most n_samples gyro samples."""
    return np.zeros((n_samples, EST_WIDTH))
