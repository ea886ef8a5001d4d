"""Vehicle modes and the arming/mode state machine of the control service.

Each mode is declared once, in :data:`MODES` (a :class:`ModeSpec`): what it holds
closed-loop, what the pilot's sticks drive, the state it needs to be entered, whether it
may be armed into, which reference it follows, the ArduSub mode a ground station knows it
by, and which sensor inputs it uses (a failsafe on an input acts only in the modes that
use it: docs/service.md). Nothing else keeps a list of modes: the service, the pipeline,
the MAVLink link and the docs ask the table.

The state machine is pure and deterministic: time is passed in (s), nothing is read from a
clock, no I/O. The caller gives a :class:`PreArmChecks` snapshot with each request; every
request returns a :class:`CommandResult` (accepted or refused, why, a code), and every
state change or refusal is recorded as a :class:`ModeEvent` for the log and MAVLink
STATUSTEXT (severities use MAVLink's ``MAV_SEVERITY`` numbers).

Arming and every change to an armed mode need the drivers answering and no failsafe
active; a failsafe's own action (:meth:`ModeManager.failsafe_mode`) needs only the state
the mode needs. Disarming is always accepted. :meth:`ModeManager.update` applies the
automatic degradations each cycle.
"""

from __future__ import annotations

import enum
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from controller.dof import DOF_NAMES

__all__ = [
    "MODES",
    "CommandResult",
    "EventKind",
    "Input",
    "ModeEvent",
    "ModeManager",
    "ModeReference",
    "ModeSpec",
    "PreArmChecks",
    "ResultCode",
    "Severity",
    "VehicleMode",
    "controlled_dofs",
    "controlled_dofs_into",
    "pilot_dofs",
]

BoolArray = npt.NDArray[np.bool_]


class VehicleMode(enum.Enum):
    """What the control service does with the thrusters."""

    DISARMED = "disarmed"
    MANUAL = "manual"
    DEPTH_HOLD = "depth_hold"
    TRACK = "track"
    STABILIZE = "stabilize"
    POSHOLD = "poshold"
    SURFACE = "surface"


class Input(enum.Enum):
    """A sensor input a mode may need or use, and the DOF whose validity stands for it."""

    POSITION = (0, 1)  # x, y: a DVL/USBL fix
    DEPTH = (2,)  # z: pressure
    ATTITUDE = (3, 4)  # roll, pitch: the MEMS inclinometer
    HEADING = (5,)  # yaw: the compass

    @property
    def dofs(self) -> tuple[int, ...]:
        dofs: tuple[int, ...] = self.value
        return dofs


class ModeReference(enum.Enum):
    """What η_d is in a mode."""

    NONE = "none"  # η_d follows the estimate: nothing held
    HOLD = "hold"  # z, yaw (and x, y where closed-loop) held as on entry, roll, pitch level
    TRACK = "track"  # the trajectory or the setpoints the mission or the GCS gives
    SURFACE = "surface"  # z to 0 m at the setpoint speed, roll and pitch level


_ALL = (True,) * 6
_NONE = (False,) * 6


@dataclass(frozen=True)
class ModeSpec:
    """One mode, declared once (see the module docstring)."""

    mode: VehicleMode
    description: str
    closed_loop: tuple[bool, ...]  # DOF held closed-loop (x … yaw), those with a valid state
    pilot: tuple[bool, ...]  # body DOF the pilot's inputs drive (surge … yaw)
    needs: frozenset[Input]  # inputs that must be valid to enter the mode
    needs_any_dof: bool  # entering needs at least one valid DOF (TRACK)
    allows_arming: bool
    reference: ModeReference
    uses: frozenset[Input]  # inputs whose failsafe acts in this mode (else it warns)
    ardusub_mode: int | None  # ArduSub's custom_mode (ArduSub/mode.h Mode::Number)

    def __post_init__(self) -> None:
        if len(self.closed_loop) != 6 or len(self.pilot) != 6:
            raise ValueError(f"{self.mode.name}: closed_loop and pilot need 6 entries")
        if any(c and p for c, p in zip(self.closed_loop, self.pilot, strict=True)):
            raise ValueError(f"{self.mode.name}: a DOF cannot be both closed-loop and piloted")

    @property
    def closes_loops(self) -> bool:
        return any(self.closed_loop)

    @property
    def controls_depth(self) -> bool:
        """z is held closed-loop: the depth's zero, the surface pressure, must be known."""
        return self.closed_loop[2]


_SENSORS = frozenset(Input)

