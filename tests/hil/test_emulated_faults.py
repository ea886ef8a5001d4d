"""The simulator's new misbehaviours (issue #12), each against the protocol's text: a board
that resets (seq 0, clock from 0, 0x00 first, BROWNOUT) or whose clock jumps, a compass
that reads magnetic north, a driver that reboots (BOOT, status counter from 0)."""

from __future__ import annotations

import math

import can
import numpy as np

from controller.config import load_system_config
from controller.estimation import StateEstimator
from controller.estimation.board_input import BoardInput
from firmware_iface.board_protocol import BoardDecoder, BoardFlag, BoardStatus, Heading
from firmware_iface.thruster_protocol import DriverState, DriverStatus, ThrusterBusDecoder
from hil_sim.board_emulation import BoardConfig, BoardEmulation
from hil_sim.driver_emulation import DriverEmulation

Z = np.zeros(6)


def _run(b: BoardEmulation, t0: float, t1: float, eta: np.ndarray = Z) -> None:
    for k in range(round((t1 - t0) / 0.001)):
        b.step(t0 + k * 0.001, eta, Z, Z)


def test_board_reset_restarts_seq_and_clock_and_reports_a_brownout() -> None:
    out = bytearray()
    b = BoardEmulation(BoardConfig(), out.extend, seed=1)
    _run(b, 100.0, 101.0)
    b.powered = False
    _run(b, 101.0, 101.3)
    n_before = len(out)
    b.powered = True
    _run(b, 101.3, 102.5)
    assert out[n_before] == 0x00  # the first byte after the reset: a clean delimiter
    frames = BoardDecoder().feed(bytes(out[n_before:]))
    assert frames[0].seq == 0 and frames[0].board_time_us < 10_000  # both restart from 0
    assert [f.seq for f in frames] == list(range(len(frames)))  # in the order sent
    st = [f.message for f in frames if isinstance(f.message, BoardStatus)]
    assert st and st[0].flags & BoardFlag.BROWNOUT and st[0].reset_count == 1


def test_board_clock_jump_shifts_the_stamps() -> None:
    out = bytearray()
    b = BoardEmulation(BoardConfig(), out.extend, seed=1)
    _run(b, 10.0, 10.1)
    b.clock_jump_s = 600.0
    n = len(out)
    _run(b, 10.1, 10.2)
    stamps = [f.board_time_us * 1e-6 for f in BoardDecoder().feed(b"\x00" + bytes(out[n:]))]
    shifted = [s for s in stamps if s > 600.0]
    assert len(shifted) >= 20 and all(610.1 - 1e-6 <= s < 610.2 for s in shifted)
    # what was sampled before the jump and sent after it (sensor latency) keeps its stamp
    assert all(9.9 < s < 10.1 for s in stamps if s < 600.0)


def test_the_compass_reads_magnetic_and_the_service_adds_the_declination() -> None:
    decl = 0.05  # rad, east
    out = bytearray()
    b = BoardEmulation(BoardConfig(magnetic_declination_rad=decl), out.extend, seed=1)
    eta = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])  # true heading 1 rad
    _run(b, 0.0, 0.2, eta)
    frames = BoardDecoder().feed(bytes(out))
    headings = [f.message.heading_rad for f in frames if isinstance(f.message, Heading)]
    assert abs(float(np.mean(headings)) - (1.0 - decl)) < 0.01  # magnetic on the wire
    cfg = load_system_config()
    est = StateEstimator(cfg.estimator)
    bi = BoardInput(est, magnetic_declination_rad=decl)
    for k, f in enumerate(frames):
        bi.on_frame(0.001 * k, f)
    assert abs(est.output.raw[2, 1] - 1.0) < 0.03  # true heading again


def test_a_driver_that_reboots_reports_boot_with_its_counter_from_zero() -> None:
    cfg = load_system_config()
    ch = f"reboot-{id(cfg)}"
    bus, sniff = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    try:
        d = DriverEmulation(bus, cfg.vehicle.thrusters)
        dec = ThrusterBusDecoder()
        t = 0.0
        for _ in range(400):  # booted and running 0.4 s
            d.step(t, 0.001)
            t += 0.001
        d.faults.powered_off.add(6)
        for _ in range(300):
            d.step(t, 0.001)
            t += 0.001
        while sniff.recv(timeout=0.0) is not None:
            pass
        d.faults.powered_off.clear()
        for _ in range(120):
            d.step(t, 0.001)
            t += 0.001
        st = [m for m in (dec.decode(x.arbitration_id, bytes(x.data))
                          for x in iter(lambda: sniff.recv(timeout=0.0), None))
              if isinstance(m, DriverStatus) and m.node == 6]  # fmt: skip
        assert st and st[0].state is DriverState.BOOT and st[0].counter == 0
        assert d.resets[6] == 1 and math.isfinite(t)
    finally:
        bus.shutdown()
        sniff.shutdown()
