"""The loop, its links, failsafe triggers, pilot scaling and records (``[service]``,
``[serial]``, ``[can]``, ``[failsafe]``, ``[pilot]``, ``[records]``).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from controller.config.loader import ConfigValueError, bounded

Vec6 = tuple[float, ...]

#: The stall timeout is at least this many control periods (a late cycle is no stall).
STALL_PERIODS = 3

@dataclass(frozen=True)
class ServiceConfig:
    """The fixed-rate loop (docs/service.md)."""

    rate_hz: float = bounded(200.0, ge=10.0, le=2000.0)  # control rate, Hz
    # the loop's thread asks for SCHED_FIFO at this priority (0: stay SCHED_OTHER) and for
    # these CPUs (empty: any); without the privilege it runs on with one warning
    fifo_priority: int = bounded(20, ge=0, le=99)
    cpu_affinity: tuple[int, ...] = bounded((), ge=0, le=1023)
    lock_memory: bool = True  # mlockall(): no page of the service is ever paged out
    # while it runs the service holds every idle CPU within this wake-up latency (the
    # kernel's PM QoS, /dev/cpu_dma_latency; 0: idle CPUs poll, never halt), µs; -1: not
    # asked. On this project's 2-vCPU VMs 0 made a cycle 30-40 % cheaper but tripled the
    # host's stops of the vCPUs, and more deadlines were missed: off unless measured on
    # the vehicle's computer (docs/service.md, "Idle CPUs")
    cpu_latency_us: int = bounded(-1, ge=-1, le=100_000)
    # the stall watchdog sends neutral commands when no cycle completed for this long, s
    stall_timeout_s: float = bounded(0.1, gt=0.0, le=5.0)
    # the loop sleeps to this long before each deadline and spins the rest: a wake-up from
    # sleep is 40-150 µs late here, a spin is not; it costs spin_us × rate_hz of one core
    # (3 % at 200 Hz); 0: sleep to the deadline, µs
    spin_us: float = bounded(150.0, ge=0.0, le=1000.0)
    # the loop sleeps on one thread per CPU it may run on (cpu_affinity, else all), each
    # pinned to its CPU, and the first awake runs the cycle: a timer fires on the CPU that
    # armed it, and a virtual machine's host stops a vCPU for milliseconds (docs/service.md)
    wake_on_every_cpu: bool = True
    status_log_period_s: float = bounded(10.0, gt=0.0)  # one INFO line of loop figures, s
    capture_surface_pressure: bool = True  # average pressure over the first cycles as P_surface

    def __post_init__(self) -> None:
        # the watchdog looks every stall_timeout/4 for a completed cycle: a timeout of a few
        # periods fires on one late cycle (--rate 10 with 0.1 s sent disarmed frames among
        # armed ones)
        if self.spin_us * 1e-6 > 0.5 / self.rate_hz:
            raise ConfigValueError(
                "spin_us",
                f"{self.spin_us:g} µs is more than half a control period at service.rate_hz = "
                f"{self.rate_hz:g} Hz ({0.5e6 / self.rate_hz:g} µs): the loop would spin "
                "more than it sleeps",
            )
        need = STALL_PERIODS / self.rate_hz
        if self.stall_timeout_s < need:
            raise ConfigValueError(
                "stall_timeout_s",
                f"{self.stall_timeout_s:g} s is shorter than {STALL_PERIODS} control periods at "
                f"service.rate_hz = {self.rate_hz:g} Hz ({need:g} s): one late cycle would "
                "count as a stalled loop",
            )


@dataclass(frozen=True)
class SerialConfig:
    """The sensor board's link (docs/protocol.md §1)."""

    url: str = "/dev/ttyUSB0"  # pyserial URL: a device, a pty path, loop://, socket://h:p
    baudrate: int = bounded(921_600, gt=0)  # Bd, 8N1 (< 921 600: the reduced rate profile)
    # a board clock step beyond this between frames, against the host's clock (a reset, a
    # jump), re-syncs the clock mapping; one frame is dropped (docs/protocol.md §1.11), s
    board_clock_jump_s: float = bounded(0.5, ge=0.05, le=60.0)


