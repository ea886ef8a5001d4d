"""A real ControlService (Harness: pty board, emulated CAN drivers, stepped clock) with a
MavlinkBridge, and a pymavlink GCS, all over loopback UDP. The harness is stepped in real
time (Pacer) so that the bridge's wall-clock telemetry and timeouts meet a live loop."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from controller.config import FailsafeAction, load_system_config
from controller.config.gcs import MavlinkConfig, load_signing_key
from controller.gcs.bridge import MavlinkBridge
from hil_sim.harness import Harness
from tests.mavlink.gcs import GcsClient, Injector, M, Pacer

#: Test rates (Hz): high enough that a 3 s window counts enough of each message.
TEST_RATES: dict[str, Any] = dict(
    heartbeat_hz=4.0, attitude_hz=20.0, scaled_pressure_hz=10.0, local_position_hz=10.0,
    vfr_hud_hz=8.0, sys_status_hz=4.0, servo_output_hz=8.0, position_target_hz=10.0,
    named_value_hz=4.0, global_position_hz=10.0, altitude_hz=8.0, system_time_hz=4.0,
    battery_hz=4.0,
)  # fmt: skip
PASSPHRASE = "ariana-test-key"


@dataclasses.dataclass
class Rig:
    h: Harness
    gcs: GcsClient
    bridge: MavlinkBridge
    pacer: Pacer
    cfg: MavlinkConfig

    @property
    def svc(self) -> Any:
        return self.h.service

    def run(self, seconds: float) -> None:
        self.pacer.run(seconds)

    def until(self, pred: Callable[[], object], timeout: float = 3.0, what: str = "") -> float:
        return self.pacer.until(pred, timeout, what)

    def command(self, cmd: int, *params: float, timeout: float = 3.0) -> Any:
        """COMMAND_LONG to the vehicle; returns its COMMAND_ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        since = time.monotonic()
        self.gcs.send(self.gcs.mav.command_long_encode(1, 1, cmd, 0, *p))
        return self.ack(cmd, since, timeout)

    def ack(self, cmd: int, since: float, timeout: float = 3.0) -> Any:
        def got() -> list[Any]:
            return [
                a
                for a in self.gcs.messages("COMMAND_ACK", since)
                if a.command == cmd and (a.target_system, a.target_component) == self.gcs.ids
            ]

        self.until(got, timeout, f"COMMAND_ACK {cmd}")
        return got()[0]

    def arm(self) -> Any:
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def set_mode(self, custom: int) -> Any:
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom)

    def wait_for(self, typ: str, since: float, pred: Callable[[Any], bool] = lambda m: True,
                 timeout: float = 3.0) -> Any:
        """The first ``typ`` message since ``since`` for which ``pred`` holds."""

        def got() -> list[Any]:
            return [m for m in self.gcs.messages(typ, since) if pred(m)]

        self.until(got, timeout, typ)
        return got()[0]

    def wait_text(self, part: str, since: float = 0.0, timeout: float = 3.0) -> str:
        # a whole text: a chunked one is waited for until its last chunk came
        self.until(lambda: any(part in t for t in self.gcs.texts(since, complete=True)),
                   timeout, f"STATUSTEXT with {part!r}")  # fmt: skip
        return next(t for t in self.gcs.texts(since, complete=True) if part in t)

    def injector(self, **kw: Any) -> Injector:
        addr = self.bridge.local_address
        assert addr is not None
        return Injector(("127.0.0.1", addr[1]), **kw)


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    p = tmp_path / "mavlink.key"
    p.write_text(PASSPHRASE + "\n")
    p.chmod(0o600)
    return p


@pytest.fixture
def make_rig() -> Iterator[Callable[..., Rig]]:
    made: list[Rig] = []

    def make(gcs_key: bytes | None = None, depth_m: float = 2.0,
             gcs_action: FailsafeAction | None = None, **overrides: Any) -> Rig:  # fmt: skip
        system = None
        if gcs_action is not None:
            base = load_system_config()
            acts = dataclasses.replace(base.failsafe.actions, gcs_link=gcs_action)
            system = dataclasses.replace(
                base, failsafe=dataclasses.replace(base.failsafe, actions=acts)
            )
        h = Harness(system)
        h.truth.depth_m = depth_m
        h.settle(1.0)
        gcs = GcsClient(key=gcs_key, accept_unsigned=False) if gcs_key else GcsClient()
        opts = {"separate_process": False, **TEST_RATES, **overrides}
        cfg = MavlinkConfig(enabled=True, address=gcs.address, **opts)
        bridge = MavlinkBridge(h.service, cfg)
        bridge.start()
        rig = Rig(h, gcs, bridge, Pacer(h), cfg)
        made.append(rig)
        rig.until(lambda: gcs.messages("HEARTBEAT") and bridge.gcs_connected, 3.0,
                  "first heartbeats both ways")  # fmt: skip
        return rig

    yield make
    for r in made:
        r.bridge.close()
        r.gcs.close()
        r.h.close()


@pytest.fixture
def rig(make_rig: Callable[..., Rig]) -> Rig:
    return make_rig()


@pytest.fixture
def signed_rig(make_rig: Callable[..., Rig], key_file: Path) -> Rig:
    return make_rig(gcs_key=load_signing_key(key_file), signing_key_file=str(key_file))