#: Every mode, declared once.
MODES: dict[VehicleMode, ModeSpec] = {
    spec.mode: spec
    for spec in (
        ModeSpec(VehicleMode.DISARMED, "drivers disabled, zero speed; nothing controlled",
                 _NONE, _NONE, frozenset(), False, False, ModeReference.NONE, frozenset(),
                 None),
        ModeSpec(VehicleMode.MANUAL, "the pilot's forces per DOF, open loop",
                 _NONE, _ALL, frozenset(), False, True, ModeReference.NONE, frozenset(), 19),
        ModeSpec(VehicleMode.DEPTH_HOLD,
                 "z, roll, pitch held; surge, sway and yaw rate from the pilot",
                 (False, False, True, True, True, False), (True, True, False, False, False, True),
                 frozenset({Input.DEPTH, Input.ATTITUDE}), False, True, ModeReference.HOLD,
                 frozenset({Input.DEPTH, Input.ATTITUDE}), 2),  # ArduSub ALT_HOLD
        ModeSpec(VehicleMode.TRACK,
                 "every DOF with a valid state follows the trajectory; the others are "
                 "uncontrolled (zero force) and reported",
                 _ALL, _NONE, frozenset(), True, True, ModeReference.TRACK, _SENSORS,
                 4),  # ArduSub GUIDED: follows the setpoints the GCS sends
        ModeSpec(VehicleMode.STABILIZE,
                 "roll and pitch held level; surge, sway, heave and yaw rate from the pilot",
                 (False, False, False, True, True, False), (True, True, True, False, False, True),
                 frozenset({Input.ATTITUDE}), False, True, ModeReference.HOLD,
                 frozenset({Input.ATTITUDE}), 0),  # ArduSub STABILIZE
        ModeSpec(VehicleMode.POSHOLD,
                 "x, y, z and yaw held where entered, roll and pitch level; needs a "
                 "position source (DVL/USBL)",
                 _ALL, _NONE, _SENSORS, False, True, ModeReference.HOLD, _SENSORS,
                 16),  # ArduSub POSHOLD
        ModeSpec(VehicleMode.SURFACE,
                 "ascends to 0 m at the setpoint speed, roll and pitch level; surge, sway "
                 "and yaw rate from the pilot; cannot be armed into (as ArduSub)",
                 (False, False, True, True, True, False), (True, True, False, False, False, True),
                 frozenset({Input.DEPTH, Input.ATTITUDE}), False, False, ModeReference.SURFACE,
                 frozenset({Input.DEPTH, Input.ATTITUDE}), 9),  # ArduSub SURFACE
    )
}  # fmt: skip

#: Each mode's masks as numpy arrays, built once (the pipeline reads them every cycle).
_CLOSED = {m: np.array(s.closed_loop, dtype=bool) for m, s in MODES.items()}
_PILOT = {m: np.array(s.pilot, dtype=bool) for m, s in MODES.items()}


class ResultCode(enum.Enum):
    """Outcome of a request to :class:`ModeManager`."""

    ACCEPTED = "accepted"
    UNCHANGED = "unchanged"  # accepted, already in the requested state
    DENIED_NOT_ARMED = "denied_not_armed"  # a mode change while disarmed: arm first
    DENIED_DRIVERS = "denied_drivers"  # thruster drivers not answering
    DENIED_FAILSAFE = "denied_failsafe"  # a failsafe is active
    DENIED_ESTIMATE = "denied_estimate"  # the state the mode needs is not valid
    DENIED_BAD_REQUEST = "denied_bad_request"  # e.g. arming into DISARMED
    DENIED_MODE = "denied_mode"  # the request does not apply in the current mode


class Severity(enum.IntEnum):
    """MAVLink ``MAV_SEVERITY`` values used by the events."""

    CRITICAL = 2
    WARNING = 4
    NOTICE = 5
    INFO = 6


class EventKind(enum.Enum):
    """What a :class:`ModeEvent` records."""

    ARMED = "armed"
    DISARMED = "disarmed"
    MODE_CHANGED = "mode_changed"
    REFUSED = "refused"
    DEGRADED = "degraded"  # an automatic change forced by the checks (update)
    UNCONTROLLED = "uncontrolled"  # TRACK's set of uncontrolled DOF changed


