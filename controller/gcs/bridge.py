"""MAVLink 2 bridge between the control service and a ground station (QGC, MAVProxy).

The service looks like an ArduSub vehicle where the conventions fit (docs/mavlink.md):
MAV_TYPE_SUBMARINE, MAV_AUTOPILOT_ARDUPILOTMEGA, ArduSub custom modes, MANUAL_CONTROL
axes and buttons, a GCS heartbeat failsafe, MAVLink 2 signing.

:class:`MavlinkBridge` composes the two sides of one boundary
(:mod:`controller.gcs.channel`):

* in the service's process, :class:`~controller.gcs.port.LoopPort`: the cycle and event
  hooks (the only code on the loop's thread) and a port thread serving requests;
* the bridge proper, :class:`~controller.gcs.core.GcsCore` (link, signing, telemetry,
  commands, parameters, missions, FTP, the GCS watch): in its own process by default
  (``[mavlink] separate_process``), so that what arrives on the network, a flood
  included, is parsed on another interpreter's time and GIL; or in a thread.

Either way they share only the snapshot (shared memory), a pipe of typed messages and a
block of counters.

    with MavlinkBridge(service, cfg.mavlink):   # start(): link, hooks, process/thread
        service.run(stop)                       # close(): POWEROFF heartbeat, hooks removed
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import sys
import threading
import time
from collections.abc import Callable, Iterator
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as dist_version
from types import TracebackType
from typing import Any

from controller.config.gcs import (
    MavlinkConfig,
    SigningKeyError,
    key_file_is_private,
    load_signing_key,
)
from controller.gcs.channel import BridgeCounters, Ready, StartFailed, StatusBlock
from controller.gcs.core import CoreSetup, GcsCore, run_core_process, run_core_thread
from controller.gcs.link import LinkError as GcsLinkError
from controller.gcs.params import GainTable, gain_specs
from controller.gcs.port import HOOK_WINDOW, HookStats, LoopPort
from controller.gcs.snapshot import LAW_SIGNALS, SharedSnapshot
from controller.gcs.telemetry import PERIODIC
from controller.service.loop import ControlService
from firmware_iface.errors import LinkError

__all__ = [
    "HOOK_WINDOW",
    "BridgeCounters",
    "HookStats",
    "MavlinkBridge",
    "MavlinkLinkError",
    "SigningKeyError",
]

log = logging.getLogger("rov.gcs")

#: How long start() waits for the bridge process to open its link, s.
START_TIMEOUT_S = 60.0
#: How long close() waits for the bridge to stop before it is terminated, s.
STOP_TIMEOUT_S = 3.0


class MavlinkLinkError(LinkError, OSError):
    """The MAVLink connection named in the config cannot be opened (a transport error of
    :mod:`firmware_iface`'s hierarchy, so the command lines report it as one)."""


@contextlib.contextmanager
def _no_main_module() -> Iterator[None]:
    """Start a spawned process without it importing the parent's ``__main__``.

    multiprocessing's spawn re-imports the main module in the child (to find what was
    defined there); the bridge's child needs nothing from it, and a script that starts a
    bridge without an ``if __name__ == "__main__"`` guard would start a second one there.
    With neither ``__spec__`` nor ``__file__`` on ``__main__`` the child skips that step.
    """
    main = sys.modules["__main__"]
    spec = getattr(main, "__spec__", None)
    has_file = hasattr(main, "__file__")
    path = getattr(main, "__file__", None)
    try:
        main.__spec__ = None
        if has_file:
            del main.__file__
        yield
    finally:
        main.__spec__ = spec
        if has_file:
            main.__file__ = path


def _version() -> tuple[int, int, int]:
    try:
        parts = [int(x) for x in dist_version("ariana-rov").split(".")[:3]]
    except (PackageNotFoundError, ValueError):
        parts = [0, 0, 0]
    parts += [0] * (3 - len(parts))
    return parts[0], parts[1], parts[2]


class MavlinkBridge:
    """Telemetry to and commands from a ground station, for one :class:`ControlService`.

    Args:
        service: the running (or about to run) control service.
        cfg: the ``[mavlink]`` table.
        clock: monotonic clock of the bridge (s): telemetry schedule, GCS timeout,
            request deadlines and snapshot age. Injected for tests (the bridge then runs
            in a thread: another process cannot share an injected clock); the loop's own
            clock may be a simulated one.

    Raises:
        SigningKeyError: the signing key file is missing or unusable.
    """

    def __init__(
        self,
        service: ControlService,
        cfg: MavlinkConfig,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.service = service
        self.cfg = cfg
        self.clock = clock
        self._key: bytes | None = None
        if cfg.signing:
            self._key = load_signing_key(cfg.signing_key_file)
            if not key_file_is_private(cfg.signing_key_file):
                log.warning("signing key file %s is readable by others: chmod 600 it",
                            cfg.signing_key_file)  # fmt: skip
        self.gains = GainTable(service.pipeline.law, cfg.param_range_factor)
        self.in_process = cfg.separate_process and clock is time.monotonic
        self._port: LoopPort | None = None
        self._shared: SharedSnapshot | None = None
        self._status: StatusBlock | None = None
        self._proc: Any = None
        self._thread: threading.Thread | None = None
        self._stop: Any = None
        self._ready: Ready | None = None
        self._started = False
        self._closed = False

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> MavlinkBridge:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _setup(self) -> CoreSetup:
        svc = self.service
        vehicle = svc.cfg.vehicle
        sig = svc.pipeline.law.signals
        names = tuple(name for name, _ in LAW_SIGNALS if name in sig or name == "tau_bar")
        specs = gain_specs(self.gains)
        values = tuple((p.name, self.gains.value(p)) for p in self.gains.params)
        return CoreSetup(
            cfg=self.cfg,
            n_thrusters=len(vehicle.thrusters),
            max_rps=tuple(t.max_speed_rps for t in vehicle.thrusters),
            min_rps=tuple(t.min_speed_rps for t in vehicle.thrusters),
            law_signals=names,
            gains=specs,
            gain_values=values,
            key=self._key,
            version=_version(),
            log_level=logging.getLogger().getEffectiveLevel(),
        )

    def start(self) -> None:
        """Open the link, start the bridge, hook into the service (idempotent).

        Does nothing when ``cfg.enabled`` is false. Raises :class:`MavlinkLinkError` when
        the connection cannot be opened.
        """
        if self._started:
            return
        if self._closed:
            raise RuntimeError("a closed MavlinkBridge cannot be started again")
        cfg = self.cfg
        if not cfg.enabled:
            log.info("MAVLink disabled ([mavlink] enabled = false)")
            self._started = True
            return
        ctx = mp.get_context("spawn")
        n = len(self.service.cfg.vehicle.thrusters)
        self._shared = SharedSnapshot.create(n, ctx)
        self._status = StatusBlock.create()
        here, there = ctx.Pipe(duplex=True)
        setup = self._setup()
        try:
            if self.in_process:
                self._ready = self._start_process(ctx, setup, there, here)
            else:
                self._ready = self._start_thread(setup, there)
        except MavlinkLinkError:
            self._release()
            raise
        # the hook copies at the fastest rate a ground station may ask for (50 Hz): every
        # message carries a cycle at most 20 ms old, and a 20 Hz ATTITUDE a new one each time
        self._port = LoopPort(self.service, self._shared, here, self.gains,
                              1.0 / max(p.max_hz for p in PERIODIC), self.clock)  # fmt: skip
        self._port.attach()
        self._started = True
        log.info(
            "MAVLink: %s as system %d component %d, GCS system %d, signing %s, bridge in %s",
            cfg.address, cfg.source_system, cfg.source_component, cfg.gcs_system_id,
            "on" if self._key is not None else (
                "off (unsigned commands accepted)" if cfg.allow_unsigned_when_no_key
                else "off (telemetry only)"),
            "its own process" if self.in_process else "a thread",
        )  # fmt: skip

    def _start_process(self, ctx: Any, setup: CoreSetup, there: Any, here: Any) -> Ready:
        assert self._shared is not None and self._status is not None
        self._stop = ctx.Event()
        self._proc = ctx.Process(
            target=run_core_process, name="rov-mavlink", daemon=True,
            args=(setup, self._shared.handle(), there, self._status.name, self._stop),
        )  # fmt: skip
        with _no_main_module():
            self._proc.start()
        there.close()
        t_end = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < t_end:
            if here.poll(0.05):
                try:
                    msg = here.recv()
                except EOFError:
                    break
                if isinstance(msg, Ready):
                    return msg
                if isinstance(msg, StartFailed):
                    self._proc.join(5.0)
                    raise MavlinkLinkError(f"MAVLink: {msg.text}")
            elif not self._proc.is_alive():
                break
        self._terminate()
        raise MavlinkLinkError("MAVLink: the bridge process did not start "
                               f"(exit code {self._proc.exitcode})")  # fmt: skip

    def _start_thread(self, setup: CoreSetup, there: Any) -> Ready:
        assert self._shared is not None and self._status is not None
        core = GcsCore(setup, self._shared, there, self._status, self.clock)
        try:
            ready = core.open()
        except GcsLinkError as exc:
            raise MavlinkLinkError(f"MAVLink: {exc}") from None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=run_core_thread, args=(core, self._stop),
                                        name="mavlink", daemon=True)  # fmt: skip
        self._thread.start()
        return ready

    def _terminate(self) -> None:
        if self._proc is not None and self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(2.0)

    def close(self) -> None:
        """Stop the bridge (a last HEARTBEAT says POWEROFF), unhook; idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._port is not None:
            self._port.closing()
        if self._stop is not None:
            self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=STOP_TIMEOUT_S)
        if self._proc is not None:
            self._proc.join(STOP_TIMEOUT_S)
            self._terminate()
        if self._port is not None:
            self._port.detach()
        self._release()

    def _release(self) -> None:
        if self._port is not None:
            with contextlib.suppress(OSError):
                self._port.conn.close()
        if self._shared is not None:
            self._shared.close()
        # the status block stays readable after close (counters of the run)
        if self._status is not None:
            self._final = self._status.counters
            self._final_connected = bool(self._status.value("gcs_connected"))
            self._status.close()
            self._status = None

    # ------------------------------------------------------------------ status

    @property
    def counters(self) -> BridgeCounters:
        """What the bridge received, sent and refused (a copy, refreshed at every wake-up of
        the bridge)."""
        if self._status is not None:
            return self._status.counters
        return getattr(self, "_final", BridgeCounters())

    @property
    def gcs_connected(self) -> bool:
        """A GCS heartbeat was seen and the link is not lost."""
        if self._status is not None:
            return bool(self._status.value("gcs_connected"))
        return bool(getattr(self, "_final_connected", False))

    @property
    def peer_count(self) -> int:
        """Sources of a valid packet within ``peer_timeout_s`` (udpin: destinations)."""
        if self._status is not None:
            return self._status.value("peers")
        return 0

    @property
    def local_address(self) -> tuple[str, int] | None:
        """Our end of a UDP link (host, port), or None (not started, not UDP)."""
        r = self._ready
        if r is None or not r.local_port:
            return None
        return r.local_host, r.local_port

    @property
    def port(self) -> LoopPort | None:
        """The service's end of the boundary (its hooks), once started."""
        return self._port

    @property
    def hook_stats(self) -> HookStats:
        if self._port is None:
            return HookStats(0, 0, 0, 0.0, 0.0, 0.0, 0.0)
        return self._port.hook_stats

    @property
    def hooked(self) -> bool:
        """The cycle hook is in the service's hooks."""
        return self._port is not None and self._port.hooked

    @property
    def pid(self) -> int | None:
        """The bridge process's id (None in a thread, or not started)."""
        return None if self._proc is None else int(self._proc.pid)

    @property
    def alive(self) -> bool:
        """The bridge (process or thread) and the port are running."""
        core = (self._proc is not None and self._proc.is_alive()) or (
            self._thread is not None and self._thread.is_alive()
        )
        return core and self._port is not None and self._port.alive
