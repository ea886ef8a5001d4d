"""rov-controller: the onboard control service of the Ariana-I ROV.

Reads the sensor board over serial, runs the estimator and the control law at a fixed
rate, and commands the thruster drivers over CAN; a ground station (QGroundControl,
MAVProxy) connects over MAVLink. Logs go to stderr, one line per event (journalctl-ready).
Exit status: 0 after a clean stop (SIGINT/SIGTERM send neutral commands first), 2 for a
bad configuration or command line, 1 when a port or bus cannot be opened.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import Any

import can

from controller import version
from controller.config import (
    DEFAULT_VEHICLE_CONFIG,
    CanLogFormat,
    ConfigError,
    Override,
    SystemConfig,
    load_system_config,
)
from firmware_iface.errors import LinkError

log = logging.getLogger("rov.cli")

#: A mission's refused arm is asked again this often (s).
MISSION_ARM_RETRY_S = 1.0

EXAMPLES = """examples:
  rov-controller run --config /etc/ariana-rov/ariana-i.toml --serial /dev/ttyUSB0 \\
      --can socketcan:can0 --record /var/lib/ariana-rov/records --can-log asc
  rov-controller check-config --config my-vehicle.toml --rate 500
  rov-controller run --serial /tmp/board --can virtual:hil --mission mission.toml

