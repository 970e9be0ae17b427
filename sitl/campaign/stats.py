"""What the campaign table keeps of a run: sufficient statistics of its error history.

Both runners feed the same code: the reference runner (sitl.runner.run) hands over its whole
error history at once (``stats_of_result``), the batched runner (sitl.campaign.batch) hands
over chunks of many runs as it integrates them. The statistics are order-free reductions
(max, count, last index), so the chunking cannot change them, and the table's result columns
are the same numbers whichever runner, backend or batch produced them.

Per run, on the plant grid (sitl.metrics: the error angle theta with |eR| = sin(theta) (3.11),
|eW| (3.12), and the design ellipse z^T W z = r of (4.37), z = (|eR|, |eW| rad/s)):

- ``outcome``: sitl.metrics' rule (CONVERGED / BOUNDED / DIVERGED / NAN) on the final window
  (the last ``settle_fraction`` of the run), recomputed from the statistics;
- ``final_*``, ``max_*``: the last and the largest error angle (deg) and rate error (deg/s);
- ``inside_fraction``: the fraction of plant samples inside the ellipse;
- ``window_max_eR_deg``, ``window_max_eW_dps``: the largest errors in the final window (the
  error the run settled to), and ``window_level`` = sqrt(max z^T W z / r) over that window:
  the error reached as a fraction of the ellipse (<= 1 inside it, 0.5 halfway);
- ``settle_time_s``: the time from which the run stays in the settle region (empty if never);
- ``sim_s``: simulated time (shorter than the duration when the run stopped).

Window columns are empty for a run the runner stopped (spin limit or a non-finite number).

Runs flown on the fcu's estimator (nav ``estimator``, sitl.estimation) also give the
estimation error, over every estimator update after the release (``estimation_columns``):
the attitude error est_att_* (angle between the true and the estimated attitude, deg) and the
rate error est_rate_* (|true rate - bias-corrected gyro|, deg/s), each as its p50, p95, p99
(numpy.percentile, linear interpolation) and max, and est_samples, the updates they are over.
They are the error the law flew on, so the measured kappa (4.4) and chi (4.5) of the flight;
empty for every other navigation kind.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from sitl.kernels import quantiles
from sitl.metrics import LOST_ANGLE_DEG, SETTLE_BOX_DEG, Ellipse, Outcome
from sitl.runner import RunResult

#: Column order of the result part of the table.
RESULT_COLUMNS: tuple[str, ...] = (
    "outcome", "converged", "final_eR_deg", "final_eW_dps", "max_eR_deg", "max_eW_dps",
    "inside_fraction", "window_max_eR_deg", "window_max_eW_dps", "window_level",
    "settle_time_s", "sim_s")
#: Percentiles of the estimation error kept per run (with the max), as column suffixes (the
#: kernels take the same ones, sitl.kernels.quantiles).
EST_PERCENTILES: tuple[int, ...] = quantiles.EST_PERCENTILES
EST_STATS: tuple[str, ...] = (*(f"p{p}" for p in EST_PERCENTILES), "max")
#: The estimation-error columns (appended after every other column of the table).
ESTIMATION_COLUMNS: tuple[str, ...] = (
    "est_samples", *(f"est_att_{s}_deg" for s in EST_STATS),
    *(f"est_rate_{s}_dps" for s in EST_STATS))


class TraceStats:
    """Running statistics of N runs' error histories on one plant grid (step h_us, full
    length n_full samples when not stopped)."""

    def __init__(self, ellipses: Sequence[Ellipse], h_us: int, n_full: int,
                 settle_fraction: float) -> None:
        n = len(ellipses)
        self.n = n
        self.h_us = h_us
        self.exists = np.array([e.exists for e in ellipses], dtype=bool)
        self.W11 = np.array([e.W11 for e in ellipses], dtype=float)[:, None]
        self.W12 = np.array([e.W12 for e in ellipses], dtype=float)[:, None]
        self.W22 = np.array([e.W22 for e in ellipses], dtype=float)[:, None]
        self.r = np.array([e.r for e in ellipses], dtype=float)[:, None]
        # The final window of a full-length run, as sitl.metrics.classify takes it.
        t_end = float(np.int64(n_full - 1) * h_us / 1e6)
        self.w0 = t_end * (1.0 - settle_fraction)
        self.n_full = n_full
        self.first_eR = np.full(n, np.nan)
        self.last_eR = np.full(n, np.nan)
        self.last_eW = np.full(n, np.nan)
        self.max_eR = np.full(n, -np.inf)
        self.max_eW = np.full(n, -np.inf)
        self.inside = np.zeros(n, dtype=np.int64)
        self.last_out = np.full(n, -1, dtype=np.int64)
        self.win_all_in = np.ones(n, dtype=bool)
        self.win_max_eR = np.full(n, -np.inf)
        self.win_max_eW = np.full(n, -np.inf)
        self.win_max_q = np.full(n, -np.inf)

    def update(self, k0: int, eR_deg: np.ndarray, eW_dps: np.ndarray, eR_norm: np.ndarray,
               eW_norm: np.ndarray, n_rec: np.ndarray) -> None:
        """Take samples k0 ... k0 + C - 1 of every run ((N, C) arrays); run i has n_rec[i]
        samples in all, later columns are ignored."""
        C = eR_deg.shape[1]
        cols = k0 + np.arange(C, dtype=np.int64)
        valid = cols[None, :] < n_rec[:, None]
        x, y = eR_norm, eW_norm
        # z^T W z, written as sitl.metrics.Ellipse.inside writes it (same rounding).
        q = self.W11 * x * x + 2.0 * self.W12 * x * y + self.W22 * y * y
        inside = (q <= self.r) & self.exists[:, None]
        box = (eR_deg <= SETTLE_BOX_DEG) & (eW_dps <= SETTLE_BOX_DEG)
        in_region = np.where(self.exists[:, None], inside, box)
        if k0 == 0:
            self.first_eR = eR_deg[:, 0].copy()
        ninf = -np.inf
        self.max_eR = np.maximum(self.max_eR, np.where(valid, eR_deg, ninf).max(axis=1))
        self.max_eW = np.maximum(self.max_eW, np.where(valid, eW_dps, ninf).max(axis=1))
        self.inside += np.count_nonzero(inside & valid, axis=1)
        out_cols = np.where(valid & ~in_region, cols[None, :], -1).max(axis=1)
        self.last_out = np.maximum(self.last_out, out_cols)
        has = n_rec > k0
        j = np.clip(n_rec - 1 - k0, 0, C - 1)
        rows = np.flatnonzero(has)
        self.last_eR[rows] = eR_deg[rows, j[rows]]
        self.last_eW[rows] = eW_dps[rows, j[rows]]
        t_s = (cols * self.h_us) / 1e6
        win = (t_s >= self.w0)[None, :] & valid
        self.win_all_in &= ~np.any(win & ~in_region, axis=1)
        self.win_max_eR = np.maximum(self.win_max_eR, np.where(win, eR_deg, ninf).max(axis=1))
        self.win_max_eW = np.maximum(self.win_max_eW, np.where(win, eW_dps, ninf).max(axis=1))
        self.win_max_q = np.maximum(self.win_max_q, np.where(win, q, ninf).max(axis=1))

    def rows(self, n_rec: np.ndarray, stopped: Sequence[Outcome | None]) -> list[dict[str, Any]]:
        """The result columns of every run (see the module docstring)."""
        out = []
        for i in range(self.n):
            n = int(n_rec[i])
            st = stopped[i]
            if st is not None:
                outcome = st
            elif self.win_all_in[i]:
                outcome = Outcome.CONVERGED
            elif self.win_max_eR[i] >= max(float(self.first_eR[i]), LOST_ANGLE_DEG):
                outcome = Outcome.DIVERGED  # the attitude was lost (sitl.metrics)
            else:
                outcome = Outcome.BOUNDED
            lo = int(self.last_out[i])
            settle = 0.0 if lo < 0 else (lo + 1) * self.h_us / 1e6 if lo + 1 < n else None
            full = st is None
            level = (math.sqrt(max(float(self.win_max_q[i]), 0.0) / float(self.r[i, 0]))
                     if full and self.exists[i] else None)
            out.append({
                "outcome": outcome.value, "converged": outcome is Outcome.CONVERGED,
                "final_eR_deg": _f(self.last_eR[i]), "final_eW_dps": _f(self.last_eW[i]),
                "max_eR_deg": _f(self.max_eR[i]), "max_eW_dps": _f(self.max_eW[i]),
                "inside_fraction": int(self.inside[i]) / n,
                "window_max_eR_deg": _f(self.win_max_eR[i]) if full else None,
                "window_max_eW_dps": _f(self.win_max_eW[i]) if full else None,
                "window_level": _f(level) if level is not None else None,
                "settle_time_s": settle,
                "sim_s": (n - 1) * self.h_us / 1e6,
            })
        return out


def _f(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def stats_of_result(res: RunResult) -> dict[str, Any]:
    """The result columns of one reference run (sitl.runner.run), from its arrays."""
    a = res.arrays
    spec = res.spec
    n = len(a["t_us"])
    st = TraceStats([res.ellipse], spec.plant_step_us, spec.duration_us // spec.plant_step_us
                    + 1, spec.settle_fraction)
    # The norms sitl.metrics.true_errors took of the same vectors (same rounding).
    st.update(0, a["eR_deg"][None, :], a["eW_dps"][None, :],
              np.linalg.norm(a["eR"], axis=1)[None, :],
              np.linalg.norm(a["eW"], axis=1)[None, :], np.array([n]))
    stopped = res.outcome if res.summary.get("stop_reason") else None
    return st.rows(np.array([n]), [stopped])[0] | estimation_columns(res)


def error_stats(x: np.ndarray) -> dict[str, float | None]:
    """p50, p95, p99 (numpy.percentile, linear) and max of error samples (None if none)."""
    x = np.asarray(x, dtype=float)
    if len(x) == 0:
        return dict.fromkeys(EST_STATS)
    out: dict[str, float | None] = {
        f"p{p}": float(v) for p, v in zip(EST_PERCENTILES, np.percentile(x, EST_PERCENTILES),
                                          strict=True)}
    out["max"] = float(np.max(x))
    return out


def estimation_columns_of(att: dict[str, float | None], rate: dict[str, float | None],
                          n: int) -> dict[str, Any]:
    """The estimation-error columns from the ``error_stats`` of n attitude errors (deg) and
    n rate errors (deg/s)."""
    out: dict[str, Any] = {"est_samples": int(n)}
    out.update({f"est_att_{k}_deg": _f(v) if v is not None else None for k, v in att.items()})
    out.update({f"est_rate_{k}_dps": _f(v) if v is not None else None for k, v in rate.items()})
    return out


def estimation_columns(res: RunResult) -> dict[str, Any]:
    """The estimation-error columns of a run (module docstring): from the est_* arrays of a
    nav 'estimator' run (sitl.runner.EstimatorSide), all None for any other run."""
    a = res.arrays
    if "est_att_err_deg" not in a:
        return dict.fromkeys(ESTIMATION_COLUMNS)
    return estimation_columns_of(error_stats(a["est_att_err_deg"]),
                                 error_stats(a["est_rate_err_dps"]), len(a["est_att_err_deg"]))
