"""The numbers of a HIL run: tracking error per DOF (truth against the reference the
service followed), peak thruster force and speed, loop lateness, failsafe events."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controller.dof import DOF_NAMES
from controller.supervision.failsafes import Failsafe, FailsafeEvent
from hil_sim.scenario import ScenarioConfig, plant_error_of

if TYPE_CHECKING:
    from hil_sim.demo import HilRun

#: A DOF counts as controlled when it was closed-loop this share of the armed time.
CONTROLLED_SHARE = 0.5


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.remainder(a + math.pi, 2.0 * math.pi) - math.pi


def tracking_errors(run: HilRun) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, error (n, 6) = truth − η_d at the service's cycles, closed mask (n, 6)),
    over the armed time after the scenario's settle time. The per-DOF statistics of
    :func:`summarise` count a DOF's error only while it is in closed loop (a failsafe that
    makes the vehicle neutral leaves it to the sea)."""
    st, tr = run.svc_trace, run.truth
    t = st.times
    if t.size == 0 or tr.n == 0:
        return np.zeros(0), np.zeros((0, 6)), np.zeros((0, 6), dtype=bool)
    truth = np.empty((t.size, 6))
    for i in range(6):
        truth[:, i] = np.interp(t, tr.times, tr.view("eta")[:, i])
    err = truth - st.view("eta_d")
    err[:, 3:] = _wrap(err[:, 3:])
    armed = st.view("armed")[:, 0] > 0.5
    start = run.armed_at + run.sc.expect.settle_s
    sel = armed & (t >= start) if math.isfinite(start) else np.zeros(t.size, dtype=bool)
    return t[sel], err[sel], st.view("closed")[sel] > 0.5


def _first_at_or_after(t: np.ndarray, ok: np.ndarray, t0: float) -> float:
    """The first time ≥ ``t0`` at which ``ok`` holds, or NaN."""
    sel = (t >= t0) & ok
    return float(t[sel][0]) if sel.any() else math.nan


def supervision_figures(run: HilRun) -> dict[str, Any]:
    """issue #12's figures: when every driver was ARMED after the service armed, and how
    long after each fault's end every DOF was valid and every driver ARMED again (s)."""
    tr, st = run.truth, run.svc_trace
    n = len(run.sim.drivers.nodes)
    all_armed = tr.view("drv_armed")[:, 0] >= n
    out: dict[str, Any] = {"drivers_all_armed_after_arm_s": math.nan, "recovery": []}
    if math.isfinite(run.armed_at) and tr.n:
        t = _first_at_or_after(tr.times, all_armed, run.armed_at)
        out["drivers_all_armed_after_arm_s"] = round(t - run.armed_at, 4)
    if st.n == 0 or tr.n == 0:
        return out
    valid = st.view("valid").min(axis=1) > 0.5
    armed_at_svc = np.interp(st.times, tr.times, all_armed.astype(float)) > 0.5
    for f in run.sc.faults:
        if f.end_s >= run.duration:
            continue
        t = _first_at_or_after(st.times, valid & armed_at_svc, f.end_s)
        out["recovery"].append({"fault": f.kind.value, "end_s": f.end_s,
                                "recovered_after_s": round(t - f.end_s, 4)})  # fmt: skip
    return out


#: Hold: the reference has been still (η̇_d = 0, η̈_d = 0 in every DOF) for this long (s).
HOLD_AFTER_STILL_S = 5.0
#: ... and no scripted fault started within this long before (s) or is under way.
HOLD_AFTER_FAULT_S = 10.0
#: ... for at least this long in one stretch (s): a few cycles of stillness at the end of a
#: manoeuvre are no hold (their std about their own mean would read as 0 N).
HOLD_MIN_SEGMENT_S = 2.0
#: A commanded force this close to a limit (N) counts as at the limit.
AT_LIMIT_TOL_N = 1e-6
#: Before a step of the sea, f̂ and the truth are averaged over this long (s).
STEP_BASELINE_S = 10.0
#: |Δ truth| below this (m/s², rad/s²) is too small a step to judge f̂ on.
STEP_MIN_ACCEL = 0.005