The configuration file is the shipped config/ariana-i.toml unless --config is given; each
option overrides one key of it and is checked exactly as the file is."""


def overrides(args: argparse.Namespace) -> dict[str, Override]:
    """The command line's overrides as dotted config keys (checked by the file's schema)."""
    out: dict[str, Override] = {}

    def put(key: str, value: Any, flag: str) -> None:
        if value is not None:
            out[key] = Override(value, f"command line {flag}")

    put("serial.url", args.serial, "--serial")
    put("serial.baudrate", args.baud, "--baud")
    if args.can is not None:
        iface, sep, channel = args.can.partition(":")
        if not sep or not iface or not channel:
            raise ConfigError("command line --can", "can",
                              f"expected INTERFACE:CHANNEL, got {args.can!r}")  # fmt: skip
        put("can.interface", iface, "--can")
        put("can.channel", channel, "--can")
    put("can.bitrate", args.bitrate, "--bitrate")
    put("service.rate_hz", args.rate, "--rate")
    put("records.directory", args.record, "--record")
    put("records.can_log", args.can_log, "--can-log")
    if args.mavlink is not None:
        put("mavlink.enabled", True, "--mavlink")
        put("mavlink.address", args.mavlink, "--mavlink")
    put("mavlink.source_system", args.sysid, "--sysid")
    put("mavlink.tlog", args.tlog, "--tlog")
    if args.gains:
        out.update(gain_overrides(args.gains))
    return out


def gain_overrides(path: str) -> dict[str, Override]:
    """A gains file (``rov-hil tune``'s gains.toml): ``[controller.<law>]`` tables only,
    each key an override of the vehicle file's, checked as the file is."""
    from controller.config.loader import load_toml

    table = load_toml(Path(path))
    out: dict[str, Override] = {}
    for top, sub in table.items():
        if top != "controller" or not isinstance(sub, dict):
            raise ConfigError(path, top, "a gains file holds [controller.<law>] tables only")
        for law, gains in sub.items():
            if not isinstance(gains, dict):
                raise ConfigError(path, f"controller.{law}", "expected a table of gains")
            for key, value in gains.items():
                out[f"controller.{law}.{key}"] = Override(value, path)
    return out


def load(args: argparse.Namespace) -> SystemConfig:
    return load_system_config(args.config, overrides(args))


def _cmd_check(args: argparse.Namespace) -> int:
    cfg = load(args)
    rec = cfg.records
    records = f"records in {rec.directory}/<UTC time>/" if rec.directory else "no records"
    print(f"{args.config}: OK — {cfg.vehicle.name}, {len(cfg.vehicle.thrusters)} thrusters, "
          f"controller {cfg.controller.kind.value} at {cfg.service.rate_hz:g} Hz, serial "
          f"{cfg.serial.url} @ {cfg.serial.baudrate} Bd, CAN {cfg.can.interface}:"
          f"{cfg.can.channel} @ {cfg.can.bitrate} bit/s, {records}")  # fmt: skip
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from controller.guidance.mission import load_mission
    from controller.service.logging_bus import LoggingBus
    from controller.service.loop import RECORD_COLUMNS, RECORD_UNITS, ControlService
    from controller.service.realtime import (
        HelperTuning,
        MonotonicClock,
        TuningReport,
        merge,
        release_cpu_latency,
        restore_helper_threads,
        tune_helpers_below,
        tune_process,
    )
    from controller.service.records import (
        CanTrafficLog,
        RunRecorder,
        make_run_recorder,
        new_run_dir,
    )
    from controller.service.systemd import SdNotifier
    from firmware_iface.can_link import CanLink
    from firmware_iface.serial_link import SerialLink

    cfg = load(args)
    mission = load_mission(args.mission) if args.mission else None
    clock = MonotonicClock()
    recorder: RunRecorder | None = None
    can_log: CanTrafficLog | None = None
    if cfg.records.directory:
        run_dir = new_run_dir(Path(cfg.records.directory))
        if cfg.mavlink.enabled and not cfg.mavlink.tlog:  # the tlog goes with the record
            tlog = str(run_dir / "vehicle.tlog")
            cfg = dataclasses.replace(cfg, mavlink=dataclasses.replace(cfg.mavlink, tlog=tlog))
        recorder = make_run_recorder(cfg.records.writer, run_dir / "run.csv", RECORD_COLUMNS,
                                     units=RECORD_UNITS, ring_rows=cfg.records.ring_rows,
                                     flush_period_s=cfg.records.flush_period_s)  # fmt: skip
        recorder.start()
        log.info("run record: %s", recorder.path)
        if cfg.records.can_log is not CanLogFormat.NONE:
            can_log = CanTrafficLog(run_dir / f"can.{cfg.records.can_log.value}")
            can_log.start()
            log.info("CAN log: %s", can_log.path)
    board = SerialLink(cfg.serial.url, cfg.serial.baudrate)
    try:
        bus = can.Bus(interface=cfg.can.interface, channel=cfg.can.channel,
                      bitrate=cfg.can.bitrate)  # fmt: skip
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
    if mission is not None:
        _fly_mission(service, mission, args.mission, stop)
    service.warm_up()  # the kernels compiled before the heap is frozen and locked
    proc = tune_process(cfg.service.lock_memory, cfg.service.cpu_latency_us)
    if proc.refused:
        log.warning("real-time: %s; the service runs on without (docs/service.md)", proc.detail)
    log.info("control service %s: %s, %s at %g Hz, serial %s @ %d Bd, CAN %s:%s", version(),
             cfg.vehicle.name, cfg.controller.kind.value, cfg.service.rate_hz, cfg.serial.url,
             cfg.serial.baudrate, cfg.can.interface, cfg.can.channel)  # fmt: skip
    helpers = HelperTuning(0, (), "")

    def on_start(rep: TuningReport) -> None:
        nonlocal helpers
        log.info("real-time: %s", merge(rep, proc).describe())
        # the loop got SCHED_FIFO: the threads that share its GIL (the record's and the CAN
        # log's writers, the MAVLink port) just below it, above the machine's other work,
        # as the systemd unit's CPUSchedulingPolicy does (the GIL has no priority
        # inheritance: docs/service.md); those already there are left
        helpers = tune_helpers_below(rep.sched_fifo_priority, (threading.current_thread(),))
        if helpers.refused:
            log.warning("real-time: %s; the service runs on without", helpers.describe())
        elif helpers.saved:
            log.info("real-time: %s", helpers.describe())

    try:
        service.run(stop, duration_s=args.duration, on_start=on_start)
    finally:
        restore_helper_threads(helpers)
        release_cpu_latency()
        if bridge is not None:
            bridge.close()
        f = service.stats.snapshot()
        log.info("loop figures: %s", f.as_dict())
        if recorder is not None:  # beside the record: what a run's summary reads
            with contextlib.suppress(OSError):
                (recorder.path.parent / "loop.json").write_text(
                    json.dumps(f.as_dict(), indent=1) + "\n")
        link.shutdown()
        board.close()
        if recorder is not None:
            recorder.close()
        if can_log is not None:
            can_log.close()
    return 0


def _fly_mission(service: Any, mission: Any, path: str, stop: threading.Event) -> None:
    """Arm ``mission.arm_at_s`` after start into its mode, then follow its reference: the
    same requests a ground station makes."""
    from controller.guidance.mission import make_reference
    from controller.supervision.modes import VehicleMode

    def fly() -> None:
        if stop.wait(mission.arm_at_s):
            return
        mode = VehicleMode(mission.mode.value)
        last_reason = ""
        while not stop.is_set():  # a refused arm is asked again every second, as a pilot would
            t_arm = service.clock.now()
            try:
                res = service.request_arm(mode).result(timeout=5.0)
            except Exception as exc:  # the loop stopped, or its queue is full
                log.warning("mission %s: arm into %s not taken: %s", path, mode.name, exc)
                return
            if res.accepted:
                log.info("mission %s: arm into %s: %s", path, mode.name, res.reason)
                ref = make_reference(mission, t_arm)
                if ref is not None and mode is VehicleMode.TRACK:
                    service.set_reference(ref)
                return
            if res.reason != last_reason:
                last_reason = res.reason
                log.warning("mission %s: %s; asking again every %g s", path, res.reason,
                            MISSION_ARM_RETRY_S)  # fmt: skip
            if stop.wait(MISSION_ARM_RETRY_S):
                return

    threading.Thread(target=fly, name="mission", daemon=True).start()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rov-controller", description=__doc__, epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, helptext, desc, fn in (
        ("run", "run the control loop",
         "Run the control loop until SIGINT/SIGTERM or --duration: neutral commands are "
         "sent before it exits.", _cmd_run),
        ("check-config", "check the configuration and the options, then exit",
         "Parse the configuration file with the options applied, print a one-line summary "
         "and exit 0, or print what is wrong (file, key, reason) and exit 2.", _cmd_check),
    ):  # fmt: skip
        p = sub.add_parser(name, help=helptext, description=desc, epilog=EXAMPLES,
                           formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
        p.add_argument("--config", default=str(DEFAULT_VEHICLE_CONFIG), metavar="FILE",
                       help="vehicle TOML (default: the shipped config/ariana-i.toml)")  # fmt: skip
        p.add_argument("--serial", metavar="URL", help="pyserial URL or device of the sensor "
                       "board ([serial] url)")  # fmt: skip
        p.add_argument("--baud", type=int, metavar="BD",
                       help="serial baud rate ([serial] baudrate)")  # fmt: skip
        p.add_argument("--can", metavar="IFACE:CHANNEL", help="python-can interface and channel, "
                       "e.g. socketcan:can0 ([can] interface, channel)")  # fmt: skip
        p.add_argument("--bitrate", type=int, metavar="BIT_S", help="CAN bit rate, bit/s "
                       "([can] bitrate)")  # fmt: skip
        p.add_argument("--rate", type=float, metavar="HZ", help="control rate, Hz "
                       "([service] rate_hz)")  # fmt: skip
        p.add_argument("--record", metavar="DIR", help="write each run's record into a new "
                       "DIR/<UTC time>/ ([records] directory)")  # fmt: skip
        p.add_argument("--can-log", choices=[f.value for f in CanLogFormat if f.value],
                       help="also log the CAN traffic into the run folder, as can.asc or "
                       "can.log (candump) ([records] can_log)")  # fmt: skip
        p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
        p.add_argument("--mission", metavar="FILE", help="arm and fly a mission file "
                       "(arm time, mode, reference; docs/service.md)")  # fmt: skip
        p.add_argument("--gains", metavar="FILE", help="override [controller.<law>] gains "
                       "with a gains file (rov-hil tune's gains.toml)")  # fmt: skip
        p.add_argument("--mavlink", metavar="ADDR", help="ground-station link, e.g. "
                       "udpout:127.0.0.1:14550 or udpin:0.0.0.0:14550 ([mavlink] address; "
                       "turns it on)")  # fmt: skip
        p.add_argument("--sysid", type=int, metavar="N", help="MAVLink system id "
                       "([mavlink] source_system)")  # fmt: skip
        p.add_argument("--tlog", metavar="FILE", help="the vehicle's own MAVLink log "
                       "([mavlink] tlog; default: vehicle.tlog in the run folder with "
                       "--record)")  # fmt: skip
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
        if args.duration is not None and not args.duration > 0.0:
            raise ConfigError("command line --duration", "", f"must be > 0 s (got {args.duration})")
        return int(args.func(args))
    except ConfigError as exc:
        print(f"rov-controller: configuration error: {exc}", file=sys.stderr)
        return 2
    except LinkError as exc:
        print(f"rov-controller: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
