"""Quad-X mixer (fcu.math.mixer) and sample-and-zero-hold timing (fcu.math.sampling).

Expected values come from the geometry in the mixer's docstring (PX4 quad-X order, FRD body
axes, rotor i at r_i pushing (0, 0, -F_i)), derived here with numpy's cross product, and from
the thesis vehicle: arm 0.25 m, Fmax 5 N (Table 7.1 / section 7.4), km 0.016 m
(fcu/data/thesis_quad.yaml).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from fcu.math.mixer import QuadXMixer
from fcu.math.sampling import ZeroOrderHold
from fcu.vehicle import thesis_vehicle

FAST = settings(max_examples=200, deadline=None)

ARM, KM, FMAX = 0.25, 0.016, 5.0
D = ARM / math.sqrt(2.0)
#: Rotor positions (m, FRD) and yaw reaction per newton, from the docstring table.
POSITIONS = np.array([[D, D, 0.0], [-D, -D, 0.0], [D, -D, 0.0], [-D, D, 0.0]])
YAW_PER_N = np.array([KM, KM, -KM, -KM])  # CCW rotors 0, 1 give +z (FRD)


def _mixer() -> QuadXMixer:
    v = thesis_vehicle()
    assert (v.arm_m, v.km_m, v.fmax_n) == (ARM, KM, FMAX)
    return QuadXMixer(v.arm_m, v.km_m, v.fmax_n)


MIXER = _mixer()


def _reference_wrench(F: np.ndarray) -> tuple[float, np.ndarray]:
    """Thrust sum F_i and torque sum r_i x (0, 0, -F_i) + yaw reaction (independent of fcu)."""
    tq = sum(np.cross(r, [0.0, 0.0, -f]) for r, f in zip(POSITIONS, F, strict=True))
    tq = tq + np.array([0.0, 0.0, YAW_PER_N @ F])
    return float(np.sum(F)), tq


forces = st.tuples(*[st.floats(-5.0, 10.0, allow_nan=False)] * 4).map(np.array)
thrusts = st.floats(-10.0, 40.0, allow_nan=False)
torques = st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(-0.2, 0.2)).map(
    np.array)
big = st.floats(-1e3, 1e3, allow_nan=False)
any_torques = st.tuples(big, big, big).map(np.array)


# --------------------------------------------------------------------------------------------
# Allocation = inverse of the wrench map
# --------------------------------------------------------------------------------------------

@FAST
@given(forces)
def test_wrench_matches_the_rotor_geometry(F: np.ndarray) -> None:
    """wrench(F) is sum r_i x (0, 0, -F_i) plus the yaw reaction km (+1, +1, -1, -1) F."""
    thrust, torque = MIXER.wrench(F)
    thrust_ref, torque_ref = _reference_wrench(F)
    assert thrust == pytest.approx(thrust_ref, abs=1e-12)
    np.testing.assert_allclose(torque, torque_ref, rtol=0, atol=1e-12)


@FAST
@given(thrusts, torques)
def test_allocate_inverts_wrench(T: float, M: np.ndarray) -> None:
    """wrench(allocate(T, M)) = (T, M) and allocate(wrench(F)) = F: an exact inverse."""
    F = MIXER.allocate(T, M)
    thrust, torque = MIXER.wrench(F)
    assert thrust == pytest.approx(T, abs=1e-12)
    np.testing.assert_allclose(torque, M, rtol=0, atol=1e-12)
    np.testing.assert_allclose(MIXER.allocate(*MIXER.wrench(F)), F, rtol=0, atol=1e-12)


def test_px4_quad_x_order_and_signs() -> None:
    """Per rotor, 1 N up: from r x (0, 0, -1) = (-y, x, 0),
    rotor 0 front-right (+d, +d): roll -d (right side rises), pitch +d (nose up), yaw +km;
    rotor 1 rear-left (-d, -d): roll +d, pitch -d, yaw +km (CCW);
    rotor 2 front-left (+d, -d): roll +d, pitch +d, yaw -km (CW);
    rotor 3 rear-right (-d, +d): roll -d, pitch -d, yaw -km (CW); d = 0.25/sqrt(2) m."""
    expected = [(-D, D, KM), (D, -D, KM), (D, D, -KM), (-D, -D, -KM)]
    for i, tq in enumerate(expected):
        F = [0.0] * 4
        F[i] = 1.0
        thrust, torque = MIXER.wrench(F)
        assert thrust == 1.0
        assert torque == pytest.approx(tq, abs=1e-15), f"rotor {i}"


def test_pure_requests_allocate_as_expected() -> None:
    """Hover (9.81 N, no torque) is 9.81/4 N per rotor; a pure +roll torque Mx loads the left
    rotors 1, 2 by Mx/(4 d) and unloads the right rotors 0, 3 by the same (from the table)."""
    np.testing.assert_allclose(MIXER.allocate(9.81, (0.0, 0.0, 0.0)), [9.81 / 4] * 4)
    dF = 0.1 / (4 * D)
    np.testing.assert_allclose(MIXER.allocate(8.0, (0.1, 0.0, 0.0)),
                               [2 - dF, 2 + dF, 2 + dF, 2 - dF], atol=1e-15)


def test_mixer_refuses_bad_parameters_and_requests() -> None:
    for arm, km, fmax in ((0.0, KM, FMAX), (ARM, -1.0, FMAX), (ARM, KM, math.nan)):
        with pytest.raises(ValueError, match="must be finite and positive"):
            QuadXMixer(arm, km, fmax)
    with pytest.raises(ValueError, match="finite"):
        MIXER.mix(math.nan, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="finite"):
        MIXER.mix(10.0, (0.0, math.inf, 0.0))


# --------------------------------------------------------------------------------------------
# Saturation and priority
# --------------------------------------------------------------------------------------------

def _fits(F: tuple[float, ...]) -> bool:
    return all(0.0 <= f <= FMAX for f in F)


@settings(max_examples=300, deadline=None)
@given(st.floats(-100.0, 100.0, allow_nan=False), st.one_of(torques, any_torques))
def test_mix_always_within_limits_and_reports_what_it_produced(T: float,
                                                               M: np.ndarray) -> None:
    """Whatever is asked, every force is in [0, Fmax]; the reported wrench is the one the
    forces produce; the scales are in [0, 1]."""
    out = MIXER.mix(T, M)
    assert _fits(out.forces)
    T2, M2 = MIXER.wrench(out.forces)
    assert out.thrust == T2 and out.torque == M2
    assert 0.0 <= out.rp_scale <= 1.0 and 0.0 <= out.yaw_scale <= 1.0


@FAST
@given(st.floats(0.0, 20.0), torques)
def test_mix_is_the_plain_allocation_when_it_fits(T: float, M: np.ndarray) -> None:
    """If the unsaturated allocation is already in [0, Fmax], mix returns it unchanged."""
    F = MIXER.allocate(T, M)
    out = MIXER.mix(T, M)
    if _fits(F):
        np.testing.assert_allclose(out.forces, F, rtol=0, atol=1e-12)
        assert not out.saturated and out.rp_scale == 1.0 and out.yaw_scale == 1.0
    elif min(F) < -1e-9 or max(F) > FMAX + 1e-9:
        assert out.saturated  # (shifts below 1e-12 N per rotor are not flagged, by design)


def _thrust_range_lp(rp: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Independent reference: the smallest and largest per-rotor offset t for which some yaw
    fraction s in [0, 1] keeps every t + rp_i + s y_i in [0, Fmax].

    A two-variable linear program solved exactly by its vertices: t's feasible interval at
    a given s is [L(s), U(s)] with L = max_i(-rp_i - s y_i) (convex) and U = min_i(Fmax -
    rp_i - s y_i) (concave), so min L and max U over the feasible s lie at s = 0, s = 1 or
    where two of the eight lines cross. (scipy's linprog was used here before; HiGHS called
    the degenerate case infeasible where the scaled roll/pitch span exactly Fmax and the
    feasible set is a segment: T = 0, M = (13, 1.2e-7, 1.2e-7).)"""
    lo_c, up_c = -rp, FMAX - rp  # the lines a - s y_i
    a = np.concatenate([lo_c, up_c])
    b = np.concatenate([y, y])
    cand = [0.0, 1.0]
    for i in range(8):
        for j in range(i + 1, 8):
            if b[i] != b[j]:
                with np.errstate(over="ignore"):  # near-parallel lines: sc is +-inf, unused
                    sc = (a[i] - a[j]) / (b[i] - b[j])
                if 0.0 <= sc <= 1.0:
                    cand.append(float(sc))
    s = np.array(cand)
    L = np.max(lo_c[None, :] - s[:, None] * y[None, :], axis=1)
    U = np.min(up_c[None, :] - s[:, None] * y[None, :], axis=1)
    ok = L <= U + 1e-9
    assert ok.any()
    return float(L[ok].min()), float(U[ok].max())


