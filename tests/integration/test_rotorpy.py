"""The fcu flies a plant others wrote: rotorpy 3.0.0's PX4 multirotor (docs/rotorpy.md).

rotorpy.vehicles.px4_multirotor.PX4Multirotor runs unmodified in its own process
(tests/rotorpy_adapter.py) and listens on TCP (pymavlink ``tcpin:``) as PX4's simulators do;
a real fcu process connects out (``fcu --tcp``), flies from its own estimator
(``--attitude-source estimator``) on rotorpy's HIL_SENSOR (accel and gyro, no magnetometer),
with a parameter file designed for rotorpy's vehicle (tests/data/rotorpy_px4_quadx.*). A GCS
arms it once the estimator has aligned on the ground, lifts it off with a 15 deg roll
(OFFBOARD, since the hover thrust alone would leave it on rotorpy's ground, where rotorpy
flattens the attitude every step), then HOLD must bring it back level and keep it there.

Skipped, with the reason, when rotorpy is not installed (a dev dependency: rotorpy==3.0.0).
"""

from __future__ import annotations

import importlib.util
import json
import math
import socket
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from tests.support import ROOT, Gcs, free_port, process, wait_for

HAVE_ROTORPY = (importlib.util.find_spec("rotorpy") is not None
                and importlib.util.find_spec("rotorpy.vehicles.px4_multirotor") is not None)
pytestmark = pytest.mark.skipif(
    not HAVE_ROTORPY, reason="rotorpy is not installed (dev dependency: pip install "
    "rotorpy==3.0.0; it provides rotorpy.vehicles.px4_multirotor, the plant flown here)")

DATA = ROOT / "tests" / "data"
VEHICLE = DATA / "rotorpy_px4_quadx.yaml"
PARAMS = DATA / "rotorpy_px4_quadx.params"

DT = 0.002  # plant step, s (rotorpy's IMU noise is scaled for 500 Hz)
DURATION_S = 5.0  # simulated time the plant runs
LOG_FLUSH_STEPS = 25  # tests/rotorpy_adapter.py flushes its state log every 25 steps
LIFT_S = 1.0  # OFFBOARD lift-off with the tilt, simulated s
LIFT_ROLL_DEG = 15.0
LIFT_THRUST = 0.55  # of 4 Fmax = 11 N (the weight is 9.81 N)
SETTLE_S = 1.5  # after HOLD is selected, simulated s
LEVEL_BOUND_DEG = 0.5  # true tilt bound: level flight; after the tilt, state source
PEAK_BOUND_DEG = 20.0  # true tilt bound over the whole flight (tilt runs)
STATE_SETTLED_BOUND_DEG = 1.0  # state source, 1.5 s after the tilt (0.56 seen, still falling)
TILT_RESIDUAL_BOUND_DEG = 6.0  # estimator source, after the tilt (docs/rotorpy.md)


def _sim_time_s(log: Path) -> float:
    """The plant's simulated time: the last complete line of its log (flushed every
    LOG_FLUSH_STEPS steps), 0 before the first."""
    if not log.exists():
        return 0.0
    lines = log.read_text().splitlines()
    for ln in reversed(lines):
        try:
            return json.loads(ln)["t_us"] * 1e-6
        except (ValueError, KeyError):
            continue
    return 0.0


def _wait_sim(log: Path, t_s: float, timeout_s: float) -> bool:
    return wait_for(lambda: _sim_time_s(log) >= t_s, timeout_s, 0.01)


def _set_mode(gcs: Gcs, mode: int) -> int:
    return gcs.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                       mode)


def _arm_when_aligned(gcs: Gcs, timeout_s: float) -> tuple[int, int]:
    """ARM until ACCEPTED (DENIED while the estimator aligns): (attempts, result)."""
    end = time.monotonic() + timeout_s
    attempts, res = 0, -1
    while time.monotonic() < end:
        attempts += 1
        res = gcs.arm()
        if res == mavlink.MAV_RESULT_ACCEPTED:
            break
        time.sleep(0.05)
    return attempts, res


