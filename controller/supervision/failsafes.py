"""Failsafes: each declared once (:data:`FAILSAFES`), raised at once, cleared only after it
stayed clear.

A :class:`FailsafeSpec` says what a failsafe watches (the sensor input it concerns, if
any), how loud it is, whether it blocks arming, and whether it lasts or is a one-cycle
event. What it *does* is an action chosen per failsafe in ``[failsafe.actions]``
(:class:`controller.config.FailsafeAction`: warn, neutral, ascend, hold, surface, disarm),
applied by the service in the modes that use the failsafe's input (:func:`action_in`).

The service evaluates every trigger each cycle and calls :meth:`FailsafeMonitor.observe`;
the monitor turns those observations into activations and clearings (with a hold-off of
``clear_after_s`` before clearing, so a flickering input does not toggle the vehicle), and
into :class:`FailsafeEvent` records for the log and for STATUSTEXT.
"""

from __future__ import annotations

import enum
import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from controller.config import FailsafeAction, FailsafeActionsConfig
from controller.supervision.modes import MODES, Input, VehicleMode

log = logging.getLogger("rov.supervision")


class Failsafe(enum.Enum):
    """Every failsafe the service knows (value: the name used in logs and telemetry)."""

    BOARD_LINK = "board_link"  # serial port down or no valid board frame for a while
    DEPTH = "depth"  # depth estimate invalid: pressure stale or out of range
    ATTITUDE = "attitude"  # roll/pitch estimate invalid
    HEADING = "heading"  # yaw estimate invalid
    POSITION = "position"  # the position source was seen and is now stale
    ACCEL = "accel"  # the accelerometer was seen and is now lost: depth rate from pressure only
    DRIVER = "driver"  # a thruster driver silent or faulted
    CAN_SEND = "can_send"  # command frames could not be sent
    MAX_DEPTH = "max_depth"  # deeper than the configured maximum
    NON_FINITE = "non_finite"  # NaN/inf on the control path: neutral this cycle
    SINGULAR = "singular"  # pitch at ±90°: J(η) singular
    LOOP_STALL = "loop_stall"  # the loop missed its stall deadline (stall watchdog acted)
    GCS_LINK = "gcs_link"  # no ground-station heartbeat for the configured timeout
    FOREIGN_COMMANDER = "foreign_commander"  # another node commands the thrusters


