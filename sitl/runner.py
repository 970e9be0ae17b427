"""The in-process runner: plant + navigation + control law + mixer in one process, no sockets.

``run(spec)`` flies the one loop of sitl.loop (ZOH at Ts -> navigation -> reference ->
controller side -> plant RK4 step, in integer microseconds) with the in-process controller
side, ``InProcessSide``: at every controller update the thrust source gives the collective
thrust and ``fcu.math.controller.AttitudeController.tick`` (the very code the fcu process
runs) computes the rotor forces; its actuator commands u (F = Fmax u^2) are held until the
next update.

Everything is recorded: the plant state after every step (true attitude, rate, position,
velocity, applied rotor forces), the held commanded forces, and at every controller update
the measurement (R_bar, Omega_bar and the errors phi, chi applied), the measured errors
(eR_bar, eW_bar, Psi_bar), the torque, the mixer's forces and the controls (``tick_*`` keys;
attitudes as w-first quaternions; sitl.loop.UpdateRecord). True errors on the plant grid are
computed afterwards, vectorised (sitl.metrics, ``finish_run``, shared with the MAVLink side).
``RunResult.save`` writes an npz of the time histories and a JSON summary beside it.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fcu.design import bounds as design
from fcu.math.controller import AttitudeController
from fcu.math.laws import Command, GeometricLaw, RobustBounds, RobustLaw
from fcu.math.mixer import QuadXMixer
from fcu.math.quat import quat_to_mat
from fcu.math.vec import Mat3, Vec3
from sitl import estimation, metrics
from sitl.altitude import AltitudeHold, HoverThrust
from sitl.imu import FIELDS_RESET

# What one run is (RunSpec, RunError, the limits) lives with the loop it feeds, sitl.loop;
# the rest of the SITL takes it from here.
from sitl.loop import MAX_STEPS as MAX_STEPS
from sitl.loop import SPIN_LIMIT as SPIN_LIMIT
from sitl.loop import Halt, PlantSide, UpdateRecord, new_record, simulate
from sitl.loop import RunError as RunError
from sitl.loop import RunSpec as RunSpec
from sitl.metrics import Ellipse, Outcome
from sitl.navigation import FIELDS_ACCEL, FIELDS_GYRO, FIELDS_MAG, Imu, ImuSample, Measurement
from sitl.plant import Forces, PlantState


@dataclass
class RunResult:
    """Time histories (numpy arrays), the JSON summary and the outcome of one run."""

    spec: RunSpec
    arrays: dict[str, np.ndarray]
    summary: dict[str, Any]
    outcome: Outcome
    ellipse: Ellipse

    def save(self, npz_path: str | Path, json_path: str | Path | None = None,
             every: int = 1, summary: dict[str, Any] | None = None) -> None:
        """Write the time histories (npz, with the summary as a JSON string under
        'summary_json'; plant-grid arrays thinned to every ``every``-th sample) and the
        summary (JSON; default: the npz path with .json)."""
        p = Path(npz_path)
        js = json.dumps(self.summary if summary is None else summary, indent=2,
                        allow_nan=False)
        np.savez(p, summary_json=np.array(js), **self.thinned(every))
        jp = Path(json_path) if json_path is not None else p.with_suffix(".json")
        jp.write_text(js + "\n")

    def thinned(self, every: int = 1) -> dict[str, np.ndarray]:
        """The arrays with plant-grid histories (not tick_* or imu_*) kept every N-th."""
        if every == 1:
            return self.arrays
        n = len(self.arrays["t_us"])
        return {k: (v[::every] if not k.startswith(("tick_", "imu_")) and len(v) == n else v)
                for k, v in self.arrays.items()}


def save_many(results: list[RunResult], labels: list[str], npz_path: str | Path,
              summary: dict[str, Any], every: int = 1) -> None:
    """Several runs in one npz (keys ``LABEL__name``) and their combined JSON summary."""
    p = Path(npz_path)
    js = json.dumps(summary, indent=2, allow_nan=False)
    arrays = {f"{lb}__{k}": v for r, lb in zip(results, labels, strict=True)
              for k, v in r.thinned(every).items()}
    np.savez(p, summary_json=np.array(js), **arrays)
    p.with_suffix(".json").write_text(js + "\n")


def build_law(spec: RunSpec) -> tuple[GeometricLaw, RobustBounds]:
    """The control law of a spec: the robust law (4.13) with bounds of the design problem,
    or the geometric law (3.21)."""
    bounds = RobustBounds.for_design(spec.gains, spec.problem)
    J = spec.vehicle.J
    if spec.law == "geometric":
        return GeometricLaw(spec.gains, J), bounds
    return RobustLaw(spec.gains, J, bounds), bounds


class InProcessSide:
    """The in-process controller side of the loop (sitl.loop.ControllerSide): at every
    controller update the thrust source gives the collective thrust and
    ``fcu.math.controller.AttitudeController.tick`` (the very code the fcu process runs) the
    rotor forces; their actuator commands u (F = Fmax u^2) are held until the next update."""

    period_us = None  # called at the ZOH's updates only

    def __init__(self, spec: RunSpec, world: PlantSide) -> None:
        veh, cfg, plant = spec.vehicle, world.cfg, world.plant
        law, _ = build_law(spec)
        self._tick = AttitudeController(law, QuadXMixer(veh.arm_m, veh.km_m, veh.fmax_n)).tick
        if spec.altitude_hold:
            src: AltitudeHold | HoverThrust = AltitudeHold(cfg, spec.ts_us * 1e-6,
                                                           h_ref=-spec.p0[2])
        else:
            src = HoverThrust(cfg)
        self._thrust = src.thrust
        self._height_ref = spec.reference.height_setpoint if spec.altitude_hold else None
        self._forces = plant.forces_from_controls  # after plant_side installed the faults
        self.records: list[UpdateRecord] = []
        self.imu_records: list[ImuSample] = []
        self._record = self.records.append
        imu = Imu(seed=spec.seed, g=cfg.g) if spec.imu else None
        self._imu = None if imu is None else (imu.sample, plant.acceleration,
                                              self.imu_records.append)

    def update(self, t_us: int, s: PlantState, R: Mat3, sensed: Measurement, cmd: Command,
               fresh: bool) -> Forces:
        """One controller update at t_us (us): rotor force commands, N (Halt with NAN for
        a non-finite control)."""
        href = self._height_ref
        T = self._thrust(t_us, s, sensed.R_bar, None if href is None else href(t_us))
        try:
            out = self._tick(sensed.R_bar, sensed.Omega_bar, cmd, T)
        except ValueError:
            raise Halt(Outcome.NAN, f"non-finite control at t = {t_us / 1e6:g} s") from None
        F_cmd = self._forces(out.controls)
        e, mix = out.errors, out.mix
        self._record(new_record(UpdateRecord, (t_us, R, s.Omega, sensed, e.eR, e.eW, e.Psi,
                                               out.torque, mix.forces, out.controls, T,
                                               cmd.Rd, mix.saturated, F_cmd)))
        if self._imu is not None:
            sample, accel, keep = self._imu
            keep(sample(t_us, s, accel(s)))
        return F_cmd


class EstimatorSide(InProcessSide):
    """The in-process side of ``--nav estimator`` (sitl.estimation): called every IMU period
    (``period_us``: gcd of the 1 ms gyro period and Ts, a whole number of plant steps), it
    samples the realistic IMU (sitl.imu) and runs ``fcu.math.estimator.AttitudeEstimator`` on
    every gyro sample; at each Ts the law flies on ``est.R`` and ``est.rate`` (bias-corrected
    gyro), and the rotor forces are held in between. The IMU's clock is sensor time: the stand
    (``stand``), then run time plus the release time."""

    def __init__(self, spec: RunSpec, world: PlantSide) -> None:
        super().__init__(spec, world)
        h = spec.plant_step_us
        self.imu = estimation.make_imu(world.cfg, spec.seed)
        self.period_us: int | None = self.period_of(self.imu.gyro.period_us, spec.ts_us, h)
        self.est = estimation.make_estimator(self.imu.config.field)
        self._accel = world.plant.acceleration
        self._t0 = 0  # sensor time of the release, us
        self._F: Forces = (0.0, 0.0, 0.0, 0.0)
        self._rec = estimation.EstimationRecord()
        self._stand: dict[str, Any] = {}
        self._ts_us = spec.ts_us
        self._keep_imu = spec.imu

    @staticmethod
    def period_of(gyro_us: int, ts_us: int, h_us: int) -> int:
        """The side's period (us): gcd of the gyro period and Ts when it is a whole number of
        plant steps h, else its gcd with h."""
        p = math.gcd(gyro_us, ts_us)
        return p if p % h_us == 0 else math.gcd(p, h_us)

    def _sense(self, t_sensor: int, s: PlantState, accel: Vec3) -> bool:
        """Sample the IMU at sensor time t_sensor (us) and feed the estimator; True when it
        took a gyro sample."""
        smp = self.imu.sample(t_sensor, s, accel)
        if smp is None or not smp.fields_updated & FIELDS_GYRO:
            return False
        bits = smp.fields_updated
        if bits & FIELDS_RESET:
            self.est.reset()
        self.est.update(t_sensor, (smp.xgyro, smp.ygyro, smp.zgyro),
                        (smp.xacc, smp.yacc, smp.zacc) if bits & FIELDS_ACCEL else None,
                        (smp.xmag, smp.ymag, smp.zmag) if bits & FIELDS_MAG else None)
        if self._keep_imu:
            self.imu_records.append(smp)
        return True

    def stand(self, s: PlantState, min_us: int) -> None:
        """The stand phase (sitl.estimation): the IMU on the held plant s for at least min_us
        (us) and until the estimator aligns (RunError after STAND_EXTRA_MAX_S more); the
        release at the next multiple of lcm(Ts, period) of sensor time."""
        wall0 = time.perf_counter()
        period = self.period_us or self._ts_us
        grid = estimation.stand_grid_us(self._ts_us, period)
        limit = min_us + round(estimation.STAND_EXTRA_MAX_S * 1e6)
        zero = (0.0, 0.0, 0.0)
        t = 0
        aligned_at: int | None = None
        while True:
            if t >= min_us and aligned_at is not None and t % grid == 0:
                break
            if t > limit:
                raise RunError(f"the estimator did not align on the stand within "
                               f"{limit / 1e6:g} s")
            self._sense(t, s, zero)
            if aligned_at is None and self.est.aligned:
                aligned_at = t
            t += period
        self._t0 = t
        self._stand = estimation.stand_info(t, min_us, aligned_at, self.est.bias,
                                            time.perf_counter() - wall0)

    def update(self, t_us: int, s: PlantState, R: Mat3, sensed: Measurement, cmd: Command,
               fresh: bool) -> Forces:
        """One IMU period at run time t_us (us): the estimator's update and, at each Ts, the
        law on the estimate; rotor force commands, N."""
        est = self.est
        if self._sense(self._t0 + t_us, s, self._accel(s)):
            self._rec.add(t_us, s.q, est.q, s.Omega, est.rate)
        if fresh:
            Rh, w = est.R, est.rate
            W = s.Omega
            m = Measurement(Rh, w, estimation.rotvec_between(s.q, est.q),
                            (w[0] - W[0], w[1] - W[1], w[2] - W[2]))
            self._F = super().update(t_us, s, R, m, cmd, True)
        return self._F

    def extra_arrays(self) -> dict[str, np.ndarray]:
        """The est_* histories (sitl.estimation.EstimationRecord.arrays), the attitude error
        with sitl.kernels.elementary's arctangent (sitl.kernels.estimator_lane.
        attitude_errors_deg: the compiled kernels' bits)."""
        return estimation_arrays(*self._rec.columns())

    def info(self) -> dict[str, Any]:
        """Summary keys: the stand and the estimator's state at the end."""
        est = self.est
        return {"stand": self._stand,
                "estimator": estimation.estimator_info(est.aligned, est.degraded,
                                                       est.accel_disagree, est.bias,
                                                       estimation.counters_dict(est))}