def test_rotorpy_px4_preset_is_px4_quad_x() -> None:
    """Motor order, spin and force law: rotorpy's own wrench, one rotor at a time, equals the
    fcu mixer's for the same rotor index (no reordering needed)."""
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.vehicles.px4_sihsim_quadx_params import quad_params as p

    from fcu.math.mixer import QuadXMixer
    from fcu.vehicle import load

    veh = load(VEHICLE)
    mixer = QuadXMixer(veh.arm_m, veh.km_m, veh.fmax_n)
    mr = Multirotor(p, aero=False)
    frd = np.diag([1.0, -1.0, -1.0])
    for i in range(4):
        for u in (0.3, 1.0):
            speeds = np.zeros(4)
            speeds[i] = u * p["rotor_speed_max"]  # what rotorpy does with controls[i] = u
            F, M = mr.compute_body_wrench(np.zeros(3), speeds, np.zeros(3))
            f = [0.0] * 4
            f[i] = veh.fmax_n * u * u  # the fcu's law: F = Fmax u^2
            T, tau = mixer.wrench(f)
            np.testing.assert_allclose(frd @ F, [0.0, 0.0, -T], atol=1e-6)
            np.testing.assert_allclose(frd @ M, tau, atol=1e-6)


def test_vehicle_file_and_params_match_rotorpy() -> None:
    from rotorpy.vehicles.px4_sihsim_quadx_params import quad_params as p

    from fcu.mavlink.paramfile import read as read_params
    from fcu.vehicle import load
    from tests.rotorpy_adapter import geometry

    g, veh = geometry(), load(VEHICLE)
    assert veh.mass_kg == pytest.approx(p["mass"])
    assert np.diag(veh.J).tolist() == pytest.approx(g["inertia_diag"])
    assert veh.arm_m == pytest.approx(g["arm_m"], rel=1e-5)
    assert veh.fmax_n == pytest.approx(g["fmax_n"])
    assert veh.km_m == pytest.approx(g["km_m"])
    values = read_params(PARAMS)
    assert values["VEH_MASS"] == pytest.approx(p["mass"])
    assert (values["VEH_JXX"], values["VEH_JYY"], values["VEH_JZZ"]) == pytest.approx(
        tuple(g["inertia_diag"]))
    assert values["VEH_ARM"] == pytest.approx(g["arm_m"], rel=1e-5)
    assert values["VEH_FMAX"] == pytest.approx(g["fmax_n"])
    assert values["VEH_KM"] == pytest.approx(g["km_m"])
    assert values["ATT_TS_MS"] >= DT * 1e3 and values["ATT_TS_MS"] / (DT * 1e3) == 2.0


def _tilt(q: Any) -> float:
    from tests.rotorpy_adapter import tilt_deg

    return tilt_deg(q)


def _fly(tmp_path: Path, roll_deg: float, source: str = "estimator") -> dict[str, Any]:
    """One flight: plant and fcu processes, arm after alignment, OFFBOARD lift-off with
    ``roll_deg`` of roll for LIFT_S, then HOLD to the end; the plant's log analysed."""
    t_start = time.monotonic()
    port, gcs_port = free_port(socket.SOCK_STREAM), free_port()
    log = tmp_path / "plant.jsonl"
    plant_args = ["-m", "tests.rotorpy_adapter", "--url", f"tcpin:127.0.0.1:{port}",
                  "--dt", str(DT), "--duration", str(DURATION_S), "--log", str(log),
                  "--connect-timeout", "20", "--wall-limit", "45"]
    fcu_args = ["-m", "fcu", "--tcp", f"127.0.0.1:{port}", "--connect-timeout", "20",
                "--attitude-source", source, "--params", str(PARAMS), "--no-param-store",
                "--gcs", f"127.0.0.1:{gcs_port}", "--telemetry-hz", "10"]
    if source == "state":  # rotorpy's HIL_STATE_QUATERNION rates are FLU: take the gyro
        fcu_args += ["--rates", "gyro"]
    marks: dict[str, float] = {}
    with process(plant_args, tmp_path, "rotorpy", env={"MAVLINK20": "1"}) as plant:
        assert wait_for(lambda: "Initializing MAVLink" in plant.stdout
                        or plant.popen.poll() is not None, 20.0), "the plant did not start"
        with process(fcu_args, tmp_path, "fcu") as f:
            gcs = Gcs(gcs_port)
            try:
                gcs.wait_heartbeat(15.0)
                assert _wait_sim(log, 0.1, 20.0), "the plant is not stepping: " + plant.stderr
                attempts, res = _arm_when_aligned(gcs, 20.0)
                assert res == mavlink.MAV_RESULT_ACCEPTED, gcs.texts()
                marks["armed"] = _sim_time_s(log)
                a = math.radians(roll_deg) / 2.0
                gcs.link.send(mavlink.MAVLink_set_attitude_target_message(
                    0, 1, 1, 7, (math.cos(a), math.sin(a), 0.0, 0.0), 0, 0, 0, LIFT_THRUST))
                assert _set_mode(gcs, 2) == mavlink.MAV_RESULT_ACCEPTED  # OFFBOARD
                marks["offboard"] = _sim_time_s(log)
                assert _wait_sim(log, marks["offboard"] + LIFT_S, 20.0)
                assert _set_mode(gcs, 0) == mavlink.MAV_RESULT_ACCEPTED  # HOLD
                marks["hold"] = _sim_time_s(log)
                plant.wait(max(1.0, 55.0 - (time.monotonic() - t_start)))
            finally:
                gcs.close()
            f.stop()
    summary = plant.summary()
    assert summary["ok"], summary
    rows = [json.loads(ln) for ln in log.read_text().splitlines()]
    t = np.array([r["t_us"] for r in rows]) * 1e-6
    tilt = np.array([_tilt(r["q"]) for r in rows])
    z = np.array([r["x"][2] for r in rows])
    flat = np.array([v for r in rows for v in (*r["q"], *r["x"], *r["v"], *r["w"])])
    u = np.array([r["u"] for r in rows if r["u"] is not None])
    lift = (t >= marks["offboard"]) & (t < marks["hold"])
    hold = t >= marks["hold"]
    settled = t >= marks["hold"] + SETTLE_S
    rep = {"source": source, "roll_deg": roll_deg, "marks": marks, "arm_attempts": attempts,
           "plant": summary, "t_end": float(t[-1]), "n": len(rows),
           "finite": bool(np.all(np.isfinite(flat)) and np.all(np.isfinite(u))),
           "u_in_range": bool(np.all((u >= 0.0) & (u <= 1.0))),
           "peak_tilt": float(tilt.max()), "lift_peak_tilt": float(tilt[lift].max()),
           "hold_peak_tilt": float(tilt[hold].max()),
           "settled_max_tilt": float(tilt[settled].max()), "z_hold_min": float(z[hold].min()),
           "z_end": float(z[-1]), "settled_s": float(t[-1] - t[settled][0])}
    print(json.dumps(rep))
    (tmp_path / "report.json").write_text(json.dumps(rep, indent=1))
    return rep


