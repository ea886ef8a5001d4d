"""The drivers' gates as a bank: a command frame through its four drivers in one compiled call
(the DBC's layout, the CRC-8, the range check, each gate's rules) against the decoder's
ThrusterCommand handed to each gate alone."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_iface.driver_gate import (
    VERDICTS,
    CommandLayout,
    DriverCommandGate,
    GateBank,
    setpoints_nb,
    take_command_nb,
)
from firmware_iface.thruster_protocol import (
    CMD_A_ID,
    CMD_B_ID,
    HEARTBEAT_ID,
    DriverFault,
    ThrusterBusDecoder,
    ThrusterCommand,
    ThrusterCommandEncoder,
    TopsideHeartbeat,
    TopsideHeartbeatEncoder,
    TopsideState,
)

_DEC = ThrusterBusDecoder()
_LAY = CommandLayout(_DEC)
_NODES = tuple(range(1, 9))


def _frames(draw: st.DrawFn) -> list[tuple[int, bytes, float]]:
    """Frames a topside sends (arming, speeds, heartbeats), some damaged, some random."""
    enc = ThrusterCommandEncoder()
    hb = TopsideHeartbeatEncoder()
    out: list[tuple[int, bytes, float]] = []
    t = 0.0
    for _ in range(draw(st.integers(5, 60))):
        t += draw(st.sampled_from([0.0, 0.005, 0.005, 0.005, 0.1, 0.3]))
        kind = draw(st.sampled_from(["cmd", "cmd", "cmd", "hb", "junk", "flip"]))
        if kind == "hb":
            state = draw(st.sampled_from([TopsideState.ACTIVE, TopsideState.ACTIVE,
                                          TopsideState.STANDBY, TopsideState.ESTOP]))
            f = hb.encode(state)
            out.append((f.arbitration_id, bytes(f.data), t))
            continue
        if kind == "junk":
            out.append((draw(st.sampled_from([CMD_A_ID, CMD_B_ID])),
                        draw(st.binary(min_size=8, max_size=8)), t))  # fmt: skip
            continue
        speeds = np.array(draw(st.lists(st.floats(-99.0, 99.0), min_size=8, max_size=8)))
        arms = draw(st.lists(st.booleans(), min_size=8, max_size=8))
        if draw(st.booleans()):
            enc.counter = draw(st.integers(0, 15))  # a jump, a repeat
        for f in enc.encode(speeds, np.array(arms)):
            data = bytearray(f.data)
            if kind == "flip":
                data[draw(st.integers(0, 7))] ^= 1 << draw(st.integers(0, 7))
            out.append((f.arbitration_id, bytes(data), t))
    return out


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_a_frame_through_the_bank_is_the_decoded_frame_through_each_gate(data: st.DataObject
                                                                         ) -> None:  # fmt: skip
    frames = _frames(data.draw)
    bank = GateBank(_NODES)
    ref = [DriverCommandGate(n) for n in _NODES]  # each its own bank of one
    counts = np.zeros(len(VERDICTS), dtype=np.int64)
    ref_counts = dict.fromkeys(VERDICTS, 0)
    rows = {CMD_A_ID: np.arange(4, dtype=np.int64), CMD_B_ID: np.arange(4, 8, dtype=np.int64)}
    for i in range(8):
        bank.gate(i).reset(0.0, 0.0)
        ref[i].reset(0.0, 0.0)
    for arb, payload, t in frames:
        m = _DEC.decode(arb, payload)
        if arb == HEARTBEAT_ID:
            assert isinstance(m, TopsideHeartbeat)
            for i in range(8):
                bank.gate(i).on_heartbeat(m, t)
                ref[i].on_heartbeat(m, t)
            continue
        assert isinstance(m, ThrusterCommand)
        take_command_nb(bank.b, rows[arb], arb, int.from_bytes(payload, "little"),
                        _LAY.lay[arb], _LAY.scale[arb], _LAY.crc8, t, counts)  # fmt: skip
        for node in range(m.first_node, m.first_node + 4):
            ref_counts[ref[node - 1].on_command(m, t)] += 1
        for i in range(8):
            g, r = bank.gate(i), ref[i]
            assert (g.state, g.faults, g.setpoint_rps(t), g.next_event_s()) == (
                r.state, r.faults, r.setpoint_rps(t), r.next_event_s()), (i, arb, payload.hex())
    assert {v: int(counts[k]) for k, v in enumerate(VERDICTS)} == ref_counts


def test_the_banks_setpoints_skip_an_unpowered_row_and_give_the_earliest_timer() -> None:
    bank = GateBank((1, 2))
    enc = ThrusterCommandEncoder()
    hb = TopsideHeartbeatEncoder().encode(TopsideState.ACTIVE)
    gates = [bank.gate(0), bank.gate(1)]
    for g in gates:
        g.on_heartbeat(_DEC.decode(hb.arbitration_id, bytes(hb.data)), 0.0)  # type: ignore[arg-type]
    for k, armed in enumerate([False, False, True]):
        f = enc.encode(np.full(8, 10.0), armed)[0]
        m = _DEC.decode(f.arbitration_id, bytes(f.data))
        for g in gates:
            g.on_command(m, 0.01 * k)  # type: ignore[arg-type]
    out = np.full(2, np.nan)
    off = np.array([False, True])
    quiet = setpoints_nb(bank.b, 0.03, off, out)
    assert out.tolist() == [10.0, 0.0]
    assert quiet == pytest.approx(0.02 + 0.250)  # the command watchdog of the last frame
    assert bank.armed_count() == 2
    # row 0 tripped (no timer left); row 1, unpowered, not advanced: its watchdog still due
    assert setpoints_nb(bank.b, 0.3, off, out) == pytest.approx(0.27)
    assert gates[0].state.name == "WATCHDOG" and gates[1].state.name == "ARMED"
    assert gates[0].faults & DriverFault.WATCHDOG


def test_a_gate_is_a_row_of_its_bank() -> None:
    bank = GateBank((3, 7))
    with pytest.raises(ValueError, match="row 1 of the bank is node 7"):
        DriverCommandGate(3, bank=bank, row=1)
    g = bank.gate(1)
    g.reset(0.0, 0.0)
    g.raise_fault(DriverFault.OVERTEMPERATURE | DriverFault.WATCHDOG)
    assert bank.gate(1).faults == DriverFault.OVERTEMPERATURE  # the power stage's bits only
    assert bank.gate(0).faults == DriverFault.NONE
    with pytest.raises(ValueError, match="node 9"):
        GateBank((9,))