def _interp_truth(run: HilRun, key: str, t: np.ndarray) -> np.ndarray:
    tr = run.truth
    v = tr.view(key)
    out = np.empty((t.size, v.shape[1]))
    for i in range(v.shape[1]):
        out[:, i] = np.interp(t, tr.times, v[:, i])
    return out


def _fault_windows(sc: ScenarioConfig) -> list[tuple[float, float]]:
    """(start, end) of the faults that are not steps of the sea (those have no end)."""
    from hil_sim.scenario import FaultKind

    sea = (FaultKind.CURRENT_STEP, FaultKind.BUOYANCY_CHANGE)
    return [(f.start_s, f.end_s) for f in sc.faults if f.kind not in sea]


def sea_steps(sc: ScenarioConfig) -> list[float]:
    """Times (s) at which the sea steps: current_step and buoyancy_change faults, the
    [current] step."""
    from hil_sim.scenario import FaultKind

    steps = [f.start_s for f in sc.faults
             if f.kind in (FaultKind.CURRENT_STEP, FaultKind.BUOYANCY_CHANGE)]  # fmt: skip
    if math.isfinite(sc.current.step_time_s):
        steps.append(sc.current.step_time_s)
    return sorted(steps)


def hold_mask(run: HilRun) -> np.ndarray:
    """Service cycles at hold (:func:`hold_mask_of`) of a finished HIL run."""
    st = run.svc_trace
    t = st.times
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    moving = (np.abs(st.view("eta_d_dot")) > 1e-9).any(axis=1) | (
        np.abs(st.view("eta_d_ddot")) > 1e-9
    ).any(axis=1)
    moving |= st.view("armed")[:, 0] < 0.5
    return hold_mask_of(t, moving, run.sc)


def hold_mask_of(t: np.ndarray, moving: np.ndarray, sc: ScenarioConfig) -> np.ndarray:
    """Service cycles at hold: armed, the reference still in every DOF for
    :data:`HOLD_AFTER_STILL_S`, no fault under way or ended within
    :data:`HOLD_AFTER_FAULT_S`, no step of the sea within :data:`HOLD_AFTER_FAULT_S`, in
    stretches of at least :data:`HOLD_MIN_SEGMENT_S`. ``moving`` (per cycle at times ``t``,
    s): the reference moved or accelerated in some DOF, or the vehicle was not armed."""
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    last_move = np.where(moving, t, -np.inf)
    np.maximum.accumulate(last_move, out=last_move)
    hold = t - last_move >= HOLD_AFTER_STILL_S
    for start, end in _fault_windows(sc):
        hold &= ~((t >= start) & (t < end + HOLD_AFTER_FAULT_S))
    for step in sea_steps(sc):
        hold &= ~((t >= step) & (t < step + HOLD_AFTER_FAULT_S))
    edges = np.flatnonzero(np.diff(np.concatenate(([0], hold.astype(np.int8), [0]))))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if t[b - 1] - t[a] < HOLD_MIN_SEGMENT_S:
            hold[a:b] = False
    return hold


def hold_std(f: np.ndarray, hold: np.ndarray) -> np.ndarray:
    """Per thruster, the standard deviation (N) of the commanded forces ``f`` (n, k) over
    the ``hold`` cycles about each hold segment's own mean, pooled: a step of the sea moves
    the mean between segments, which is no noise. Empty when nothing is at hold."""
    fh = f[hold]
    if not fh.size:
        return np.zeros(0)
    dev = np.zeros_like(fh)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], hold.astype(np.int8), [0]))))
    k = 0
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        seg = f[a:b]
        dev[k : k + seg.shape[0]] = seg - seg.mean(axis=0)
        k += seg.shape[0]
    out: np.ndarray = np.sqrt(np.mean(dev**2, axis=0))
    return out


