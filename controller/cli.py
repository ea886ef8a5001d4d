"""``rov-controller``: the onboard control service.

    rov-controller run --config config/ariana-i.toml [--serial URL] [--can IFACE:CHANNEL] ...
    rov-controller check-config --config FILE

The serial port and the CAN bus come from the config's ``[serial]`` and ``[can]`` tables;
the options override them. SIGINT and SIGTERM stop the loop after neutral commands were
sent. Exit status: 0 after a clean stop, 2 for a bad config or command line, 1 when a
port or bus cannot be opened. Logs go to stderr, one line per event (journalctl-ready).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import Any

import can

from controller.config import DEFAULT_VEHICLE_CONFIG, SystemConfig, load_system_config
from controller.config.loader import ConfigError
from firmware_iface.errors import LinkError

log = logging.getLogger("rov-controller")


class LoggingBus(can.BusABC):
    """A python-can bus that hands every frame it sends or receives to a CAN log."""

    def __init__(self, inner: can.BusABC, sink: Any, clock: Any) -> None:
        self._inner = inner
        self._sink = sink
        self._clock = clock
        super().__init__(channel=getattr(inner, "channel_info", "logged"))
        self.channel_info = f"logged:{getattr(inner, 'channel_info', '?')}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._inner.send(msg, timeout=timeout)
        self._sink.log(can.Message(timestamp=self._clock(), arbitration_id=msg.arbitration_id,
                                   data=msg.data, is_extended_id=msg.is_extended_id,
                                   is_rx=False))  # fmt: skip

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self._inner.recv(timeout=timeout)
        if msg is not None:
            self._sink.log(msg)
        return msg, False

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()


def apply_overrides(cfg: SystemConfig, args: argparse.Namespace) -> SystemConfig:
    """The command line's overrides of ``[serial]``, ``[can]``, ``[service]``, ``[records]``."""
    serial_cfg = cfg.serial
    if args.serial:
        serial_cfg = dataclasses.replace(serial_cfg, url=args.serial)
    if args.baud:
        serial_cfg = dataclasses.replace(serial_cfg, baudrate=args.baud)
    can_cfg = cfg.can
    if args.can:
        iface, sep, channel = args.can.partition(":")
        if not sep or not iface or not channel:
            raise ConfigError("--can", "", f"expected INTERFACE:CHANNEL, got {args.can!r}")
        can_cfg = dataclasses.replace(can_cfg, interface=iface, channel=channel)
    if args.bitrate:
        can_cfg = dataclasses.replace(can_cfg, bitrate=args.bitrate)
    service = cfg.service
    if args.rate:
        if not 10.0 <= args.rate <= 2000.0:
            raise ConfigError("--rate", "", f"must be in [10, 2000] Hz, got {args.rate}")
        service = dataclasses.replace(service, rate_hz=args.rate)
    records = cfg.records
    if args.record:
        records = dataclasses.replace(records, directory=args.record)
    if args.can_log:
        records = dataclasses.replace(records, can_log=args.can_log)
    return dataclasses.replace(cfg, serial=serial_cfg, can=can_cfg, service=service,
                               records=records)  # fmt: skip


