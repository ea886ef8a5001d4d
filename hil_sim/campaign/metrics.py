"""One episode's figures, from its time series, the same whichever simulator ran it.

Per DOF (x, y, z, roll, pitch, yaw; m, rad): the RMS and the largest |error| of the truth
against the reference the service followed, and the standing offset (the mean signed error
over the last quarter of the evaluated time), over the armed time after the scenario's
settle time; whether the DOF was controlled. Per episode: the peak thruster force (N), the
thrust's total variation per second (Σ over thrusters of Σ|Δf|, N/s), the share of time a
thruster command sat at a limit, and the adaptive states' extremes; the time at hold and
the largest per-thruster standard deviation of the commanded force there (N; the
robust-control bound, docs/robustness.md), by the HIL summary's rules
(:func:`hil_sim.demo_metrics.hold_mask_of`, :func:`hil_sim.demo_metrics.hold_std`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from controller.dof import DOF_NAMES
from hil_sim.demo_metrics import hold_std

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: An episode whose |error| exceeds this (m for x, y, z; rad for the angles) diverged.
DIVERGED_M = 10.0
DIVERGED_RAD = 1.5
#: A command within this share of a limit counts as at the limit.
AT_LIMIT_SHARE = 0.99
#: A DOF counts as controlled when it was closed-loop this share of the evaluated time.
CONTROLLED_SHARE = 0.5

#: The metric columns of the episode table, in order.
METRIC_COLUMNS: tuple[str, ...] = (
    *(f"rms_{d}" for d in DOF_NAMES),
    *(f"max_{d}" for d in DOF_NAMES),
    *(f"offset_{d}" for d in DOF_NAMES),
    *(f"controlled_{d}" for d in DOF_NAMES),
    "thrust_peak_N", "thrust_tv_N_per_s", "thrust_at_limit_share",
    "g_hat_min", "g_hat_max", "sigma_min", "sigma_max", "f_hat_abs_max",
    "evaluated_s", "hold_s", "hold_force_std_N",
)  # fmt: skip


def wrap(a: FloatArray) -> FloatArray:
    return np.remainder(a + math.pi, 2.0 * math.pi) - math.pi


def episode_metrics(
    t: FloatArray,
    error: FloatArray,
    closed: BoolArray,
    forces: FloatArray,
    force_min: FloatArray,
    force_max: FloatArray,
    adaptive: dict[str, FloatArray] | None = None,
) -> tuple[dict[str, float], str]:
    """The figures of one episode, and its status (``ok`` or ``diverged``).

    Args:
        t: (n,) times of the evaluated samples (s), the armed time after settling.
        error: (n, 6) truth − reference (m, rad; angles wrapped here).
        closed: (n, 6) whether each DOF was closed-loop.
        forces: (m, k) thruster force commands over the armed time (N).
        force_min, force_max: (k,) the thrusters' limits (N).
        adaptive: ``g_hat``, ``sigma``, ``f_hat`` series (any shape), when the law has them.
    """
    out: dict[str, float] = {}
    err = np.array(error, dtype=float, copy=True)
    if err.size:
        err[:, 3:] = wrap(err[:, 3:])
    n = err.shape[0]
    tail = slice(n - max(1, n // 4), n) if n else slice(0, 0)
    status = "ok"
    for i, name in enumerate(DOF_NAMES):
        e = err[:, i] if n else np.zeros(0)
        out[f"rms_{name}"] = float(np.sqrt(np.mean(e * e))) if n else math.nan
        out[f"max_{name}"] = float(np.max(np.abs(e))) if n else math.nan
        out[f"offset_{name}"] = float(np.mean(e[tail])) if n else math.nan
        out[f"controlled_{name}"] = float(
            n > 0 and float(np.mean(closed[:, i])) >= CONTROLLED_SHARE
        )
        limit = DIVERGED_M if i < 3 else DIVERGED_RAD
        if n and (not np.isfinite(e).all() or out[f"max_{name}"] > limit):
            status = "diverged"
    f = np.asarray(forces, dtype=float)
    if f.size:
        out["thrust_peak_N"] = float(np.max(np.abs(f)))
        dur = max(float(t[-1] - t[0]), 1e-9) if t.size > 1 else 1.0
        out["thrust_tv_N_per_s"] = float(np.abs(np.diff(f, axis=0)).sum() / dur)
        at = (f >= AT_LIMIT_SHARE * force_max) | (f <= AT_LIMIT_SHARE * force_min)
        out["thrust_at_limit_share"] = float(np.mean(at.any(axis=1)))
        if not np.isfinite(f).all():
            status = "diverged"
    else:
        out["thrust_peak_N"] = out["thrust_tv_N_per_s"] = out["thrust_at_limit_share"] = 0.0
    ad = adaptive or {}
    for key, lo, hi in (("g_hat", "g_hat_min", "g_hat_max"), ("sigma", "sigma_min", "sigma_max")):
        v = np.asarray(ad.get(key, np.zeros(0)), dtype=float)
        out[lo] = float(np.min(v)) if v.size else math.nan
        out[hi] = float(np.max(v)) if v.size else math.nan
    fh = np.asarray(ad.get("f_hat", np.zeros(0)), dtype=float)
    out["f_hat_abs_max"] = float(np.max(np.abs(fh))) if fh.size else math.nan
    out["evaluated_s"] = float(t[-1] - t[0]) if t.size > 1 else 0.0
    return out, status


def hold_metrics(t: FloatArray, forces: FloatArray, hold: BoolArray) -> dict[str, float]:
    """``hold_s`` (s) and ``hold_force_std_N`` (the largest per-thruster pooled standard
    deviation of the commanded forces over the ``hold`` cycles; NaN when none) of an
    episode's per-cycle times ``t`` (s) and forces (n, k) (N)."""
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    std = hold_std(np.asarray(forces, dtype=float), hold)
    return {"hold_s": round(float(hold.sum()) * dt, 3),
            "hold_force_std_N": float(std.max()) if std.size else math.nan}  # fmt: skip


def empty_metrics() -> dict[str, float]:
    """The figures of an episode that ran nothing (an error): all NaN."""
    return dict.fromkeys(METRIC_COLUMNS, math.nan)


def summary_row(metrics: dict[str, Any]) -> dict[str, Any]:
    """Only the metric columns, in order (missing ones NaN)."""
    return {k: metrics.get(k, math.nan) for k in METRIC_COLUMNS}
