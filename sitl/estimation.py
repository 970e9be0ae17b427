"""Flying on the fcu's attitude estimate (``--nav estimator``): what both controller sides share.

With ``RunSpec.nav == "estimator"`` the controller does not get the navigation model's
(R_bar, Omega_bar) but an estimate computed from the realistic IMU of ``sitl.imu`` (gyro and
accelerometer 1 kHz, magnetometer 100 Hz, barometer 50 Hz, vibration tied to the rotor forces):

- in-process (``sitl.runner.EstimatorSide``) the plant side runs
  ``fcu.math.estimator.AttitudeEstimator`` on every IMU sample and the law at each Ts on
  ``est.R`` and ``est.rate`` (the bias-corrected gyro);
- over the link (``sitl.bridge.LinkSide``) the plant sends only HIL_SENSOR from the same IMU,
  ``fields_updated`` saying what was sampled (bits 0-12, bit 31 on the first sample of a run:
  the plant restarted), and the fcu runs its own estimator (``fcu --attitude-source
  estimator``).

The accelerometer reads specific force, f = R^T (a - g e3): on the attitude-only plant (CG
held, a = 0) that is gravity, -R^T g e3; in 6 DOF it is the thrust and drag along the body.

**The stand.** Every estimator run begins with a stand phase (``RunSpec.stand_us``, at least
that long and until the estimator is aligned, or over the link until the fcu accepts arming):
the plant is held at the initial attitude R0 with zero rate and the motors off (the vehicle is
disarmed until then), so the IMU reads gravity and the estimator aligns; then the vehicle is
released with the scenario's Omega0 and the run's clock starts at 0. The stand ends on a
multiple of lcm(Ts, side period) of sensor time, so the controller's zero-order hold (in-process
and in the fcu) updates at the release.

This module holds the IMU set-up and the estimation-error record and statistics; the sides
are in sitl.runner and sitl.bridge.
"""

from __future__ import annotations

import math
from dataclasses import asdict, replace
from typing import Any

import numpy as np

from fcu.math.estimator import AttitudeEstimator, EstimatorConfig
from fcu.math.estimator import rotvec_between as rotvec_between  # phi of (4.2)
from fcu.math.units import DEG
from fcu.math.vec import ZERO
from sitl.imu import EarthField, Imu, ImuConfig, Vibration
from sitl.plant import Plant, PlantConfig, PlantState

#: The navigation kind that flies on the estimator.
ESTIMATOR = "estimator"
#: Default stand phase of an estimator run, s (``--stand-s``).
STAND_S = 2.0
#: How long a stand may go on past its planned length waiting for the alignment (in-process)
#: or for the fcu to accept arming (over the link), s of sensor time.
STAND_EXTRA_MAX_S = 30.0
#: Home altitude of the barometer, m AMSL (sitl.bridge.HOME: FIUBA, Buenos Aires).
HOME_ALT_M = 25.0
#: Percentiles of the estimation error reported in the summary.
PERCENTILES = (50, 95, 99)
#: The Earth field of every run (sitl.imu's default: about Buenos Aires).
FIELD = EarthField()


def uses_estimator(nav: str) -> bool:
    """Whether a run with this navigation kind flies on the estimator."""
    return nav == ESTIMATOR


def make_imu(cfg: PlantConfig, seed: int, field: EarthField = FIELD) -> Imu:
    """The realistic IMU of one run (sitl.imu, seeded by the run's seed): vibration scaled to
    the plant's hover force (N), the barometer's home at HOME_ALT_M (m)."""
    return Imu(ImuConfig(field=field,
                         vibration=replace(Vibration(), hover_force_n=cfg.hover_force),
                         home_alt_m=HOME_ALT_M, g=cfg.g), seed=seed)


def make_estimator(field: EarthField = FIELD) -> AttitudeEstimator:
    """The estimator the fcu runs, configured for the IMU's Earth field (rad)."""
    return AttitudeEstimator(EstimatorConfig(mag_declination=field.declination,
                                             mag_inclination=field.inclination))


def stand_state(plant: Plant, R0: Any, p0: Any) -> PlantState:
    """The plant on its stand: attitude R0, zero rate, at p0 (m, NED), at rest, motors off."""
    return plant.initial_state(R0, ZERO, p0, F=(0.0, 0.0, 0.0, 0.0))