def _cmd_check(args: argparse.Namespace) -> int:
    cfg = apply_overrides(load_system_config(args.config), args)
    print(f"{args.config}: OK — {cfg.vehicle.name}, {len(cfg.vehicle.thrusters)} thrusters, "
          f"controller {cfg.controller.kind.value} at {cfg.service.rate_hz:g} Hz, serial "
          f"{cfg.serial.url} @ {cfg.serial.baudrate} Bd, CAN {cfg.can.interface}:"
          f"{cfg.can.channel}")  # fmt: skip
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from controller.service.loop import RECORD_COLUMNS, ControlService
    from controller.service.realtime import MonotonicClock, tune_process
    from controller.service.records import CanTrafficLog, RunRecorder
    from controller.service.systemd import SdNotifier
    from firmware_iface.can_link import CanLink
    from firmware_iface.serial_link import SerialLink

    cfg = apply_overrides(load_system_config(args.config), args)
    clock = MonotonicClock()
    recorder: RunRecorder | None = None
    can_log: CanTrafficLog | None = None
    if cfg.records.directory:
        path = Path(cfg.records.directory) / "run.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        recorder = RunRecorder(path, RECORD_COLUMNS, ring_rows=cfg.records.ring_rows,
                               flush_period_s=cfg.records.flush_period_s)  # fmt: skip
        recorder.start()
        log.info("run record: %s", path)
    if cfg.records.can_log:
        can_log = CanTrafficLog(Path(cfg.records.can_log))
        can_log.start()
        log.info("CAN log: %s", cfg.records.can_log)
    board = SerialLink(cfg.serial.url, cfg.serial.baudrate)
    try:
        bus_kwargs: dict[str, Any] = {}
        bus = can.Bus(interface=cfg.can.interface, channel=cfg.can.channel,
                      bitrate=cfg.can.bitrate, **bus_kwargs)  # fmt: skip
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        board.close()
        where = f"{cfg.can.interface}:{cfg.can.channel}"
        raise LinkError(f"cannot open CAN bus {where}: {exc}") from exc
    if can_log is not None:
        bus = LoggingBus(bus, can_log, clock.now)
    link = CanLink(bus=bus, send_timeout_s=cfg.can.send_timeout_s)
    service = ControlService(cfg, board, link, clock, recorder=recorder, notifier=SdNotifier())
    bridge = None
    if cfg.mavlink.enabled:
        from controller.gcs.bridge import MavlinkBridge, MavlinkLinkError

        bridge = MavlinkBridge(service, cfg.mavlink)
        try:
            bridge.start()
        except MavlinkLinkError as exc:
            link.shutdown()
            board.close()
            raise LinkError(str(exc)) from exc
        log.info("MAVLink: %s (system %d)", cfg.mavlink.address, cfg.mavlink.source_system)
    stop = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        log.info("%s: stopping (neutral commands first)", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    if args.scenario:
        _schedule_scenario(service, args.scenario, stop)
    rep = tune_process(cfg.service.fifo_priority)
    slack = f"{rep.timer_slack_ns} ns" if rep.timer_slack_ns else "default"
    detail = f" ({rep.detail})" if rep.detail else ""
    log.info("real-time: gc frozen, timer slack %s, SCHED_FIFO %s%s", slack,
             rep.sched_fifo_priority or "off", detail)  # fmt: skip
    log.info("control service: %s, %s at %g Hz, serial %s @ %d Bd, CAN %s:%s",
             cfg.vehicle.name, cfg.controller.kind.value, cfg.service.rate_hz, cfg.serial.url,
             cfg.serial.baudrate, cfg.can.interface, cfg.can.channel)  # fmt: skip
    try:
        service.run(stop, duration_s=args.duration)
    finally:
        if bridge is not None:
            bridge.close()
        f = service.stats.snapshot()
        log.info("loop figures: %s", f.as_dict())
        link.shutdown()
        board.close()
        if recorder is not None:
            recorder.close()
        if can_log is not None:
            can_log.close()
    return 0


def _schedule_scenario(service: Any, name: str, stop: threading.Event) -> None:
    """HIL batch runs: arm at the scenario's ``arm_at_s`` into its mode and reference."""
    from controller.supervision.modes import VehicleMode
    from hil_sim.demo import make_reference
    from hil_sim.scenario import load_scenario

    sc = load_scenario(name)
    t_start = service.clock.now()

    def arm() -> None:
        if stop.wait(sc.arm_at_s):
            return
        mode = VehicleMode(sc.mode.value)
        res = service.request_arm(mode).result(timeout=5.0)
        log.info("scenario %s: arm into %s: %s", sc.name, mode.name, res.reason)
        ref = make_reference(sc, t_start + sc.arm_at_s)
        if res.accepted and ref is not None and mode is VehicleMode.TRACK:
            service.set_reference(ref)

    threading.Thread(target=arm, name="scenario", daemon=True).start()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rov-controller", description=__doc__.split("\n\n")[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, helptext, fn in (
        ("run", "run the control loop", _cmd_run),
        ("check-config", "parse the config and the overrides, then exit", _cmd_check),
    ):
        p = sub.add_parser(name, help=helptext)
        p.add_argument("--config", default=str(DEFAULT_VEHICLE_CONFIG), help="vehicle TOML")
        p.add_argument("--serial", help="pyserial URL of the sensor board (overrides [serial])")
        p.add_argument("--baud", type=int, help="baud rate (overrides [serial] baudrate)")
        p.add_argument("--can", help="python-can INTERFACE:CHANNEL, e.g. socketcan:can0")
        p.add_argument("--bitrate", type=int, help="CAN bit rate, bit/s")
        p.add_argument("--rate", type=float, help="control rate, Hz (overrides [service])")
        p.add_argument("--record", help="folder for the run record (run.csv)")
        p.add_argument("--can-log", help="CAN log file, .asc or .log (python-can format)")
        p.add_argument("--duration", type=float, help="stop after this many seconds")
        p.add_argument("--scenario", help="HIL runs: arm and follow config/scenarios/NAME.toml")
        p.set_defaults(func=fn)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"rov-controller: configuration error: {exc}", file=sys.stderr)
        return 2
    except LinkError as exc:
        print(f"rov-controller: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