@settings(max_examples=200, deadline=None)
@given(st.floats(-50.0, 50.0, allow_nan=False), st.one_of(torques, any_torques))
@example(0.0, np.array((12.0, 1.192092896e-07, 1.192092896e-07)))  # roll/pitch span Fmax
def test_priority_roll_pitch_then_thrust_then_yaw(T: float, M: np.ndarray) -> None:
    """The priority of the docstring, as properties of the output:
    1. roll/pitch: kept exactly when their allocation alone spans at most Fmax, otherwise
       scaled (same direction) so that they span exactly Fmax;
    2. thrust: as close to T as keeping the (scaled) roll/pitch allows with some yaw fraction
       s in [0, 1]: per-rotor collective = clip(T/4, t_lo, t_hi) with t_lo, t_hi from a
       linear program (solved exactly by its vertices, 1e-6 N of tolerance); yaw adds nothing to
       the thrust (its pattern +1 +1 -1 -1 sums to 0);
    3. yaw: achieved = s * requested with s in [0, 1]; if s < 1 a rotor that the yaw pushes
       further is already at its bound (s is the largest that fits)."""
    out = MIXER.mix(T, M)
    rp = np.array(MIXER.allocate(0.0, (M[0], M[1], 0.0)))
    spread = rp.max() - rp.min()
    tol = 1e-9 * (1.0 + np.abs(M).max())
    if spread <= FMAX:
        assert out.rp_scale == 1.0
        np.testing.assert_allclose(out.torque[:2], M[:2], rtol=0, atol=tol)
    else:
        assert out.rp_scale == pytest.approx(FMAX / spread, rel=1e-12)
        np.testing.assert_allclose(out.torque[:2], out.rp_scale * M[:2], rtol=0, atol=tol)
    rp = out.rp_scale * rp
    y = np.array(MIXER.allocate(0.0, (0.0, 0.0, M[2])))
    t_lo, t_hi = _thrust_range_lp(rp, y)
    assert out.thrust == pytest.approx(4 * min(max(T / 4, t_lo), t_hi), abs=1e-6)
    if -rp.min() <= T / 4 <= FMAX - rp.max():  # fits with no yaw at all: thrust is exact
        assert out.thrust == pytest.approx(T, abs=1e-9)
    assert out.torque[2] == pytest.approx(out.yaw_scale * M[2], abs=1e-9)
    if out.yaw_scale < 1.0:
        push = np.sign(M[2]) * np.array([1.0, 1.0, -1.0, -1.0])
        F = np.array(out.forces)
        at_bound = ((push > 0) & (F >= FMAX - 1e-9)) | ((push < 0) & (F <= 1e-9))
        assert at_bound.any()