def release_time(t_us: int, grid_us: int) -> int:
    """The first multiple of grid_us (us) at or after t_us (us)."""
    return -(-t_us // grid_us) * grid_us


def stand_grid_us(ts_us: int, period_us: int) -> int:
    """The grid (us) the stand ends on: lcm(Ts, the side's sample period)."""
    return math.lcm(ts_us, period_us)


class EstimationRecord:
    """The true and estimated attitude and rate at every estimator update after the release
    (t_us run time; q w-first quaternions; rates rad/s, body)."""

    __slots__ = ("t_us", "q_true", "q_est", "w_true", "w_est")

    def __init__(self) -> None:
        self.t_us: list[int] = []
        self.q_true: list[tuple[float, ...]] = []
        self.q_est: list[tuple[float, ...]] = []
        self.w_true: list[tuple[float, ...]] = []
        self.w_est: list[tuple[float, ...]] = []

    def add(self, t_us: int, q_true: Any, q_est: Any, w_true: Any, w_est: Any) -> None:
        """One estimator update at run time t_us (us)."""
        self.t_us.append(t_us)
        self.q_true.append(q_true)
        self.q_est.append(q_est)
        self.w_true.append(w_true)
        self.w_est.append(w_est)

    def arrays(self) -> dict[str, np.ndarray]:
        """``est_*`` histories: est_t_us, est_q (estimate), est_rate (bias-corrected gyro,
        rad/s), est_att_err_deg (angle between true and estimated attitude, deg) and
        est_rate_err_dps (|true rate - bias-corrected gyro|, deg/s)."""
        return record_arrays(*self.columns())

    def columns(self) -> tuple[np.ndarray, ...]:
        """The records as arrays: t_us (int64), q_true, q_est (N, 4), w_true, w_est (N, 3)."""
        n = len(self.t_us)
        return (np.array(self.t_us, dtype=np.int64),
                np.array(self.q_true, dtype=float).reshape(n, 4),
                np.array(self.q_est, dtype=float).reshape(n, 4),
                np.array(self.w_true, dtype=float).reshape(n, 3),
                np.array(self.w_est, dtype=float).reshape(n, 3))


def record_arrays(t_us: np.ndarray, qt: np.ndarray, qe: np.ndarray, wt: np.ndarray,
                  we: np.ndarray) -> dict[str, np.ndarray]:
    """EstimationRecord.arrays of the recorded columns: run times (us, int64), true and
    estimated quaternions (N, 4), true rates and bias-corrected gyro (N, 3, rad/s)."""
    return {"est_t_us": t_us, "est_q": qe, "est_rate": we,
            "est_att_err_deg": quat_angle_deg(qt, qe),
            "est_rate_err_dps": np.degrees(np.linalg.norm(we - wt, axis=1))}


def quat_angle_deg(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Rotation angle (deg) between unit quaternions qa[i] and qb[i] (N, 4), w-first:
    2 atan2(|vec(qa^* qb)|, |scalar(qa^* qb)|), accurate at small angles."""
    w = np.sum(qa * qb, axis=1)
    # vector part of conj(qa) (x) qb
    v = (qa[:, :1] * qb[:, 1:] - qb[:, :1] * qa[:, 1:]
         - np.cross(qa[:, 1:], qb[:, 1:]))
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w)))


def _stats(x: np.ndarray) -> dict[str, float | None]:
    if len(x) == 0:
        return {"rms": None, "max": None, **{f"p{p}": None for p in PERCENTILES}}
    out: dict[str, float | None] = {"rms": float(np.sqrt(np.mean(x * x))),
                                    "max": float(np.max(x))}
    for p, v in zip(PERCENTILES, np.percentile(x, PERCENTILES), strict=True):
        out[f"p{p}"] = float(v)
    return out


def estimation_summary(a: dict[str, np.ndarray]) -> dict[str, Any]:
    """The summary's ``estimation`` entry from the est_* arrays: attitude error (deg) and
    rate error (deg/s) RMS, max and percentiles over every estimator update after the
    release, and over the last 20 % of the run (the settled part)."""
    t = a["est_t_us"]
    att, rate = a["est_att_err_deg"], a["est_rate_err_dps"]
    last = t >= (t[-1] * 0.8 if len(t) else 0)
    return {"available": True, "samples": int(len(t)),
            "attitude_error_deg": _stats(att), "rate_error_dps": _stats(rate),
            "final_window": {"attitude_error_deg": _stats(att[last]),
                             "rate_error_dps": _stats(rate[last])},
            "what": "true vs estimated attitude (angle, deg) and true rate vs the "
                    "bias-corrected gyro (deg/s), at every estimator update after the "
                    "release"}


def counters_dict(est: AttitudeEstimator) -> dict[str, int]:
    """The estimator's event counters (fcu.math.estimator.EstimatorCounters) as a dict."""
    return {k: int(v) for k, v in asdict(est.counters).items()}


def bias_dps(est: AttitudeEstimator) -> list[float]:
    """The estimator's gyro-bias estimate, deg/s."""
    return bias_list_dps(est.bias)


def bias_list_dps(b: Any) -> list[float]:
    """A gyro-bias estimate b (rad/s, 3) in deg/s."""
    return [x / DEG for x in b]


def stand_info(t_us: int, min_us: int, aligned_at: int | None, bias: Any, wall_s: float
               ) -> dict[str, Any]:
    """The summary's ``stand``: released at sensor time t_us after at least min_us, first
    aligned at aligned_at (us, None: never), the bias then (rad/s), its wall time (s)."""
    return {"stand_s": t_us / 1e6, "planned_stand_s": min_us / 1e6,
            "align_s": None if aligned_at is None else aligned_at / 1e6,
            "release_sensor_time_s": t_us / 1e6, "bias_at_release_dps": bias_list_dps(bias),
            "wall_seconds": wall_s}


def estimator_info(aligned: bool, degraded: bool, accel_disagree: bool, bias: Any,
                   counters: dict[str, int]) -> dict[str, Any]:
    """The summary's ``estimator``: the in-process estimator's flags, bias (rad/s) and
    event counters at the end of the run."""
    return {"where": "in-process (fcu.math.estimator.AttitudeEstimator)",
            "aligned": aligned, "degraded": degraded, "accel_disagree": accel_disagree,
            "bias_dps": bias_list_dps(bias), "counters": counters}
