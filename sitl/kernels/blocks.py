"""Navigation lanes flown in blocks: time outer, lanes inner, vectorised across lanes (numba).

sitl.kernels.compiled flies each lane through its whole run, sample after sample (``_fly``):
its arithmetic is one long chain of dependent scalar operations. Here a block of up to
``BLOCK`` lanes advances one plant sample at a time, and each stage of the sample is a loop
over the block's lanes whose body is the very scalar function of that stage (the same
function objects compiled.py registers: nothing is written a second time). LLVM's loop
vectoriser turns those loops into SIMD code, four lanes per AVX2 instruction or eight per
AVX-512 one (compiled.WIDE_VECTORS): the same IEEE operations in the same order on each
lane, hence the same bits as compiled._fly and the reference runner
(tests/unit/test_kernels.py, test_kernel_blocks.py).

A stage vectorises when its body has no call and no early return. The few operations that
are calls (atan2, sine and cosine) or loops (the rejection sampler's rare fourth try) are
taken out into short scalar passes over the lanes that need them:

1. statistics (vector): quat_to_mat, trace.sample_errors and trace.update_at for every lane,
   stored (masked) where the lane runs and its sample does not need its angle; the samples
   that do (trace.angle_needed: the first sample, a maximum it may raise, a design without an
   ellipse) are taken by a scalar pass (trace.update, with its atan2); an ended lane's
   accumulator is left as it was;
2. at a controller update (any lane due at this sample; lanes whose Ts differs are due at
   other samples): the state checks and the navigation draws (vector: streams.in_ball3,
   three rejection tries), then a scalar pass that ends lost lanes (NAN, DIVERGED), takes the
   next update time (an integer division), goes on with the 11 % of draws whose three tries
   were all rejected (streams.in_ball_rest) and takes Rodrigues' sine and cosine
   (so3.rodrigues_coeffs), then the law, the mixer and the actuator model (vector:
   so3.rodrigues_of, then ``_law``: fcu.math.kernels.control, sitl.plant.forces_of_controls,
   on the measured attitude and rate stored in rows RB); a refused request ends its lane
   (NAN);
3. the disturbance (scalar, only when a lane draws one from its table) and one RK4 step for
   every lane (vector: sitl.plant.rk4_step).

A lane that ends keeps its accumulator and its outcome; the block's arithmetic goes on over
its state (never read again), so the other lanes are untouched. The block stops when every
lane has ended or the run is over. Scope: compiled.py's navigation lanes (none, random, bias)
without the estimator and without a history; batch.run_batch sends the estimator lanes to
sitl.kernels.estimator_blocks (the same stages, the IMU's and the estimator's in between).

The block's state is two arrays (floats, integers) of BLOCK columns, its named parts views of
their rows: the rows' offsets from one base are then constants, and LLVM proves that the
loops' rows do not overlap instead of checking it at run time before each loop (with a
separate array per part those checks cost about 10 % of the time). What it still checks
(between the two arrays) needs more run-time checks than LLVM's defaults allow: two options
raise its limits (set process-wide in compiled.py, next to its inliner threshold).

Rules that keep a loop over lanes vectorised (each one was found by a loop that stayed
scalar): the body calls no libm function and has no inner loop of unknown length; the
functions it inlines have one return each, or branches whose results are floats (a branch that
returns different tuples leaves a merge of aggregates that LLVM cannot widen: hence
fcu.math.kernels.control's single return and trace.raise_max's form); a conditional store is
an ``if`` around the store, never ``A[l] = x if c else A[l]`` (that read-modify-write kept the
law's loop scalar, 3x slower); the jitted entry points use numpy's error model (Python's checks
every division for zero and raises). The speed-up is then about 3x for the RK4 step and 2-3x
for the law, less for the statistics (benchmarks/README.md, "Compiled kernels").
"""

from __future__ import annotations

import numba
import numpy as np
from numba import prange

from fcu.math import kernels as fk
from fcu.math import quat, so3, vec
from sitl import plant as sp
from sitl.kernels import compiled as kc
from sitl.kernels import streams, trace
from sitl.kernels.borrow import borrow, keep

#: Lanes per block (the arrays of one block stay within the core's first-level cache).
BLOCK = 32
#: fly_blocks takes the first N_ARGS of sitl.campaign.batch's kernel arguments as one tuple
#: (lf ... w0; the estimator constants that follow them are sitl.kernels.estimator_blocks').
N_ARGS = 17