def test_a_request_that_fits_only_thanks_to_yaw_is_kept() -> None:
    """T = 15 N, M = (0.5, 0.5, 0.0625) N m allocates to (4.7266, 4.7266, 4.1877, 1.3592) N,
    inside [0, 5]; without its yaw part rotor 2 would need 3.75 + sqrt(2) = 5.164 N.

    This failed before the fix in fcu/mixer.py: the collective was shifted for the roll/pitch
    forces alone (to 5 - sqrt(2) per rotor) before yaw was added, cutting the thrust to
    14.34 N although the whole request fits (and thrust ranks above yaw)."""
    F = MIXER.allocate(15.0, (0.5, 0.5, 0.0625))
    assert _fits(F)
    out = MIXER.mix(15.0, (0.5, 0.5, 0.0625))
    np.testing.assert_allclose(out.forces, F, rtol=0, atol=1e-12)
    assert not out.saturated


def test_thrust_is_shifted_as_little_as_yaw_lets_it() -> None:
    """T = 0 with M = (0.5, -0.5, 0.0625) N m. Derived: roll/pitch forces (-sqrt 2, sqrt 2, 0,
    0) N, yaw part Y = 0.0625/(4 km) = 0.9765625 N (+ on rotors 0, 1). A rotor must not go
    negative: t >= sqrt 2 - s Y (rotor 0) and t >= s Y (rotors 2, 3); the least collective is
    at s Y = sqrt(2)/2, t = sqrt(2)/2, so thrust = 2 sqrt 2 = 2.828 N and the yaw keeps
    s = 0.70711/0.97656 = 0.72408. (Shifting for roll/pitch alone would give 4 sqrt 2.)"""
    out = MIXER.mix(0.0, (0.5, -0.5, 0.0625))
    assert out.thrust == pytest.approx(2 * math.sqrt(2), abs=1e-12)
    assert out.yaw_scale == pytest.approx(math.sqrt(0.5) / 0.9765625, rel=1e-12)
    assert out.torque == pytest.approx((0.5, -0.5, out.yaw_scale * 0.0625), abs=1e-12)