@dataclass(frozen=True)
class CanConfig:
    """The thruster drivers' bus (docs/protocol.md §2), opened through python-can."""

    interface: str = "socketcan"  # python-can interface name: socketcan, virtual, pcan, ...
    channel: str = "can0"
    bitrate: int = bounded(500_000, gt=0)  # bit/s
    send_timeout_s: float = bounded(0.002, gt=0.0, le=0.1)  # per frame


class FailsafeAction(enum.Enum):
    """What a failsafe does while armed, chosen per failsafe as ArduSub's FS_* parameters do.

    The action applies in the modes that use the failsafe's input (a lost depth sensor does
    nothing to MANUAL but warn); a mode change it asks for that is refused disarms.
    """

    WARN = "warn"  # the event and a STATUSTEXT; nothing else
    NEUTRAL = "neutral"  # every thruster at zero while it lasts; the vehicle stays armed
    ASCEND = "ascend"  # an upward heave force while it lasts, the pilot cannot dive
    HOLD = "hold"  # DEPTH_HOLD at the current depth (ArduSub's "depth hold")
    SURFACE = "surface"  # enter SURFACE: ascend to 0 m at the setpoint speed, level
    DISARM = "disarm"


_W, _N, _A = FailsafeAction.WARN, FailsafeAction.NEUTRAL, FailsafeAction.ASCEND
_H, _S, _D = FailsafeAction.HOLD, FailsafeAction.SURFACE, FailsafeAction.DISARM
#: The actions each failsafe may take: none that needs what the failsafe has lost (a lost
#: depth cannot hold depth), none that needs what it cannot do (a bus that refuses frames
#: cannot make the thrusters neutral).
FAILSAFE_ACTIONS_ALLOWED: dict[str, frozenset[FailsafeAction]] = {
    "board_link": frozenset({_W, _N, _D}),
    "depth": frozenset({_W, _N, _A, _D}),
    "attitude": frozenset({_W, _N, _D}),
    "heading": frozenset({_W, _N, _H, _S, _D}),
    "position": frozenset({_W, _N, _H, _S, _D}),
    "accel": frozenset({_W, _N, _H, _S, _D}),
    "driver": frozenset({_W, _N, _H, _S, _D}),
    "can_send": frozenset({_W, _D}),
    "max_depth": frozenset({_W, _A, _S, _D}),
    "gcs_link": frozenset({_W, _N, _H, _S, _D}),
    # another node commands the thrusters: nothing that needs them to obey this service
    "foreign_commander": frozenset({_W, _N, _D}),
}


@dataclass(frozen=True)
class FailsafeActionsConfig:
    """``[failsafe.actions]``: one action per failsafe (docs/service.md has the table)."""

    board_link: FailsafeAction = FailsafeAction.NEUTRAL  # serial port down / no valid frame
    depth: FailsafeAction = FailsafeAction.NEUTRAL  # depth estimate invalid
    attitude: FailsafeAction = FailsafeAction.NEUTRAL  # roll/pitch estimate invalid
    heading: FailsafeAction = FailsafeAction.WARN  # yaw invalid (yaw itself goes neutral)
    position: FailsafeAction = FailsafeAction.WARN  # x/y invalid (x, y go neutral)
    accel: FailsafeAction = FailsafeAction.WARN  # depth rate from pressure only
    driver: FailsafeAction = FailsafeAction.WARN  # a driver silent or faulted: reallocated
    can_send: FailsafeAction = FailsafeAction.WARN  # command frames not sent
    max_depth: FailsafeAction = FailsafeAction.ASCEND  # deeper than max_depth_m
    gcs_link: FailsafeAction = FailsafeAction.HOLD  # no ground-station heartbeat
    # another node sends thruster commands: the drivers take its frames and reject ours as
    # repeats, so no closed loop or mode change of ours can be trusted; disarm (ARM = 0 on
    # every frame: each driver that accepts one stops) and refuse arming while it lasts
    foreign_commander: FailsafeAction = FailsafeAction.DISARM

    def __post_init__(self) -> None:
        for name, allowed in FAILSAFE_ACTIONS_ALLOWED.items():
            a = getattr(self, name)
            if a not in allowed:
                ok = ", ".join(sorted(x.value for x in allowed))
                raise ConfigValueError(name, f"{a.value!r} is not an action of {name} ({ok})")

    def action(self, name: str) -> FailsafeAction:
        """The action configured for failsafe ``name`` (its value, e.g. ``"depth"``)."""
        action: FailsafeAction = getattr(self, name)
        return action