#: Rows of a block's lane constants C (floats): Rd, Omega_d, dOmega_d, gains (kR, kW, c,
#: deltaR, deltaE, a), kappa_max, chi_max, the ellipse (W11, W12, W22, r), the bias lanes'
#: phi, chi, |phi|^2 and Rodrigues coefficients (a, b).
C_RD, C_WD, C_DWD, C_GAIN, C_KAPPA, C_CHI, C_ELL, C_BPHI, C_BCHI, C_BT2, C_BAB = (
    0, 9, 12, 15, 21, 22, 23, 27, 30, 33, 34)
NC = 36
#: Rows of a block's lane integers I: the lane, navigation kind, stream key (2), Ts (us), a
#: disturbance table?, the hold command?, the final window's first sample, an ellipse?
I_LANE, I_KIND, I_K0, I_K1, I_TS, I_TABLE, I_HOLD, I_KWIN, I_EXISTS = range(9)
NIB = 9
#: Rows of a block's integer state K: next update (us), next disturbance draw (us), its
#: index, measurements drawn, samples recorded, outcome.
K_NEXT, K_NEXTD, K_JD, K_NMEAS, K_NREC, K_OUT = range(6)
NK = 6


@numba.njit(inline="always")
def _get3(A, r, l):  # pragma: no cover - compiled
    return (A[r, l], A[r + 1, l], A[r + 2, l])


@numba.njit(inline="always")
def _get4(A, r, l):  # pragma: no cover - compiled
    return (A[r, l], A[r + 1, l], A[r + 2, l], A[r + 3, l])


@numba.njit(inline="always")
def _get9(A, r, l):  # pragma: no cover - compiled
    return (A[r, l], A[r + 1, l], A[r + 2, l], A[r + 3, l], A[r + 4, l], A[r + 5, l],
            A[r + 6, l], A[r + 7, l], A[r + 8, l])


@numba.njit(inline="always")
def _get16(A, l):  # pragma: no cover - compiled
    return (A[0, l], A[1, l], A[2, l], A[3, l], A[4, l], A[5, l], A[6, l], A[7, l], A[8, l],
            A[9, l], A[10, l], A[11, l], A[12, l], A[13, l], A[14, l], A[15, l])


@numba.njit(inline="always")
def _put3(A, r, l, v):  # pragma: no cover - compiled
    A[r, l], A[r + 1, l], A[r + 2, l] = v


@numba.njit(inline="always")
def _put4(A, r, l, v):  # pragma: no cover - compiled
    A[r, l], A[r + 1, l], A[r + 2, l], A[r + 3, l] = v


@numba.njit(inline="always")
def _put9(A, r, l, v):  # pragma: no cover - compiled
    (A[r, l], A[r + 1, l], A[r + 2, l], A[r + 3, l], A[r + 4, l], A[r + 5, l], A[r + 6, l],
     A[r + 7, l], A[r + 8, l]) = v


@numba.njit(inline="always")
def _put16(A, l, v):  # pragma: no cover - compiled
    (A[0, l], A[1, l], A[2, l], A[3, l], A[4, l], A[5, l], A[6, l], A[7, l], A[8, l], A[9, l],
     A[10, l], A[11, l], A[12, l], A[13, l], A[14, l], A[15, l]) = v


