"""The HIL simulator and the real service over a real pty and a python-can bus, in lockstep:
every shipped scenario meets the bounds it states, failsafes fire within their deadlines,
nothing non-finite reaches the bus, and the paper scenario agrees with the offline run."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import can
import numpy as np
import pytest

from controller.config import load_system_config
from firmware_iface.thruster_protocol import CMD_A_ID, CMD_B_ID, ThrusterBusDecoder, ThrusterCommand
from hil_sim.demo import run_demo
from hil_sim.paper import load_paper_case, run_case
from hil_sim.scenario import load_scenario, scenario_names

DOFS = ("x", "y", "z", "roll", "pitch", "yaw")


def _bus_commands(path: Path) -> list[ThrusterCommand]:
    dec = ThrusterBusDecoder()
    out = []
    for msg in can.LogReader(str(path)):
        if msg.arbitration_id in (CMD_A_ID, CMD_B_ID):
            c = dec.decode(msg.arbitration_id, bytes(msg.data))
            assert isinstance(c, ThrusterCommand), "a command frame on the bus did not decode"
            out.append(c)
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[dict, Path]]:
    res = {}
    for name in scenario_names():
        out = tmp_path_factory.mktemp(name)
        res[name] = (run_demo(name, out, lockstep=True, plots=(name == "default"),
                              progress=False), out)  # fmt: skip
    return res


@pytest.mark.parametrize("name", scenario_names())
def test_scenario_meets_its_stated_bounds(runs: dict, name: str) -> None:
    s, out = runs[name]
    sc = load_scenario(name)
    for i, dof in enumerate(DOFS):
        d = s["dof"][dof]
        assert d["controlled"], (name, dof)
        assert d["rms_error"] <= sc.expect.rms_error[i], (name, dof, d)
        assert d["max_abs_error"] <= sc.expect.max_abs_error[i], (name, dof, d)
    assert s["command_all_finite"]
    assert s["peak_thruster_force_N"] <= 49.0 + 1e-6
    assert s["run_record_dropped"] == 0 and s["run_record_rows"] > 0
    summary = json.loads((out / "summary.json").read_text())
    for key in ("scenario", "duration_s", "dof", "peak_thruster_force_N", "loop_lateness_us_p99",
                "failsafe_events", "commands", "estimator_error", "steps", "adaptive"):  # fmt: skip
        assert key in summary


@pytest.mark.parametrize("name", scenario_names())
def test_hold_commands_are_smooth_and_off_the_limits(runs: dict, name: str) -> None:
    s, _ = runs[name]
    ex = load_scenario(name).expect
    c = s["commands"]
    if c["hold_s"] > 0.0:
        assert max(c["hold_command_std_N"]) <= ex.hold_command_std_max_N, (name, c)
        assert c["hold_at_limit_share"] <= ex.hold_at_limit_max_share, (name, c)


@pytest.mark.parametrize("name", scenario_names())
def test_adaptive_states_stay_inside_their_projections(runs: dict, name: str) -> None:
    s, _ = runs[name]
    if load_scenario(name).expect.adaptive_states_bounded:
        assert s["adaptive"]["inside_projections"], (name, s["adaptive"])


@pytest.mark.parametrize("name", [n for n in scenario_names() if any(
    math.isfinite(v) for v in load_scenario(n).expect.standing_offset_max)])  # fmt: skip
def test_standing_offset_after_a_step_of_the_sea(runs: dict, name: str) -> None:
    s, _ = runs[name]
    ex = load_scenario(name).expect
    steps = [st for st in s["steps"] if st["complete"]]
    assert steps, (name, s["steps"])
    for st in steps:
        for i, dof in enumerate(DOFS):
            assert abs(st["standing_offset"][dof]) <= ex.standing_offset_max[i], (name, dof, st)


@pytest.mark.parametrize("name", [n for n in scenario_names()
                                  if any(load_scenario(n).expect.fhat_explained_min)])
def test_f_hat_explains_the_step_of_the_sea(runs: dict, name: str) -> None:
    """f̂ against the injected disturbance mapped into each DOF's acceleration (J M⁻¹ F):
    the change across the step, window means after − before."""
    s, _ = runs[name]
    ex = load_scenario(name).expect
    st = next(st for st in s["steps"] if st["complete"])
    for i, dof in enumerate(DOFS):
        if ex.fhat_explained_min[i] > 0.0:
            explained = st["fhat_explained"][dof]
            assert explained is not None, (name, dof, st)
            assert explained >= ex.fhat_explained_min[i], (name, dof, st)


def test_the_adaptation_is_not_inert(runs: dict) -> None:
    """After the 15 N buoyancy step f̂_z has moved towards the truth: a bound on the value
    learnt, not on a time (with the paper's dead zone on the boundary layer it stays 0)."""
    s, _ = runs["buoyancy_step"]
    st = next(st for st in s["steps"] if st["complete"])
    truth = st["truth_accel_step"]["z"]
    assert truth > 0.05  # 15 N down on about 170 kg: +0.09 m/s², less the sea's changes
    assert st["fhat_step"]["z"] >= 0.5 * truth, st


@pytest.mark.parametrize("name", [n for n in scenario_names() if load_scenario(n).expect.failsafes])
def test_fault_failsafe_fires_within_its_deadline_and_clears(runs: dict, name: str) -> None:
    s, _ = runs[name]
    sc = load_scenario(name)
    for fs_name in sc.expect.failsafes:
        raised = [e for e in s["failsafe_events"] if e["failsafe"] == fs_name and e["active"]]
        assert raised, (name, fs_name, s["failsafe_events"])
        # the fault that caused it: the latest to start before the failsafe was raised
        fault_start = max(f.start_s for f in sc.faults if f.start_s <= raised[0]["t"])
        delay = raised[0]["t"] - fault_start
        assert 0.0 <= delay <= sc.expect.failsafe_deadline_s, (name, fs_name, delay)
        cleared = [e for e in s["failsafe_events"] if e["failsafe"] == fs_name and not e["active"]]
        assert cleared and cleared[0]["t"] > raised[0]["t"]


@pytest.mark.parametrize("name", scenario_names())
def test_nothing_non_finite_or_out_of_range_on_the_bus(runs: dict, name: str) -> None:
    _, out = runs[name]
    cmds = _bus_commands(out / "can.log")
    assert len(cmds) > 1000
    cfg = load_system_config()
    n_max = max(t.max_speed_rps for t in cfg.vehicle.thrusters)
    for c in cmds:
        assert all(math.isfinite(v) and abs(v) <= n_max + 0.05 for v in c.speeds_rps)


def test_sensor_loss_makes_the_vehicle_neutral_while_depth_is_lost(runs: dict) -> None:
    s, out = runs["sensor_loss"]
    raised = next(e for e in s["failsafe_events"] if e["failsafe"] == "depth" and e["active"])
    cleared = next(e for e in s["failsafe_events"] if e["failsafe"] == "depth" and not e["active"])
    rec = np.genfromtxt(out / "run.csv", delimiter=",", names=True)
    t0 = rec["t"][0]  # lockstep: the service's clock is the simulator's
    during = (rec["t"] > raised["t"] + 0.02) & (rec["t"] < cleared["t"] - 0.02)
    assert during.sum() > 100
    speeds = np.column_stack([rec[f"speed_T{i + 1}"] for i in range(8)])
    assert (speeds[during] == 0.0).all()
    assert t0 >= 0.0
    assert s["serial_decoder"]["crc"] + s["serial_decoder"]["cobs"] + \
        s["serial_decoder"]["length"] > 0  # the garbage bursts were seen and counted


def test_paper_scenario_agrees_with_the_offline_run(runs: dict) -> None:
    """Same controller gains (the vehicle's), the paper's reference and disturbances: the HIL
    run (sensors, estimator, rotors, 200 Hz, restoring) against the offline run on true
    states. Stated tolerance: heave RMS within 2.5 cm of each other."""
    s, _ = runs["paper_heave"]
    sysconf = load_system_config()
    case = load_paper_case("rafsmc")
    case = dataclasses.replace(
        case, controller=sysconf.controller, system=sysconf,
        simulation=dataclasses.replace(case.simulation, dt_s=1.0 / sysconf.service.rate_hz),
    )  # fmt: skip
    offline = run_case(case, "saturated").metrics()["heave_rms_m"]
    hil = s["dof"]["z"]["rms_error"]
    assert abs(hil - offline) <= 0.025, (hil, offline)
    assert hil < 0.08


def test_plots_are_written(runs: dict) -> None:
    _, out = runs["default"]
    for name in ("tracking.png", "thrusters.png", "controller.png", "fhat.png", "lateness.png"):
        p = out / name
        assert p.read_bytes()[:4] == b"\x89PNG" and p.stat().st_size > 10_000


@pytest.mark.parametrize("name", scenario_names())
def test_scenario_supervision_expectations(runs: dict, name: str) -> None:
    """issue #12's targets as each scenario states them: events that must be reported (a
    refusal with its reason …), failsafes that must not fire, every driver ARMED soon after
    arming, every DOF valid and every driver ARMED soon after each fault ends."""
    s, _ = runs[name]
    ex = load_scenario(name).expect
    texts = ([e["text"] for e in s["failsafe_events"]] + [e["text"] for e in s["mode_events"]]
             + s["arm_refusals"])  # fmt: skip
    for want in ex.events:
        assert any(want in t for t in texts), (name, want, texts)
    for fs in ex.forbid_failsafes:
        assert not any(e["failsafe"] == fs and e["active"] for e in s["failsafe_events"]), (
            name, fs)
    if math.isfinite(ex.drivers_armed_within_s):
        assert s["drivers_all_armed_after_arm_s"] <= ex.drivers_armed_within_s, s
    if math.isfinite(ex.recover_within_s):
        assert s["recovery"], name
        for r in s["recovery"]:
            assert r["recovered_after_s"] <= ex.recover_within_s, (name, r)