def estimation_arrays(t_us: np.ndarray, qt: np.ndarray, qe: np.ndarray, wt: np.ndarray,
                      we: np.ndarray) -> dict[str, np.ndarray]:
    """EstimatorSide's est_* histories of its records (sitl.estimation.record_arrays), the
    attitude error with sitl.kernels.elementary's arctangent (sitl.kernels.estimator_lane.
    attitude_errors_deg: the compiled kernels' bits)."""
    from sitl.kernels import estimator_lane  # plain Python (no numba)

    a = estimation.record_arrays(t_us, qt, qe, wt, we)
    a["est_att_err_deg"] = estimator_lane.attitude_errors_deg(qt, qe)
    return a


def side_for(spec: RunSpec) -> type[InProcessSide]:
    """The in-process side class that flies spec (EstimatorSide for nav 'estimator')."""
    return EstimatorSide if estimation.uses_estimator(spec.nav) else InProcessSide


def run(spec: RunSpec, progress: Callable[[int, int], None] | None = None) -> RunResult:
    """Simulate one run in-process (sitl.loop with the InProcessSide, or the EstimatorSide
    for nav 'estimator'). ``progress(done_steps, total_steps)`` is called now and then."""
    spec.validate()
    return finish_run(spec, *simulate(spec, side_for(spec), progress))