@numba.njit(inline="always")
def _load(lanes, lf, li, w0, h_us, n_steps, hf, C, I, Q, W, F, FC, DM, ST, K
          ):  # pragma: no cover - compiled
    """The block's lanes (indices ``lanes`` into lf, li) into its arrays: compiled._lane's
    constants and compiled._start's state."""
    for l in range(min(lanes.shape[0], BLOCK)):
        i = lanes[l]
        L = kc._lane(i, lf, li, w0, h_us, n_steps)
        _, Rd, Wd, dWd, gains, nav, ell, _, ts, table, hold, k_win = L
        for j in range(9):
            C[C_RD + j, l] = Rd[j]
        _put3(C, C_WD, l, Wd)
        _put3(C, C_DWD, l, dWd)
        for j in range(6):
            C[C_GAIN + j, l] = gains[j]
        kind, k0, k1, kappa, chim = nav
        C[C_KAPPA, l], C[C_CHI, l] = kappa, chim
        C[C_ELL, l], C[C_ELL + 1, l], C[C_ELL + 2, l], C[C_ELL + 3, l] = ell[:4]
        # a bias lane's errors are the same at every update (streams.nav_errors)
        phi, chi = streams.nav_errors(streams.NAV_BIAS, k0, k1, 0, kappa, chim)
        t2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]  # so3.rodrigues' t2
        _put3(C, C_BPHI, l, phi)
        _put3(C, C_BCHI, l, chi)
        C[C_BT2, l] = t2
        C[C_BAB, l], C[C_BAB + 1, l] = so3.rodrigues_coeffs(t2)
        I[I_LANE, l], I[I_KIND, l], I[I_K0, l], I[I_K1, l], I[I_TS, l] = i, kind, k0, k1, ts
        I[I_TABLE, l], I[I_HOLD, l], I[I_KWIN, l] = table, hold, k_win
        I[I_EXISTS, l] = ell[4]
        _put4(Q, 0, l, (lf[i, kc.F_Q], lf[i, kc.F_Q + 1], lf[i, kc.F_Q + 2],
                        lf[i, kc.F_Q + 3]))
        _put3(W, 0, l, (lf[i, kc.F_W], lf[i, kc.F_W + 1], lf[i, kc.F_W + 2]))
        _put4(F, 0, l, (hf, hf, hf, hf))
        _put4(FC, 0, l, (0.0, 0.0, 0.0, 0.0))
        _put3(DM, 0, l, (lf[i, kc.F_DM], lf[i, kc.F_DM + 1], lf[i, kc.F_DM + 2]))
        _put16(ST, l, trace.START)
        K[K_NEXT, l] = K[K_NEXTD, l] = K[K_JD, l] = K[K_NMEAS, l] = 0
        K[K_NREC, l], K[K_OUT, l] = n_steps + 1, kc.RUNNING


@numba.njit(inline="always")
def _statistics(k, nb, C, I, Q, W, ST, SC, NEED, K):  # pragma: no cover - compiled
    """Stage 1 at sample k: the accumulators ST after sample k (an ended lane's kept);
    returns the number of lanes still running."""
    nrun = 0
    for l in range(nb):  # vector
        R = quat.quat_to_mat(_get4(Q, 0, l))
        y, x, nW = trace.sample_errors(R, _get3(W, 0, l), _get9(C, C_RD, l),
                                       _get3(C, C_WD, l), I[I_HOLD, l] != 0)
        st = _get16(ST, l)
        ex = I[I_EXISTS, l] != 0
        in_win = k >= I[I_KWIN, l]
        need = trace.angle_needed(st, k, y, x, ex, in_win)
        new = trace.update_at(st, k, y, x, 0.0, nW, C[C_ELL, l], C[C_ELL + 1, l],
                              C[C_ELL + 2, l], C[C_ELL + 3, l], ex, in_win)
        run = K[K_OUT, l] == kc.RUNNING
        if run and not need:  # a masked store (see the module docstring's rules)
            _put16(ST, l, new)
        SC[0, l], SC[1, l], SC[2, l] = y, x, nW
        NEED[l] = 1 if (run and need) else 0
        nrun += 1 if run else 0
    for l in range(nb):  # scalar: the samples whose angle is needed, with its atan2
        if NEED[l] != 0:
            _put16(ST, l, trace.update(_get16(ST, l), k, SC[0, l], SC[1, l], SC[2, l],
                                       C[C_ELL, l], C[C_ELL + 1, l], C[C_ELL + 2, l],
                                       C[C_ELL + 3, l], I[I_EXISTS, l] != 0,
                                       k >= I[I_KWIN, l]))
    return nrun


@numba.njit(inline="always")
def lost_code(Q, W, l, spin2):  # pragma: no cover - compiled
    """sitl.loop.state_lost for lane l's attitude Q and rate W: NAN (not finite), DIVERGED
    (|Omega|^2 above spin2) or RUNNING."""
    R = quat.quat_to_mat(_get4(Q, 0, l))
    w0, w1, w2 = _get3(W, 0, l)
    sR = 0.0 + R[0] + R[1] + R[2] + R[3] + R[4] + R[5] + R[6] + R[7] + R[8]
    lost = kc.RUNNING
    if not (np.isfinite(sR) and np.isfinite(w0 + w1 + w2)):
        lost = kc.NAN
    elif w0 * w0 + w1 * w1 + w2 * w2 > spin2:
        lost = kc.DIVERGED
    return lost