@dataclass(frozen=True)
class FailsafeConfig:
    """Triggers and actions of the failsafes (docs/service.md has the table)."""

    driver_timeout_s: float = bounded(0.25, gt=0.0)  # no counted status from a driver this long
    # a driver's reported speed against the commanded one through the rotor's lag
    # (time_constant_s): a departure beyond tolerance_rps + tolerance_frac × |expected| for
    # fault_after_s is a speed fault (docs/protocol.md §2.8)
    driver_speed_tolerance_rps: float = bounded(3.0, gt=0.0)  # rev/s
    driver_speed_tolerance_frac: float = bounded(0.25, ge=0.0, le=1.0)
    driver_speed_fault_after_s: float = bounded(0.2, gt=0.0)  # s
    max_depth_m: float = bounded(100.0, gt=0.0)  # deeper than this: ascend override
    max_depth_hysteresis_m: float = bounded(0.5, ge=0.0)  # clears this far above max_depth_m
    ascend_force_N: float = bounded(60.0, gt=0.0)  # upward body heave force while too deep
    clear_after_s: float = bounded(0.5, ge=0.0)  # a cleared trigger must stay clear this long
    pilot_input_timeout_s: float = bounded(0.5, gt=0.0)  # pilot share goes to zero after this
    actions: FailsafeActionsConfig = field(default_factory=FailsafeActionsConfig)


@dataclass(frozen=True)
class PilotConfig:
    """Pilot inputs in [-1, 1] per body DOF become forces: input × max_wrench."""

    max_wrench: Vec6 = bounded((60.0, 60.0, 80.0, 10.0, 10.0, 20.0), length=6, gt=0.0)  # N, N·m


class CanLogFormat(enum.Enum):
    """The CAN log's format (python-can's writers): none, Vector ASC, candump."""

    NONE = ""
    ASC = "asc"  # can.asc
    CANDUMP = "log"  # can.log (candump -L)


class RecordWriter(enum.Enum):
    """Where the run record's rows are formatted and written."""

    PROCESS = "process"  # a process of its own (controller.service.record_writer): no GIL
    THREAD = "thread"  # a thread of the service's process (holds the GIL while it formats)


@dataclass(frozen=True)
class RecordsConfig:
    """Run record and CAN log (written by a background thread or process, never by the
    loop)."""

    # "" disables the records; else a folder: each run writes a new DIR/<UTC time>/ holding
    # run.csv (and the CAN log), never overwriting a previous run's
    directory: str = ""
    can_log: CanLogFormat = CanLogFormat.NONE  # the CAN log's format in the run folder
    flush_period_s: float = bounded(0.5, gt=0.0)
    ring_rows: int = bounded(8192, ge=64)  # rows buffered between the loop and the writer
    # the rows are formatted in a process of their own ("process", off the loop's GIL) or
    # in a thread of the service ("thread")
    writer: RecordWriter = RecordWriter.PROCESS

    def __post_init__(self) -> None:
        if self.can_log is not CanLogFormat.NONE and not self.directory:
            raise ConfigValueError("can_log", "needs a records directory to write into")