@dataclass(frozen=True)
class PreArmChecks:
    """A snapshot of what the mode logic needs, taken by the caller.

    Attributes:
        valid: per-DOF validity of the state estimate (6 bools, ``x … yaw``), e.g.
            ``tuple(EstimatorOutput.valid)``.
        drivers_answering: every thruster driver answers on the bus.
        failsafe_active: a failsafe (pilot link lost, leak, low battery…) is active.
        failsafe_reason: what the failsafe is, for the messages.
        surface_known: the surface pressure is known (captured at the surface, or set in
            the config): depth-controlling modes need it (``ModeSpec.controls_depth``).
        surface_reason: why it is not, for the messages.
        neutral: a failsafe holds every thruster at zero: no DOF is controlled, whatever
            its estimate (the texts say so).
    """

    valid: tuple[bool, ...]
    drivers_answering: bool
    failsafe_active: bool = False
    failsafe_reason: str = ""
    surface_known: bool = True
    surface_reason: str = ""
    neutral: bool = False

    def __post_init__(self) -> None:
        if len(self.valid) != 6:
            raise ValueError(f"valid must have 6 entries (x … yaw), got {len(self.valid)}")
        object.__setattr__(self, "valid", tuple(bool(v) for v in self.valid))

    @classmethod
    def from_mask(
        cls,
        valid: npt.ArrayLike,
        drivers_answering: bool,
        failsafe_active: bool = False,
        failsafe_reason: str = "",
        surface_known: bool = True,
        surface_reason: str = "",
    ) -> PreArmChecks:
        """Build from a (6,) bool array (e.g. ``EstimatorOutput.valid``)."""
        v = np.asarray(valid, dtype=bool).reshape(-1)
        return cls(tuple(bool(x) for x in v), drivers_answering, failsafe_active, failsafe_reason,
                   surface_known, surface_reason)  # fmt: skip


@dataclass(frozen=True)
class CommandResult:
    """The answer to a request: ``accepted``, a human-readable ``reason`` and a ``code``."""

    accepted: bool
    reason: str
    code: ResultCode


@dataclass(frozen=True)
class ModeEvent:
    """A state change or a refusal, for the log and STATUSTEXT.

    Attributes:
        t: time (s).
        kind: what happened.
        severity: MAVLink severity.
        mode_from, mode_to: the modes before and after (equal for a refusal).
        text: a short message.
    """

    t: float
    kind: EventKind
    severity: Severity
    mode_from: VehicleMode
    mode_to: VehicleMode
    text: str


def controlled_dofs(mode: VehicleMode, valid: npt.ArrayLike) -> BoolArray:
    """Which DOF are closed-loop in ``mode`` given the per-DOF state validity.

    Args:
        mode: the vehicle mode.
        valid: (6,) bools, the estimate's validity (``x … yaw``).

    Returns:
        (6,) bool mask (a new array): the mode's closed-loop DOF that have a valid state.
    """
    v = np.asarray(valid, dtype=bool)
    if v.shape != (6,):
        raise ValueError(f"valid must have shape (6,), got {v.shape}")
    return _CLOSED[mode] & v


def controlled_dofs_into(mode: VehicleMode, valid: BoolArray, out: BoolArray) -> BoolArray:
    """:func:`controlled_dofs` into ``out`` (the hot path: no allocation)."""
    np.logical_and(_CLOSED[mode], valid, out=out)
    return out


def pilot_dofs(mode: VehicleMode) -> BoolArray:
    """Which body DOF take the pilot's input in ``mode``: (6,) bool mask (read-only view)."""
    return _PILOT[mode]


def _names(mask: Sequence[bool] | BoolArray) -> str:
    return ", ".join(n for n, m in zip(DOF_NAMES, mask, strict=True) if m)