@numba.njit(inline="always")
def _update(k, t, nb, C, I, Q, W, FC, K, DUE, NV, RB, spin2, J, Ji, robust, thrust, fmax,
            k_rp, k_yaw):  # pragma: no cover - compiled
    """Stage 2 at sample k (t us): the controller updates of the lanes due at t
    (compiled._sample's branch ``t >= next_t``)."""
    nd = 0
    for l in range(nb):  # vector: the state checks and the draws
        due = K[K_OUT, l] == kc.RUNNING and t >= K[K_NEXT, l]
        lost = lost_code(Q, W, l, spin2)
        b = streams.base_word(I[I_K0, l], I[I_K1, l], K[K_NMEAS, l])
        px, py, pz, ok1 = streams.in_ball3(b, 0, C[C_KAPPA, l])
        cx, cy, cz, ok2 = streams.in_ball3(b, streams.J_SECOND, C[C_CHI, l])
        NV[0, l], NV[1, l], NV[2, l], NV[3, l], NV[4, l], NV[5, l] = px, py, pz, cx, cy, cz
        DUE[l] = (1 + lost + (0 if ok1 else 4) + (0 if ok2 else 8)) if due else 0
        nd += 1 if due else 0
    if nd == 0:
        return
    for l in range(nb):  # scalar: lost lanes, the next update, redraws, sine and cosine
        d = DUE[l]
        if d == 0:
            continue
        lost = (d - 1) & 3
        if lost != kc.RUNNING:
            K[K_OUT, l], K[K_NREC, l] = lost, k + 1
            DUE[l] = 0
            continue
        ts = I[I_TS, l]
        K[K_NEXT, l] = (t // ts + 1) * ts  # fcu.math.sampling.ZeroOrderHold
        kind = I[I_KIND, l]
        if kind == streams.NAV_RANDOM:
            if d >= 4:  # a three-try draw rejected: streams.in_ball's further tries
                b = streams.base_word(I[I_K0, l], I[I_K1, l], K[K_NMEAS, l])
                if (d - 1) & 4:
                    _put3(NV, 0, l, streams.in_ball_rest(b, 0, C[C_KAPPA, l]))
                if (d - 1) & 8:
                    _put3(NV, 3, l, streams.in_ball_rest(b, streams.J_SECOND, C[C_CHI, l]))
            t2 = NV[0, l] * NV[0, l] + NV[1, l] * NV[1, l] + NV[2, l] * NV[2, l]
            NV[6, l] = t2
            NV[7, l], NV[8, l] = so3.rodrigues_coeffs(t2)
        elif kind == streams.NAV_BIAS:
            _put3(NV, 0, l, _get3(C, C_BPHI, l))
            _put3(NV, 3, l, _get3(C, C_BCHI, l))
            NV[6, l], NV[7, l], NV[8, l] = C[C_BT2, l], C[C_BAB, l], C[C_BAB + 1, l]
        if kind != streams.NAV_NONE:
            K[K_NMEAS, l] += 1
        DUE[l] = 1
    for l in range(nb):  # vector: the attitude and rate the law is given
        R = quat.quat_to_mat(_get4(Q, 0, l))
        w0, w1, w2 = _get3(W, 0, l)
        px, py, pz, cx, cy, cz = NV[0, l], NV[1, l], NV[2, l], NV[3, l], NV[4, l], NV[5, l]
        Rm = vec.mm(R, so3.rodrigues_of(px, py, pz, NV[6, l], NV[7, l], NV[8, l]))
        measured = I[I_KIND, l] != streams.NAV_NONE
        R0, R1, R2, R3, R4, R5, R6, R7, R8 = R
        if measured:  # sitl.navigation.Navigation.measure (4.2)-(4.5)
            R0, R1, R2, R3, R4, R5, R6, R7, R8 = Rm
            w0, w1, w2 = w0 + cx, w1 + cy, w2 + cz
        _put9(RB, 0, l, (R0, R1, R2, R3, R4, R5, R6, R7, R8))
        _put3(RB, 9, l, (w0, w1, w2))
    _law(k, nb, C, RB, FC, K, DUE, robust, J, Ji, thrust, fmax, k_rp, k_yaw)


@numba.njit(inline="always")
def _law(k, nb, C, RB, FC, K, DUE, robust, J, Ji, thrust, fmax, k_rp, k_yaw
         ):  # pragma: no cover - compiled
    """The law, the mixer and the actuator model of the lanes with DUE 1 at sample k, on the
    attitude and rate in RB (rows 0-8: R, 9-11: Omega); a refused request ends its lane."""
    for l in range(nb):  # vector: the law, the mixer, the actuator model
        kR, kW, c, dR, dE, a = (C[C_GAIN, l], C[C_GAIN + 1, l], C[C_GAIN + 2, l],
                                C[C_GAIN + 3, l], C[C_GAIN + 4, l], C[C_GAIN + 5, l])
        res = fk.control(_get9(RB, 0, l), _get3(RB, 9, l), _get9(C, C_RD, l),
                         _get3(C, C_WD, l), _get3(C, C_DWD, l), robust, J, Ji, kR, kW, c, dR,
                         dE, a, thrust, fmax, k_rp, k_yaw)
        f0, f1, f2, f3 = sp.forces_of_controls(res[6], fmax)
        on = DUE[l] == 1
        ok = res[7]
        # conditional stores, not x = (y if c else x): LLVM vectorises these as masked
        # stores; the read-modify-write form left the loop scalar (3x slower)
        if on and ok:
            FC[0, l], FC[1, l], FC[2, l], FC[3, l] = f0, f1, f2, f3
        if on and not ok:
            DUE[l] = 2
    for l in range(nb):  # scalar: a request the mixer refuses halts the lane with NAN
        if DUE[l] == 2:
            K[K_OUT, l], K[K_NREC, l] = kc.NAN, k + 1


@numba.njit(inline="always")
def _disturb(t, nb, I, DM, K, dtab, period_us):  # pragma: no cover - compiled
    """Stage 3's disturbance: a table lane's next draw at its period
    (sitl.disturbance.Disturbance.at, kind random)."""
    for l in range(nb):
        if I[I_TABLE, l] != 0 and K[K_OUT, l] == kc.RUNNING and t >= K[K_NEXTD, l]:
            i, jd = I[I_LANE, l], K[K_JD, l]
            _put3(DM, 0, l, (dtab[i, jd, 0], dtab[i, jd, 1], dtab[i, jd, 2]))
            K[K_JD, l] = jd + 1
            K[K_NEXTD, l] = (t // period_us + 1) * period_us


@numba.njit(inline="always")
def _step(nb, P, Q, W, F, FC, DM):  # pragma: no cover - compiled
    """Stage 3: one RK4 step of every lane (attitude only: p, v stay zero)."""
    z = (0.0, 0.0, 0.0)
    for l in range(nb):  # vector
        q, w, _, _, f = sp.rk4_step(P, _get4(Q, 0, l), _get3(W, 0, l), z, z, _get4(F, 0, l),
                                    _get4(FC, 0, l), _get3(DM, 0, l))
        _put4(Q, 0, l, q)
        _put3(W, 0, l, w)
        _put4(F, 0, l, f)


@numba.njit(inline="always")
def block_arrays():  # pragma: no cover - compiled
    """A block's state: every float row in one array (S), every integer row in another (KI),
    BLOCK columns each; their named parts are ``block_views``. The rows' offsets from one
    base are constants and nb <= BLOCK, so LLVM proves that the stages' rows never overlap
    instead of checking it at run time before every loop (about 1,000 comparisons a loop
    with the rows as separate arrays)."""
    return np.zeros((NC + 58, BLOCK)), np.zeros((NIB + NK + 2, BLOCK), dtype=np.int64)


@numba.njit(inline="always")
def block_views(S, KI):  # pragma: no cover - compiled
    """block_arrays' named parts, views of the rows of S (C, Q, W, F, FC, DM, ST, SC, NV,
    RB) and of KI (I, K, NEED, DUE)."""
    return (S[0:NC], S[NC:NC + 4], S[NC + 4:NC + 7], S[NC + 7:NC + 11],
            S[NC + 11:NC + 15], S[NC + 15:NC + 18], S[NC + 18:NC + 34], S[NC + 34:NC + 37],
            S[NC + 37:NC + 46], S[NC + 46:NC + 58], KI[0:NIB], KI[NIB:NIB + NK],
            KI[NIB + NK], KI[NIB + NK + 1])


@numba.njit(cache=True, error_model="numpy")
def fly_block(lanes, args, out_f, out_i):  # pragma: no cover - compiled
    """The lanes ``lanes`` (indices into lf / li, at most BLOCK of them, navigation lanes)
    flown together sample by sample; ``args``: the first N_ARGS of sitl.campaign.batch's
    kernel arguments, as one tuple; their outputs into out_f, out_i as compiled.fly_serial
    writes them."""
    (lf, li, dtab, P, J, Ji, robust, thrust, fmax, k_rp, k_yaw, hf, spin2, h_us, n_steps,
     period_us, w0) = args
    if lanes.shape[0] > BLOCK:
        raise ValueError("fly_block flies at most BLOCK lanes")
    nb = min(lanes.shape[0], BLOCK)
    S0, KI0 = block_arrays()
    # borrowed (sitl.kernels.borrow): no atomic reference counts in the stages
    C, Q, W, F, FC, DM, ST, SC, NV, RB, I, K, NEED, DUE = block_views(borrow(S0), borrow(KI0))
    lanes, lf, li, dtab = borrow(lanes), borrow(lf), borrow(li), borrow(dtab)
    out_f, out_i = borrow(out_f), borrow(out_i)
    _load(lanes, lf, li, w0, h_us, n_steps, hf, C, I, Q, W, F, FC, DM, ST, K)
    tabled = False
    for l in range(nb):
        tabled = tabled or I[I_TABLE, l] != 0
    for k in range(n_steps + 1):
        nrun = _statistics(k, nb, C, I, Q, W, ST, SC, NEED, K)
        if nrun == 0 or k == n_steps:
            break
        t = k * h_us
        _update(k, t, nb, C, I, Q, W, FC, K, DUE, NV, RB, spin2, J, Ji, robust, thrust, fmax,
                k_rp, k_yaw)
        if tabled:
            _disturb(t, nb, I, DM, K, dtab, period_us)
        _step(nb, P, Q, W, F, FC, DM)
    for l in range(nb):
        kc.finish_lane(I[I_LANE, l], _get4(Q, 0, l), _get3(W, 0, l), _get16(ST, l),
                       K[K_NREC, l], K[K_OUT, l], 0, spin2, out_f, out_i)
    keep(S0)  # the owners live until here (sitl.kernels.borrow)
    keep(KI0)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def fly_blocks(lanes, block, args, out_f, out_i):  # pragma: no cover - compiled
    """The lanes ``lanes`` in blocks of ``block`` (at most BLOCK), spread over the cores
    (prange); ``args`` as fly_block's (unpacked here and packed again in the loop: numba's
    parallel loop body takes no tuple that holds arrays)."""
    block = max(1, min(block, BLOCK))
    n = lanes.shape[0]
    (lf, li, dtab, P, J, Ji, robust, thrust, fmax, k_rp, k_yaw, hf, spin2, h_us, n_steps,
     period_us, w0) = args
    for m in prange((n + block - 1) // block):
        fly_block(lanes[m * block:min(n, (m + 1) * block)],
                  (lf, li, dtab, P, J, Ji, robust, thrust, fmax, k_rp, k_yaw, hf, spin2, h_us,
                   n_steps, period_us, w0), out_f, out_i)


@numba.njit(cache=True, error_model="numpy")
def fly_blocks_serial(lanes, block, args, out_f, out_i):  # pragma: no cover - compiled
    """fly_blocks on this thread, one block after the other."""
    block = max(1, min(block, BLOCK))
    n = lanes.shape[0]
    for m in range((n + block - 1) // block):
        fly_block(lanes[m * block:min(n, (m + 1) * block)], args, out_f, out_i)


def block_size(n: int, threads: int) -> int:
    """Lanes per block for n lanes on ``threads`` threads: BLOCK, or fewer so every thread
    gets a block (a multiple of 4, the AVX2 width; AVX-512 takes 8 lanes, then 4)."""
    per = -(-n // max(1, threads))
    return max(4, min(BLOCK, -(-per // 4) * 4))