def quat_of_R(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (N,4), w-first with w >= 0, of rotation matrices (N,3,3). Row by row:
    N copies of one matrix (a held command) are converted once, with the same bits."""
    R = np.ascontiguousarray(R, dtype=float).reshape(-1, 3, 3)
    bits = R.reshape(len(R), 9).view(np.int64)
    if len(R) > 1 and bool(np.all(bits == bits[0])):
        return np.repeat(_quat_of_R(R[:1]), len(R), axis=0)
    return _quat_of_R(R)


def _quat_of_R(R: np.ndarray) -> np.ndarray:
    tr = np.einsum("nii->n", R)
    d = np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=-1)
    k = np.argmax(d, axis=1)
    q = np.empty((len(R), 4))
    s0 = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    cand = [
        np.stack([0.25 * s0, (R[:, 2, 1] - R[:, 1, 2]) / s0, (R[:, 0, 2] - R[:, 2, 0]) / s0,
                  (R[:, 1, 0] - R[:, 0, 1]) / s0], axis=-1)]
    for i in range(3):
        j, l = (i + 1) % 3, (i + 2) % 3
        si = 2.0 * np.sqrt(np.maximum(1.0 + R[:, i, i] - R[:, j, j] - R[:, l, l], 1e-300))
        c = np.empty((len(R), 4))
        c[:, 0] = (R[:, l, j] - R[:, j, l]) / si
        c[:, 1 + i] = 0.25 * si
        c[:, 1 + j] = (R[:, j, i] + R[:, i, j]) / si
        c[:, 1 + l] = (R[:, l, i] + R[:, i, l]) / si
        cand.append(c)
    for i in range(4):
        q[k == i] = cand[i][k == i]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.where(q[:, :1] < 0.0, -q, q)


def R_of_q(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (N,3,3) of unit quaternions (N,4) w-first (fcu.math.quat, on arrays)."""
    return np.stack(quat_to_mat(np.asarray(q, dtype=float).T), axis=-1).reshape(-1, 3, 3)


def flip_angle_deg(R: np.ndarray) -> np.ndarray:
    """Unwrapped rotation angle about body y, deg: atan2(R13, R11) (= theta for R = Ry(theta),
    the "pitch" of Figs 7.12-7.14, which goes past 90 deg unlike the ZYX pitch)."""
    return np.degrees(np.unwrap(np.arctan2(R[:, 0, 2], R[:, 0, 0])))


def finish_run(spec: RunSpec, a: dict[str, np.ndarray], bounds: RobustBounds,
               stopped: Outcome | None, stop_reason: str, wall_sim: float,
               info_side: dict[str, Any] | None = None) -> RunResult:
    """The RunResult of recorded arrays (public: the MAVLink bridge records the same way).
    ``info_side``: the controller side's extra summary keys (sitl.loop.Flight.info)."""
    t = a["t_s"]
    R = R_of_q(a["q"])
    Rd, Wd, dWd = spec.reference.batch(t)
    err = metrics.true_errors(R, a["Omega"], Rd, Wd)
    a.update({"eR": err["eR"], "eW": err["eW"], "Psi": err["Psi"], "eR_deg": err["eR_deg"],
              "eW_dps": err["eW_dps"], "q_d": quat_of_R(Rd), "Omega_d": Wd, "dOmega_d": dWd})
    a["flip_deg"] = flip_angle_deg(R)
    a["flip_cmd_deg"] = flip_angle_deg(Rd)
    ell = Ellipse.of(spec.gains, spec.problem)
    inside = ell.inside(err["eR_norm"], err["eW_norm"])
    a["inside_ellipse"] = inside
    outcome, settled, info = metrics.classify(t, err["eR_deg"], err["eW_dps"], inside, ell,
                                              stopped, spec.settle_fraction)
    # Measurement errors actually applied (for the bound checks).
    kap = _angles_deg(a["_R_tick"], a["_R_bar"])
    chi = np.degrees(np.linalg.norm(a["tick_Omega_bar"] - a["tick_Omega"], axis=1))
    a["tick_misalignment_deg"] = kap
    a["tick_rate_error_dps"] = chi
    for key, out in (("_R_tick", "tick_q"), ("_R_bar", "tick_q_bar"),
                     ("_R_tick_d", "tick_q_d")):
        a[out] = quat_of_R(a.pop(key)) if len(a[key]) else np.zeros((0, 4))
    ev = design.evaluate(spec.gains.kR, spec.gains.kW, spec.gains.c, spec.problem)
    ts_max = float(ev.ts_max)
    summary: dict[str, Any] = {
        "scenario": spec.scenario,
        "ts_ms": spec.ts_us / 1e3,
        "plant_step_ms": spec.plant_step_us / 1e3,
        "gains": {"kR": spec.gains.kR, "kW": spec.gains.kW, "c": spec.gains.c},
        "gains_source": spec.gains_source,
        "mode": spec.problem.mode.name,
        "conventions": spec.problem.conventions.name,
        "law": spec.law,
        "ts_max_ms": _num(ts_max * 1e3),
        "ts_over_ts_max": _num(spec.ts_us * 1e-6 / ts_max) if ts_max > 0 else None,
        "final_eR_deg": float(err["eR_deg"][-1]),
        "final_eW_dps": float(err["eW_dps"][-1]),
        "max_eR_deg": float(np.max(err["eR_deg"])),
        "max_eW_dps": float(np.max(err["eW_dps"])),
        # The error measure e of (7.1)-(7.2), k1 = 1, k2 = 1 s: sqrt(theta^2 + |eW|^2), deg.
        "max_error_measure_deg": float(np.max(np.hypot(err["eR_deg"], err["eW_dps"]))),
        "settled": settled,
        "diverged": outcome in (Outcome.DIVERGED, Outcome.NAN),
        "outcome": outcome.value,
        "stop_reason": stop_reason or None,
        "inside_ellipse_fraction": float(np.mean(inside)),
        "final_inside_ellipse": bool(inside[-1]),
        "ellipse": ell.to_dict(),
        "robust_bounds": {"deltaR": bounds.deltaR, "deltaE": bounds.deltaE, "a": bounds.a},
        "nav": spec.nav,
        "nav_max_misalignment_deg": float(np.max(kap)) if len(kap) else 0.0,
        "nav_max_rate_error_dps": float(np.max(chi)) if len(chi) else 0.0,
        "kappa_max_deg": math.degrees(spec.problem.kappa_max),
        "chi_max_dps": math.degrees(spec.problem.chi_max),
        "disturbance": spec.disturbance,
        "seed": spec.seed,
        "attitude_only": spec.attitude_only,
        "altitude_hold": spec.altitude_hold,
        "reference": spec.reference.describe(),
        "controller_updates": int(len(a["tick_t_us"])),
        "saturated_updates": int(np.sum(a["tick_saturated"])),
        "sim_seconds": float(t[-1]),
        "wall_seconds": wall_sim,
        "notes": list(spec.notes),
    }
    summary.update(info)
    if estimation.uses_estimator(spec.nav):
        summary.update(_estimator_summary(spec, a, info_side or {}))
    return RunResult(spec, a, json_safe(summary), outcome, ell)


def _estimator_summary(spec: RunSpec, a: dict[str, np.ndarray], side: dict[str, Any]
                       ) -> dict[str, Any]:
    """The summary keys of a nav 'estimator' run: the side's (stand, estimator) and the
    estimation error (sitl.estimation.estimation_summary) when the plant saw the estimate."""
    out = dict(side)
    if "est_t_us" in a:
        out["estimation"] = estimation.estimation_summary(a)
    else:
        out["estimation"] = {"available": False, "reason": side.get(
            "estimation_reason", "the plant does not see the fcu's estimate")}
        # the plant's records then hold the truth, not what the fcu flew on
        out["nav_max_misalignment_deg"] = None
        out["nav_max_rate_error_dps"] = None
    return out


def json_safe(x: Any) -> Any:
    """x with every non-finite float replaced by None (JSON has no NaN or Infinity)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    return x


def _angles_deg(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Rotation angle between each A[i] and B[i], deg (2.26, via atan2 for accuracy)."""
    if len(A) == 0:
        return np.zeros(0)
    X = np.einsum("nji,njk->nik", A, B)
    S = X - np.swapaxes(X, 1, 2)
    s = 0.5 * np.linalg.norm(np.stack([S[:, 2, 1], S[:, 0, 2], S[:, 1, 0]], axis=-1), axis=1)
    c = 0.5 * (np.einsum("nii->n", X) - 1.0)
    return np.degrees(np.arctan2(s, c))


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None
