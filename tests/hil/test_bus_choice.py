"""The in-process CAN bus (socket pair or python-can virtual) is transport only: a lockstep
run's record is the same byte for byte on either; a bus that cannot do what is asked is
refused with the reason."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil_sim.demo import HilRun
from hil_sim.harness import IN_PROCESS_BUSES, Harness
from hil_sim.scenario import load_scenario


def _record(bus: str, out: Path) -> str:
    run = HilRun(load_scenario("default"), out, lockstep=True, duration_s=6.0, progress=False,
                 can_log=False, mavlink=False, bus=bus)  # fmt: skip
    run.run()
    assert run.service.modes.armed, bus
    assert run.sim.drivers.commands_seen > 1000, bus  # the frames did cross
    return (out / "run.csv").read_text()


def test_lockstep_record_is_the_same_on_either_bus(tmp_path: Path) -> None:
    assert set(IN_PROCESS_BUSES) == {"socketpair", "virtual"}
    a = _record("socketpair", tmp_path / "pair")
    b = _record("virtual", tmp_path / "virtual")
    assert len(a.splitlines()) > 1000
    assert a == b


def test_unknown_or_impossible_bus_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="bus 'can0'"):
        HilRun(load_scenario("default"), tmp_path, lockstep=True, bus="can0")
    with pytest.raises(ValueError, match="one of socketpair, virtual"):
        Harness(sniff=False, bus="udp")
    with pytest.raises(ValueError, match="no sniffer"):
        Harness(sniff=True, bus="socketpair")


def test_harness_on_a_socket_pair_flies() -> None:
    h = Harness(sniff=False, bus="socketpair")
    try:
        h.settle(1.0)
        h.arm("track")
        h.step(200)
        assert h.service.modes.armed
        assert h.drivers.commands_seen >= 2 * 200
        assert h.service.drivers.any_answering()  # the statuses came back over the pair
    finally:
        h.close()
