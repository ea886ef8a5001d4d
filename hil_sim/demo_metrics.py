"""The numbers of a HIL run: tracking error per DOF (truth against the reference the
service followed), peak thruster force and speed, loop lateness, failsafe events."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controller.dof import DOF_NAMES
from controller.supervision.failsafes import FailsafeEvent
from hil_sim.scenario import ScenarioConfig

if TYPE_CHECKING:
    from hil_sim.demo import HilRun

#: A DOF counts as controlled when it was closed-loop this share of the armed time.
CONTROLLED_SHARE = 0.5


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.remainder(a + math.pi, 2.0 * math.pi) - math.pi


def tracking_errors(run: HilRun) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, error (n, 6) = truth − η_d at the service's cycles, closed mask (n, 6)),
    over the armed time after the scenario's settle time."""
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


def summarise(run: HilRun, wall_s: float) -> dict[str, Any]:
    _t, err, closed = tracking_errors(run)
    dof: dict[str, dict[str, Any]] = {}
    for i, name in enumerate(DOF_NAMES):
        controlled = bool(closed.size and closed[:, i].mean() >= CONTROLLED_SHARE)
        e = err[:, i]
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
        "failsafe_events": [],
        "armed": bool(armed.any()),
    }