class Severity(enum.IntEnum):
    """MAVLink MAV_SEVERITY values."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6


@dataclass(frozen=True)
class FailsafeSpec:
    """One failsafe, declared once."""

    failsafe: Failsafe
    watches: Input | None  # the sensor input it concerns; None: every mode that closes a loop
    any_mode: bool  # its action applies in every armed mode (not only those using its input)
    severity: Severity  # of the event that raises it
    blocks_arming: bool  # arming and mode changes are refused while it is active
    lasting: bool  # False: a one-cycle event (NON_FINITE …), no state, no action of its own
    configurable: bool  # its action is chosen in [failsafe.actions]


_C, _W = Severity.CRITICAL, Severity.WARNING
#: Every failsafe, declared once.
FAILSAFES: dict[Failsafe, FailsafeSpec] = {
    s.failsafe: s
    for s in (
        FailsafeSpec(Failsafe.BOARD_LINK, None, False, _C, True, True, True),
        FailsafeSpec(Failsafe.DEPTH, Input.DEPTH, False, _C, True, True, True),
        FailsafeSpec(Failsafe.ATTITUDE, Input.ATTITUDE, False, _C, True, True, True),
        FailsafeSpec(Failsafe.HEADING, Input.HEADING, False, _W, True, True, True),
        FailsafeSpec(Failsafe.POSITION, Input.POSITION, False, _W, False, True, True),
        FailsafeSpec(Failsafe.ACCEL, Input.DEPTH, False, _W, False, True, True),
        FailsafeSpec(Failsafe.DRIVER, None, True, _C, True, True, True),
        FailsafeSpec(Failsafe.CAN_SEND, None, True, _W, True, True, True),
        FailsafeSpec(Failsafe.MAX_DEPTH, None, True, _C, True, True, True),
        FailsafeSpec(Failsafe.NON_FINITE, None, True, _C, False, False, False),
        FailsafeSpec(Failsafe.SINGULAR, None, True, _C, False, False, False),
        FailsafeSpec(Failsafe.LOOP_STALL, None, True, _C, False, False, False),
        FailsafeSpec(Failsafe.GCS_LINK, None, True, _C, True, True, True),
        FailsafeSpec(Failsafe.FOREIGN_COMMANDER, None, True, _C, True, True, True),
    )
}  # fmt: skip


def action_in(
    fs: Failsafe, mode: VehicleMode, actions: FailsafeActionsConfig
) -> FailsafeAction:
    """What ``fs`` does in ``mode``: its configured action where the mode uses what the
    failsafe watches, WARN elsewhere (and in DISARMED)."""
    spec = FAILSAFES[fs]
    ms = MODES[mode]
    if not spec.configurable or not ms.allows_arming:
        return FailsafeAction.WARN
    if spec.any_mode:
        applies = True
    elif spec.watches is None:
        applies = ms.closes_loops
    else:
        applies = spec.watches in ms.uses
    return actions.action(fs.value) if applies else FailsafeAction.WARN


@dataclass(frozen=True)
class FailsafeEvent:
    """A failsafe raised (``active``) or cleared, with a one-line text."""

    t: float
    failsafe: Failsafe
    active: bool
    text: str
    severity: Severity


class FailsafeMonitor:
    """Active failsafes with their start times; bounded event history."""

    def __init__(self, clear_after_s: float, max_events: int = 512) -> None:
        self.clear_after_s = clear_after_s
        self.active: dict[Failsafe, float] = {}  # failsafe -> time raised
        self.detail: dict[Failsafe, str] = {}
        self._clear_since: dict[Failsafe, float] = {}
        self.events: deque[FailsafeEvent] = deque(maxlen=max_events)
        self._pending: deque[FailsafeEvent] = deque(maxlen=max_events)
        self.counts: dict[Failsafe, int] = dict.fromkeys(Failsafe, 0)
        #: lasting failsafes raised since the service last took them (:meth:`take_raised`)
        self._raised: list[Failsafe] = []
        #: what a failsafe does now ("" for nothing), appended to the text it is raised with
        self.action_text: Callable[[Failsafe], str] | None = None

    def observe(
        self, t: float, fs: Failsafe, triggered: bool, detail: str | Callable[[], str] = ""
    ) -> None:
        """The trigger of ``fs`` is (not) met at ``t``: raise at once, clear after the hold-off.

        ``detail`` may be a function: it is called only when the failsafe is raised (the
        loop calls this every cycle for every failsafe; formatting texts costs time).
        """
        if triggered:
            if self._clear_since:
                self._clear_since.pop(fs, None)
            if fs not in self.active:
                if callable(detail):
                    detail = detail()
                self.active[fs] = t
                self.detail[fs] = detail
                self.counts[fs] += 1
                self._raised.append(fs)
                self._emit(t, fs, True, self._text(fs, detail))
            return
        if fs not in self.active:
            return
        since = self._clear_since.setdefault(fs, t)
        if t - since >= self.clear_after_s:
            raised = self.active.pop(fs)
            self._clear_since.pop(fs, None)
            self.detail.pop(fs, None)
            self._emit(t, fs, False, f"failsafe {fs.value} cleared after {t - raised:.2f} s")

    def restate(self, t: float, fs: Failsafe, detail: str) -> None:
        """An active failsafe whose cause changed (another driver joined): a new event with
        the new text, so the pilot hears of it; nothing else changes."""
        if fs not in self.active:
            return
        self.detail[fs] = detail
        self._emit(t, fs, True, self._text(fs, detail))

    def _text(self, fs: Failsafe, detail: str) -> str:
        what = self.action_text(fs) if self.action_text is not None else ""
        if what:
            detail = f"{detail} → {what}" if detail else what
        return f"FAILSAFE {fs.value}: {detail}" if detail else f"FAILSAFE {fs.value}"

    def take_raised(self) -> list[Failsafe]:
        """The lasting failsafes raised since the last call (their actions are due)."""
        if not self._raised:
            return self._raised
        out, self._raised = self._raised, []
        return out

    def raise_once(self, t: float, fs: Failsafe, detail: str) -> None:
        """A one-cycle failsafe (NON_FINITE): an event, no lasting state."""
        self.counts[fs] += 1
        self._emit(t, fs, True, f"FAILSAFE {fs.value}: {detail}")

    def is_active(self, fs: Failsafe) -> bool:
        return fs in self.active

    @property
    def any_active(self) -> bool:
        return bool(self.active)

    def reason(self) -> str:
        return ", ".join(
            f"{fs.value} ({self.detail[fs]})" if self.detail.get(fs) else fs.value
            for fs in self.active
        )

    @property
    def has_pending(self) -> bool:
        """Events wait for :meth:`drain` (the loop asks before draining)."""
        return bool(self._pending)

    def drain(self) -> list[FailsafeEvent]:
        """Events since the last drain (for the log and telemetry)."""
        out = list(self._pending)
        self._pending.clear()
        return out

    def _emit(self, t: float, fs: Failsafe, active: bool, text: str) -> None:
        sev = FAILSAFES[fs].severity if active else Severity.NOTICE
        ev = FailsafeEvent(t, fs, active, text, sev)
        self.events.append(ev)
        self._pending.append(ev)