def test_roll_torque_is_kept_and_thrust_gives_way() -> None:
    """T = 20 N (all four rotors at Fmax) with Mx = 0.3 N m: the roll part is -+0.3/(4 d) =
    -+0.42426 N, so the collective shifts down to Fmax - 0.42426 per rotor, i.e. forces
    (5 - 0.84853, 5, 5, 5 - 0.84853), thrust 20 - 1.69706 = 18.30294 N, roll exactly 0.3."""
    out = MIXER.mix(20.0, (0.3, 0.0, 0.0))
    r = 0.3 / (4 * D)
    assert r == pytest.approx(0.424264, rel=1e-6)
    np.testing.assert_allclose(out.forces, [5 - 2 * r, 5, 5, 5 - 2 * r], atol=1e-12)
    assert out.torque == pytest.approx((0.3, 0.0, 0.0), abs=1e-12)
    assert out.thrust == pytest.approx(20 - 4 * r, abs=1e-12)
    assert out.rp_scale == 1.0 and out.saturated


def test_roll_and_pitch_kept_with_zero_thrust_request() -> None:
    """T = 0 with (Mx, My) = (0.2, -0.1) N m: thrust rises just enough that no rotor goes
    negative; the torque is kept exactly."""
    out = MIXER.mix(0.0, (0.2, -0.1, 0.0))
    assert min(out.forces) == pytest.approx(0.0, abs=1e-15)
    assert out.torque == pytest.approx((0.2, -0.1, 0.0), abs=1e-12)
    assert out.thrust > 0.0


def test_yaw_is_cut_first() -> None:
    """T = 10 N, Mx = 0.1 N m, Mz = 1 N m (yaw part 1/(4 km) = 15.625 N per rotor, far beyond
    Fmax): roll and thrust are kept exactly and yaw is scaled to the largest fraction that
    fits. Derived: base forces 2.5 -+ 0.1/(4 d) = (2.35858, 2.64142, 2.64142, 2.35858); yaw
    adds +15.625 s to rotors 0, 1 and removes it from 2, 3; the binding rotors are 1 (up to
    5 N) and 3 (down to 0), both giving s = 2.35858/15.625 = 0.150949."""
    out = MIXER.mix(10.0, (0.1, 0.0, 1.0))
    base_low = 2.5 - 0.1 / (4 * D)
    s = (FMAX - (2.5 + 0.1 / (4 * D))) / (1.0 / (4 * KM))
    assert s == pytest.approx(base_low / 15.625, rel=1e-12)
    assert s == pytest.approx(0.150949, rel=1e-5)
    assert out.yaw_scale == pytest.approx(s, rel=1e-12)
    assert out.thrust == pytest.approx(10.0, abs=1e-12)
    assert out.torque == pytest.approx((0.1, 0.0, s * 1.0), abs=1e-12)
    assert out.rp_scale == 1.0 and out.saturated


def test_roll_pitch_alone_too_large_are_scaled_in_direction() -> None:
    """(Mx, My) = (3, 4) N m: the roll/pitch forces span (|Mx| + |My|)/(2 d) = 19.80 N > Fmax,
    so they are scaled by Fmax/19.80 = 0.25254 keeping the direction; yaw is then cut to 0
    (rotors sit at both bounds)."""
    out = MIXER.mix(10.0, (3.0, 4.0, 0.5))
    span = (3.0 + 4.0) / (2 * D)
    assert out.rp_scale == pytest.approx(FMAX / span, rel=1e-12)
    assert out.torque[0] / out.torque[1] == pytest.approx(0.75, rel=1e-12)
    assert min(out.forces) == pytest.approx(0.0, abs=1e-12)
    assert max(out.forces) == pytest.approx(FMAX, abs=1e-12)