def command_metrics(run: HilRun) -> dict[str, Any]:
    """Per-thruster commanded force at hold (std, mean) and the time at a force limit."""
    st = run.svc_trace
    f = st.view("force")
    hold = hold_mask(run)
    armed = st.view("armed")[:, 0] > 0.5
    th = run.system.vehicle.thrusters
    lo = np.array([x.force_min_N for x in th])
    hi = np.array([x.force_max_N for x in th])
    near = (f <= lo + AT_LIMIT_TOL_N) | (f >= hi - AT_LIMIT_TOL_N)
    at_limit: np.ndarray = np.asarray(near.any(axis=1))
    dt = 1.0 / run.service.rate_hz
    fh = f[hold]
    edges = np.flatnonzero(np.diff(np.concatenate(([0], hold.astype(np.int8), [0]))))
    return {
        "hold_s": round(float(hold.sum()) * dt, 3),
        "hold_segments": int(edges.size // 2),
        "hold_command_std_N": [float(x) for x in hold_std(f, hold)],
        "hold_command_mean_N": [float(x) for x in fh.mean(axis=0)] if fh.size else [],
        "hold_command_max_abs_N": [float(x) for x in np.abs(fh).max(axis=0)] if fh.size else [],
        "hold_at_limit_share": float(at_limit[hold].mean()) if hold.any() else 0.0,
        "time_at_thruster_limit_s": round(float(at_limit[armed].sum()) * dt, 3),
        "time_at_thruster_limit_share": float(at_limit[armed].mean()) if armed.any() else 0.0,
    }


def estimator_errors(run: HilRun) -> dict[str, Any]:
    """RMS of the estimate against the truth, per DOF (η and η̇), over the armed time after
    the settle time, at the service's cycles."""
    st = run.svc_trace
    t = st.times
    if t.size == 0 or run.truth.n == 0:
        return {}
    armed = st.view("armed")[:, 0] > 0.5
    start = run.armed_at + run.sc.expect.settle_s
    sel = armed & (t >= start) & (st.view("valid") > 0.5).all(axis=1)
    if not sel.any():
        return {}
    eta = _interp_truth(run, "eta", t[sel])
    eta_dot = _interp_truth(run, "eta_dot", t[sel])
    e = st.view("eta")[sel] - eta
    e[:, 3:] = _wrap(e[:, 3:])
    ed = st.view("eta_dot")[sel] - eta_dot
    return {
        "eta_rms": {n: float(np.sqrt(np.mean(e[:, i] ** 2))) for i, n in enumerate(DOF_NAMES)},
        "eta_dot_rms": {
            n: float(np.sqrt(np.mean(ed[:, i] ** 2))) for i, n in enumerate(DOF_NAMES)
        },
    }


def step_metrics(run: HilRun) -> list[dict[str, Any]]:
    """For each step of the sea: the standing offset (mean truth − reference over
    [step + standing_after_s, + standing_window_s]) per DOF, and how much of the step f̂
    has learnt: Δf̂ / Δa, a the injected disturbance mapped into each DOF's acceleration
    (J M⁻¹ F with the true M), both as window means after minus before the step."""
    ex = run.sc.expect
    st = run.svc_trace
    t = st.times
    if t.size == 0 or run.truth.n == 0:
        return []
    err_t, err, _ = tracking_errors(run)
    truth_a = _interp_truth(run, "dist_accel", t)
    f_hat = st.view("f_hat")
    steps = sea_steps(run.sc)
    out = []
    for k, ts in enumerate(steps):
        nxt = steps[k + 1] if k + 1 < len(steps) else math.inf
        w0 = ts + ex.standing_after_s
        w1 = min(w0 + ex.standing_window_s, nxt, run.duration)
        prev = steps[k - 1] if k else -math.inf
        b0 = max(ts - STEP_BASELINE_S, prev, run.armed_at + ex.settle_s)
        win_e = (err_t >= w0) & (err_t < w1)
        after = (t >= w0) & (t < w1)
        before = (t >= b0) & (t < ts)
        rec: dict[str, Any] = {"t": ts, "window_s": [w0, w1]}
        if win_e.sum() < 10 or before.sum() < 10:
            rec["complete"] = False
            out.append(rec)
            continue
        rec["complete"] = True
        rec["standing_offset"] = {n: float(err[win_e, i].mean()) for i, n in enumerate(DOF_NAMES)}
        d_truth = truth_a[after].mean(axis=0) - truth_a[before].mean(axis=0)
        d_fhat = f_hat[after].mean(axis=0) - f_hat[before].mean(axis=0)
        rec["truth_accel_step"] = {n: float(d_truth[i]) for i, n in enumerate(DOF_NAMES)}
        rec["fhat_step"] = {n: float(d_fhat[i]) for i, n in enumerate(DOF_NAMES)}
        rec["fhat_explained"] = {
            n: (float(d_fhat[i] / d_truth[i]) if abs(d_truth[i]) >= STEP_MIN_ACCEL else None)
            for i, n in enumerate(DOF_NAMES)
        }
        out.append(rec)
    return out


def adaptive_metrics(run: HilRun) -> dict[str, Any]:
    a = run.adaptive
    ranges = {
        name: {"min": [float(x) for x in r[0]], "max": [float(x) for x in r[1]],
               "lower_bound": [float(x) for x in a.bounds[name][0]],
               "upper_bound": [float(x) for x in a.bounds[name][1]]}
        for name, r in a.ranges.items()
    }  # fmt: skip
    return {"inside_projections": a.inside(), "ranges": ranges}


def summarise(run: HilRun, wall_s: float) -> dict[str, Any]:
    _t, err, closed = tracking_errors(run)
    dof: dict[str, dict[str, Any]] = {}
    for i, name in enumerate(DOF_NAMES):
        controlled = bool(closed.size and closed[:, i].mean() >= CONTROLLED_SHARE)
        e = err[closed[:, i], i] if closed.size else err[:, i]
        dof[name] = {
            "controlled": controlled,
            "rms_error": float(np.sqrt(np.mean(e**2))) if e.size else math.nan,
            "max_abs_error": float(np.max(np.abs(e))) if e.size else math.nan,
        }
    thrust = run.truth.view("thrust")
    rotor = run.truth.view("rotor")
    stats = run.service.stats.snapshot()
    events = []
    for ev in run.events:
        if isinstance(ev, FailsafeEvent):
            events.append({"t": round(run._sim_time_of(ev.t), 3), "failsafe": ev.failsafe.value,
                           "active": ev.active, "text": ev.text})  # fmt: skip
    mode_events = [
        {"t": round(run._sim_time_of(ev.t), 3), "text": ev.text}
        for ev in run.events
        if not isinstance(ev, FailsafeEvent)
    ]
    bus_speeds = run.svc_trace.view("speed")
    return {
        "scenario": run.sc.name,
        "description": run.sc.description,
        "clock": "lockstep" if run.lockstep else "realtime",
        "duration_s": run.duration,
        "wall_s": round(wall_s, 3),
        "realtime_factor": round(run.duration / wall_s, 2) if wall_s > 0 else math.nan,
        "rate_hz": run.service.rate_hz,
        "controller": run.system.controller.kind.value,
        "plant_error": plant_error_of(run.hil, run.sc)[1],
        "armed_at_s": run.armed_at,
        "dof": dof,
        "peak_thruster_force_N": float(np.max(np.abs(thrust))) if thrust.size else 0.0,
        "peak_thruster_speed_rps": float(np.max(np.abs(rotor))) if rotor.size else 0.0,
        "command_all_finite": bool(np.isfinite(bus_speeds).all()),
        "loop_lateness_us_p99": stats.lateness_us_p99,
        "loop_cycle_us_p99": stats.cycle_us_p99,
        "loop_missed_cycles": stats.missed_deadlines,
        "failsafe_events": events,
        "mode_events": mode_events,
        "board_frames": dict(run.sim.board.sent),
        "serial_decoder": run.serial.decoder.stats.as_dict(),
        "driver_commands_seen": run.sim.drivers.commands_seen,
        "run_record_rows": run.recorder.rows_written,
        "run_record_dropped": run.recorder.dropped_rows,
        "arm_refusals": list(run.arm_refusals),
        "board_clock": {"resyncs": run.service.board_input.clock.resyncs,
                        "dropped": run.service.board_input.clock.dropped},
        **supervision_figures(run),
        "commands": command_metrics(run),
        "estimator_error": estimator_errors(run),
        "steps": step_metrics(run),
        "adaptive": adaptive_metrics(run),
    }


def format_summary(s: dict[str, Any]) -> str:
    lines = [
        f"scenario {s['scenario']} ({s['clock']}, {s['duration_s']:.0f} s simulated in "
        f"{s['wall_s']:.1f} s, {s['controller']} at {s['rate_hz']:g} Hz)",
        "",
        f"{'DOF':<6} {'controlled':<10} {'RMS error':>12} {'max |error|':>12}",
    ]
    for name, d in s["dof"].items():
        unit = "m" if name in ("x", "y", "z") else "deg"
        k = 1.0 if unit == "m" else 180.0 / math.pi
        lines.append(f"{name:<6} {'yes' if d['controlled'] else 'no':<10} "
                     f"{d['rms_error'] * k:>10.3f} {unit:<1} {d['max_abs_error'] * k:>10.3f} "
                     f"{unit}")  # fmt: skip
    lines += [
        "",
        f"peak thruster force {s['peak_thruster_force_N']:.1f} N, "
        f"peak propeller speed {s['peak_thruster_speed_rps']:.1f} rev/s",
        f"loop lateness p99 {s['loop_lateness_us_p99']:.0f} µs, cycle p99 "
        f"{s['loop_cycle_us_p99']:.0f} µs, missed deadlines {s['loop_missed_cycles']}",
    ]
    c = s.get("commands")
    if c and c["hold_command_std_N"]:
        lines.append(f"at hold ({c['hold_s']:.0f} s): commanded force std per thruster "
                     + " ".join(f"{x:.2f}" for x in c["hold_command_std_N"])
                     + f" N; at a limit {100 * c['hold_at_limit_share']:.1f} % of hold, "
                     f"{c['time_at_thruster_limit_s']:.2f} s armed")  # fmt: skip
    est = s.get("estimator_error")
    if est:
        lines.append("estimate − truth RMS: " + ", ".join(
            f"{n}̇ {v * (1.0 if n in ('x', 'y', 'z') else 180.0 / math.pi):.4f}"
            for n, v in est["eta_dot_rms"].items()) + " (m/s, deg/s)")  # fmt: skip
    for st in s.get("steps", []):
        if not st.get("complete"):
            continue
        off = ", ".join(f"{n} {v * (100.0 if n in ('x', 'y', 'z') else 180.0 / math.pi):+.2f}"
                        for n, v in st["standing_offset"].items())  # fmt: skip
        ex = ", ".join(f"{n} {v:.2f}" for n, v in st["fhat_explained"].items() if v is not None)
        lines.append(f"step at {st['t']:.0f} s: standing offset (cm, deg) {off}; "
                     f"f̂ explains {ex or 'n/a'}")  # fmt: skip
    ad = s.get("adaptive")
    if ad and ad["ranges"]:
        lines.append(f"adaptive states inside their projections: {ad['inside_projections']}")
    fs = s["failsafe_events"]
    lines.append(f"failsafe events: {len(fs)}" + ("" if fs else " (none)"))
    for ev in fs:
        lines.append(f"  t = {ev['t']:7.2f} s  {ev['text']}")
    return "\n".join(lines)


def summarise_files(run_csv: Path, truth_csv: Path, scenario: ScenarioConfig,
                    wall_s: float) -> dict[str, Any]:  # fmt: skip
    """The summary of a two-process run from the service's run record and the simulator's
    truth file (both on the host's monotonic clock)."""
    rec = np.genfromtxt(run_csv, delimiter=",", names=True)
    tru = np.genfromtxt(truth_csv, delimiter=",", names=True)
    t = np.atleast_1d(rec["t"])
    armed = np.atleast_1d(rec["armed"]) > 0.5
    dof: dict[str, dict[str, Any]] = {}
    if armed.any() and tru.size:
        t_arm = float(t[armed][0])
        sel = armed & (t >= t_arm + scenario.expect.settle_s)
        for name in DOF_NAMES:
            truth = np.interp(t[sel], tru["t"], tru[name])
            e = truth - rec[f"eta_d_{name}"][sel]
            if name in ("roll", "pitch", "yaw"):
                e = _wrap(e)
            controlled = bool((rec[f"valid_{name}"][sel] > 0.5).mean() >= CONTROLLED_SHARE)
            dof[name] = {
                "controlled": controlled,
                "rms_error": float(np.sqrt(np.mean(e**2))) if e.size else math.nan,
                "max_abs_error": float(np.max(np.abs(e))) if e.size else math.nan,
            }
    thrust = np.column_stack([tru[f"thrust_T{i + 1}"] for i in range(8)]) if tru.size else None
    lat = np.atleast_1d(rec["lateness_us"])
    return {
        "scenario": scenario.name,
        "description": scenario.description,
        "clock": "realtime (two processes)",
        "duration_s": float(t[-1] - t[0]) if t.size else 0.0,
        "wall_s": round(wall_s, 3),
        "dof": dof,
        "peak_thruster_force_N": float(np.abs(thrust).max()) if thrust is not None else 0.0,
        "command_all_finite": bool(np.isfinite(np.column_stack(
            [rec[f"speed_T{i + 1}"] for i in range(8)])).all()),
        "loop_lateness_us_p99": float(np.percentile(lat, 99)) if lat.size else math.nan,
        **_loop_figures(run_csv.parent / "loop.json"),
        "failsafe_events": record_failsafe_events(t, np.atleast_1d(rec["failsafes"])),
        "armed": bool(armed.any()),
    }


def _loop_figures(path: Path) -> dict[str, Any]:
    """rov-controller's loop figures (``loop.json`` beside its record), as the in-process
    summary names them; absent (the service died first): said so, not zero."""
    try:
        f = json.loads(path.read_text())
    except (OSError, ValueError):
        return {"loop_missed_cycles": None, "loop_figures": f"not written ({path.name})"}
    return {"loop_missed_cycles": int(f["missed_deadlines"]),
            "loop_cycle_us_p99": float(f["cycle_us_p99"]), "loop_figures": f}  # fmt: skip


def record_failsafe_events(t: np.ndarray, bits: np.ndarray) -> list[dict[str, Any]]:
    """Raised / cleared failsafes from a run record's ``failsafes`` bit field (bit i: the
    i-th :class:`Failsafe`), at the record's times (s from its first row)."""
    b = np.nan_to_num(bits).astype(np.int64)
    events: list[dict[str, Any]] = []
    if b.size == 0:
        return events
    prev = np.concatenate(([0], b[:-1]))
    for k in np.flatnonzero(b != prev):
        for i, fs in enumerate(Failsafe):
            was, now = bool(prev[k] >> i & 1), bool(b[k] >> i & 1)
            if was != now:
                events.append({"t": round(float(t[k] - t[0]), 3), "failsafe": fs.value,
                               "active": now,
                               "text": f"FAILSAFE {fs.value}" if now else
                               f"failsafe {fs.value} cleared"})  # fmt: skip
    return events