def _check_common(rep: dict[str, Any]) -> None:
    assert rep["finite"] and rep["u_in_range"], rep
    # rotorpy waits 10 ms for each reply, then commands zero: the fcu answered nearly always
    assert rep["plant"]["missed_replies"] <= 0.01 * rep["n"], rep
    if rep["source"] == "estimator":
        # refused while the estimator aligns (0.5 s at rest), then accepted; the sim time of
        # the acceptance is read from the plant's log, which lags the plant by up to its flush
        # interval (LOG_FLUSH_STEPS steps of DT); the log's time is a running sum of DT, so
        # a lag of exactly that interval reads 1 ulp low (0.44999999999999996): 1e-9 s slack
        assert rep["arm_attempts"] > 1, rep
        assert rep["marks"]["armed"] >= 0.5 - LOG_FLUSH_STEPS * DT - 1e-9, rep
    assert rep["z_hold_min"] > 0.05, rep  # airborne: rotorpy's ground is not holding it
    # flown long enough after settling (the plant stops at DURATION_S, or at its wall-time
    # limit on a loaded machine: rotorpy's Radau step costs about 5 ms of CPU per 2 ms)
    assert rep["settled_s"] >= 1.0, rep


@pytest.mark.timeout(90)
def test_fcu_holds_rotorpy_px4_plant_level(tmp_path: Path) -> None:
    """The brief's flight: aligned at rest on rotorpy's ground, armed, a level lift-off, HOLD:
    the true tilt stays within LEVEL_BOUND_DEG over the whole flight."""
    rep = _fly(tmp_path, 0.0)
    _check_common(rep)
    assert rep["peak_tilt"] < LEVEL_BOUND_DEG, rep


@pytest.mark.slow
@pytest.mark.timeout(90)
@pytest.mark.parametrize("source", ["estimator", "state"])
def test_fcu_recovers_rotorpy_px4_plant_from_a_tilt(tmp_path: Path, source: str) -> None:
    """A 15 deg roll command during lift-off, then HOLD. On rotorpy's HIL_STATE_QUATERNION
    (the truth) the law levels the plant; on the fcu's estimator a residual tilt remains:
    in flight the accelerometer measures thrust along body z, not gravity, so the
    accelerometer correction (EST_W_ACC) pulls the estimate to level while the vehicle is
    not (docs/rotorpy.md)."""
    rep = _fly(tmp_path, LIFT_ROLL_DEG, source)
    _check_common(rep)
    assert rep["lift_peak_tilt"] > 2.0, rep  # the tilt command was flown
    assert rep["peak_tilt"] < PEAK_BOUND_DEG, rep
    bound = STATE_SETTLED_BOUND_DEG if source == "state" else TILT_RESIDUAL_BOUND_DEG
    assert rep["settled_max_tilt"] < bound, rep