# --------------------------------------------------------------------------------------------
# Actuator commands F = Fmax u^2
# --------------------------------------------------------------------------------------------

@FAST
@given(st.tuples(*[st.floats(0.0, FMAX)] * 4), st.tuples(*[st.floats(0.0, 1.0)] * 4))
def test_controls_round_trip(F: tuple[float, ...], u: tuple[float, ...]) -> None:
    """controls and forces_from_controls are inverse on [0, Fmax] and [0, 1]."""
    np.testing.assert_allclose(MIXER.forces_from_controls(MIXER.controls(F)), F, rtol=1e-12,
                               atol=1e-14)
    np.testing.assert_allclose(MIXER.controls(MIXER.forces_from_controls(u)), u, rtol=1e-12,
                               atol=1e-12)


def test_controls_are_square_roots_and_clip() -> None:
    """F = Fmax u^2: Fmax/4 -> 0.5, Fmax -> 1, 0 -> 0; outside the range they clip."""
    assert MIXER.controls([FMAX / 4, FMAX, 0.0, FMAX / 100]) == pytest.approx(
        (0.5, 1.0, 0.0, 0.1), abs=1e-15)
    assert MIXER.controls([-1.0, 7.0, 0.0, 0.0])[:2] == (0.0, 1.0)
    assert MIXER.forces_from_controls([0.5, 1.0, -0.2, 1.5]) == pytest.approx(
        (FMAX / 4, FMAX, 0.0, FMAX), abs=1e-15)


# --------------------------------------------------------------------------------------------
# Sample-and-zero-hold timing
# --------------------------------------------------------------------------------------------

def test_zoh_with_regular_sensor_times() -> None:
    """Ts = 4000 us, sensor every 1000 us: updates at 0, 4000, 8000, ... only."""
    zoh = ZeroOrderHold(4000)
    due = [t for t in range(0, 20001, 1000) if zoh.due(t)]
    assert due == [0, 4000, 8000, 12000, 16000, 20000]


def test_zoh_with_irregular_times() -> None:
    """Times 0, 1500, 3999, 4000, 4001, 9000, 11999, 12000: due at 0 (first call), 4000 (the
    next multiple), 9000 (past 8000, the next multiple), 12000 (the multiple after 9000)."""
    zoh = ZeroOrderHold(4000)
    times = [0, 1500, 3999, 4000, 4001, 9000, 11999, 12000]
    assert [zoh.due(t) for t in times] == [True, False, False, True, False, True, False, True]


def test_zoh_first_call_off_grid_and_reset() -> None:
    """A first call at 1500 is due and schedules 4000; reset makes the next call due and can
    change Ts."""
    zoh = ZeroOrderHold(4000)
    assert zoh.due(1500) and not zoh.due(3999) and zoh.due(4000)
    zoh.reset()
    assert zoh.due(4001) and not zoh.due(7999) and zoh.due(8000)
    zoh.reset(2500)
    assert zoh.due(8001) and not zoh.due(9999) and zoh.due(10000) and not zoh.due(12499)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 50_000), st.lists(st.integers(1, 30_000), min_size=1, max_size=60))
def test_zoh_updates_exactly_when_a_new_multiple_is_reached(ts: int,
                                                            steps: list[int]) -> None:
    """For any increasing time sequence, a call at t is due iff it is the first call or t has
    reached the first multiple of Ts after the last update time t_last:
    t >= (t_last // Ts + 1) Ts, i.e. t // Ts > t_last // Ts (reference model in the test)."""
    zoh = ZeroOrderHold(ts)
    t = 0
    last: int | None = None
    for dt in steps:
        t += dt
        expected = last is None or t // ts > last // ts
        assert zoh.due(t) == expected, (ts, t, last)
        if expected:
            last = t


@pytest.mark.parametrize("bad", [0, -4000, 4000.0, "4000", None])
def test_zoh_refuses_bad_periods(bad: object) -> None:
    with pytest.raises(ValueError, match="us"):
        ZeroOrderHold(bad)  # type: ignore[arg-type]