class ModeManager:
    """The arming and mode state machine (starts DISARMED).

    Args:
        max_events: how many events are kept until :meth:`drain_events` (oldest dropped).
        disarm_on_failsafe: :meth:`update` disarms while a failsafe is active. The control
            service passes False: its failsafes neutralise the affected DOF and clear by
            themselves, the vehicle stays armed (docs/service.md).
        degrade_on_sensor_loss: :meth:`update` drops DEPTH_HOLD/TRACK to MANUAL when their
            estimates are lost. The service passes False for the same reason.
    """

    def __init__(
        self,
        max_events: int = 256,
        *,
        disarm_on_failsafe: bool = True,
        degrade_on_sensor_loss: bool = True,
    ) -> None:
        self.disarm_on_failsafe = disarm_on_failsafe
        self.degrade_on_sensor_loss = degrade_on_sensor_loss
        self._mode = VehicleMode.DISARMED
        self._events: deque[ModeEvent] = deque(maxlen=max_events)
        self._uncontrolled: tuple[bool, ...] = (False,) * 6
        self._neutral = False

    @property
    def mode(self) -> VehicleMode:
        """The current mode."""
        return self._mode

    @property
    def armed(self) -> bool:
        """True in every mode but DISARMED."""
        return self._mode is not VehicleMode.DISARMED

    def controlled(self, valid: npt.ArrayLike) -> BoolArray:
        """:func:`controlled_dofs` for the current mode."""
        return controlled_dofs(self._mode, valid)

    @property
    def events(self) -> tuple[ModeEvent, ...]:
        """The events kept so far (oldest first)."""
        return tuple(self._events)

    @property
    def has_events(self) -> bool:
        """Events wait for :meth:`drain_events`."""
        return bool(self._events)

    def drain_events(self) -> list[ModeEvent]:
        """Return and forget the events kept so far (oldest first)."""
        out = list(self._events)
        self._events.clear()
        return out

    # ------------------------------------------------------------------ internals

    def _event(
        self, t: float, kind: EventKind, sev: Severity, to: VehicleMode, text: str
    ) -> ModeEvent:
        ev = ModeEvent(t, kind, sev, self._mode, to, text)
        self._events.append(ev)
        return ev

    def _refuse(self, t: float, code: ResultCode, reason: str) -> CommandResult:
        self._event(t, EventKind.REFUSED, Severity.WARNING, self._mode, reason)
        return CommandResult(False, reason, code)

    @staticmethod
    def _check(
        mode: VehicleMode, checks: PreArmChecks, failsafe_ok: bool = False
    ) -> tuple[ResultCode, str] | None:
        """Why ``mode`` cannot be entered now, or None (``failsafe_ok``: a failsafe's own
        action, which the active failsafe must not refuse)."""
        if checks.failsafe_active and not failsafe_ok:
            why = f" ({checks.failsafe_reason})" if checks.failsafe_reason else ""
            return ResultCode.DENIED_FAILSAFE, f"{mode.name}: failsafe active{why}"
        if not checks.drivers_answering:
            return ResultCode.DENIED_DRIVERS, f"{mode.name}: thruster drivers not answering"
        spec = MODES[mode]
        v = checks.valid
        missing = [d for need in spec.needs for d in need.dofs if not v[d]]
        if missing:
            mask = [i in missing for i in range(6)]
            return ResultCode.DENIED_ESTIMATE, f"{mode.name}: no valid {_names(mask)}"
        if spec.needs_any_dof and not any(v):
            return ResultCode.DENIED_ESTIMATE, f"{mode.name}: no DOF has a valid state"
        if spec.controls_depth and not checks.surface_known and not failsafe_ok:
            # a failsafe's DEPTH_HOLD holds where it is (the zero does not matter) and its
            # surfacing is better than none: only the pilot's requests are refused
            why = f" ({checks.surface_reason})" if checks.surface_reason else ""
            return ResultCode.DENIED_ESTIMATE, f"{mode.name}: surface pressure not known{why}"
        return None

    def _enter(self, t: float, mode: VehicleMode, checks: PreArmChecks, kind: EventKind) -> str:
        text = f"{'armed' if kind is EventKind.ARMED else 'mode'}: {mode.name}"
        if MODES[mode].needs_any_dof:
            self._uncontrolled = tuple(not x for x in checks.valid)
            if any(self._uncontrolled):
                text += f", uncontrolled: {_names(self._uncontrolled)}"
        self._event(t, kind, Severity.INFO, mode, text)
        self._mode = mode
        return text

    # ------------------------------------------------------------------ requests

    def request_arm(
        self, t: float, checks: PreArmChecks, mode: VehicleMode = VehicleMode.MANUAL
    ) -> CommandResult:
        """Arm into ``mode`` (MANUAL by default) at time ``t`` (s) if the checks pass."""
        if not MODES[mode].allows_arming:
            return self._refuse(t, ResultCode.DENIED_BAD_REQUEST, f"cannot arm into {mode.name}")
        if self.armed:
            if mode is self._mode:
                return CommandResult(True, f"already armed in {mode.name}", ResultCode.UNCHANGED)
            return self.request_mode(t, mode, checks)
        why = self._check(mode, checks)
        if why is not None:
            code, reason = why
            return self._refuse(t, code, f"arming refused: {reason}")
        text = self._enter(t, mode, checks, EventKind.ARMED)
        return CommandResult(True, text, ResultCode.ACCEPTED)

    def request_disarm(self, t: float) -> CommandResult:
        """Disarm at time ``t`` (s): always accepted."""
        if not self.armed:
            return CommandResult(True, "already disarmed", ResultCode.UNCHANGED)
        self._event(t, EventKind.DISARMED, Severity.INFO, VehicleMode.DISARMED, "disarmed")
        self._mode = VehicleMode.DISARMED
        return CommandResult(True, "disarmed", ResultCode.ACCEPTED)

    def request_mode(self, t: float, mode: VehicleMode, checks: PreArmChecks) -> CommandResult:
        """Change to ``mode`` at time ``t`` (s). DISARMED means disarm; arm first otherwise."""
        if mode is VehicleMode.DISARMED:
            return self.request_disarm(t)
        if not self.armed:
            return self._refuse(t, ResultCode.DENIED_NOT_ARMED, f"{mode.name}: disarmed, arm first")
        if mode is self._mode:
            return CommandResult(True, f"already in {mode.name}", ResultCode.UNCHANGED)
        why = self._check(mode, checks)
        if why is not None:
            code, reason = why
            return self._refuse(t, code, f"mode refused: {reason}")
        text = self._enter(t, mode, checks, EventKind.MODE_CHANGED)
        return CommandResult(True, text, ResultCode.ACCEPTED)

    def failsafe_mode(self, t: float, mode: VehicleMode, checks: PreArmChecks) -> CommandResult:
        """A failsafe's action asks for ``mode`` (armed only): the active failsafe does not
        refuse it, the state the mode needs must still be valid. A refusal is the caller's
        to answer (ArduSub: a failsafe whose mode change fails disarms)."""
        if not self.armed:
            return CommandResult(False, "disarmed", ResultCode.DENIED_NOT_ARMED)
        if mode is self._mode:
            return CommandResult(True, f"already in {mode.name}", ResultCode.UNCHANGED)
        why = self._check(mode, checks, failsafe_ok=True)
        if why is not None:
            code, reason = why
            return self._refuse(t, code, f"failsafe mode refused: {reason}")
        text = self._enter(t, mode, checks, EventKind.DEGRADED)
        return CommandResult(True, text, ResultCode.ACCEPTED)

    # ------------------------------------------------------------------ monitoring

    def update(self, t: float, checks: PreArmChecks) -> list[ModeEvent]:
        """Apply the automatic degradations at time ``t`` (s); return the new events.

        Failsafe or silent drivers while armed → DISARMED; DEPTH_HOLD missing depth or
        attitude → MANUAL; TRACK with no valid DOF → MANUAL; TRACK's uncontrolled DOF
        changing → a NOTICE event. Cheap when nothing changes (no allocation of events).
        """
        if not self.armed:
            return []
        if (checks.failsafe_active and self.disarm_on_failsafe) or not checks.drivers_answering:
            if checks.failsafe_active:
                why = f"failsafe ({checks.failsafe_reason or 'active'})"
            else:
                why = "drivers not answering"
            return [self._degrade(t, Severity.CRITICAL, VehicleMode.DISARMED, f"{why}: disarmed")]
        v = checks.valid
        spec = MODES[self._mode]
        if self.degrade_on_sensor_loss:
            missing = [d for need in spec.needs for d in need.dofs if not v[d]]
            if missing:
                names = ", ".join(DOF_NAMES[d] for d in missing)
                text = f"{self._mode.name} lost ({names} invalid): MANUAL"
                return [self._degrade(t, Severity.WARNING, VehicleMode.MANUAL, text)]
        if spec.needs_any_dof:
            if not any(v) and self.degrade_on_sensor_loss:
                text = f"{self._mode.name} lost (no valid DOF): MANUAL"
                return [self._degrade(t, Severity.WARNING, VehicleMode.MANUAL, text)]
            unc = _ALL if checks.neutral else tuple(not x for x in v)
            if unc != self._uncontrolled or checks.neutral != self._neutral:
                self._uncontrolled = unc
                self._neutral = checks.neutral
                name = self._mode.name
                if checks.neutral:
                    text = (f"{name} uncontrolled: every DOF (a failsafe holds every thruster "
                            "at zero)")  # fmt: skip
                elif any(unc):
                    text = f"{name} uncontrolled: {_names(unc)}"
                else:
                    text = f"{name}: all DOF"
                kind, sev = EventKind.UNCONTROLLED, Severity.NOTICE
                return [self._event(t, kind, sev, self._mode, text)]
        return []

    def _degrade(self, t: float, sev: Severity, to: VehicleMode, text: str) -> ModeEvent:
        ev = self._event(t, EventKind.DEGRADED, sev, to, text)
        self._mode = to
        return ev
