"""Pure MAVLink mappings of the ground-station bridge: no I/O, no clock, no threads.

* the loop snapshot's layout (:class:`Snapshot`): one flat float64 buffer the loop's hook
  fills in one ``np.concatenate`` and the bridge's thread copies out;
* our modes ↔ ArduSub custom modes (:data:`ARDUSUB_MODE`);
* MANUAL_CONTROL axes → pilot inputs (:func:`manual_control_to_pilot`);
* thruster speeds → PWM-style servo outputs (:func:`speeds_to_pwm`);
* SYS_STATUS sensor bits (:func:`sensor_bits`), HEARTBEAT fields (:func:`heartbeat_fields`);
* STATUSTEXT chunks (:func:`statustext_chunks`);
* the telemetry messages built from a snapshot (:class:`TelemetryEncoder`), as pymavlink
  message objects (``mav.*_encode``: built, not sent).

Conventions (docs/mavlink.md): NED, z down; MAVLink angles in rad, ATTITUDE rates in the
body frame (rad/s); a float field whose estimate is invalid is NaN, a message none of
whose content is valid is not sent.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from controller.dof import DOF_NAMES
from controller.estimation import Source, SourceStatus
from controller.service.pipeline import CycleStatus
from controller.supervision.failsafes import Failsafe
from controller.supervision.modes import MODES, ModeReference, VehicleMode, controlled_dofs

__all__ = [
    "ARDUSUB_MODE",
    "ARDUSUB_MODE_NAMES",
    "LAW_SIGNALS",
    "Snapshot",
    "TelemetryEncoder",
    "heartbeat_fields",
    "manual_control_to_pilot",
    "mode_from_custom",
    "sensor_bits",
    "speeds_to_pwm",
    "statustext_chunks",
    "wrap_pi",
]

FloatArray = npt.NDArray[np.float64]
M = mavlink2

# --------------------------------------------------------------------------- modes

#: Our armed modes as ArduSub custom modes (ArduSub/mode.h: Mode::Number), from the table.
ARDUSUB_MODE: dict[VehicleMode, int] = {
    m: s.ardusub_mode for m, s in MODES.items() if s.allows_arming and s.ardusub_mode is not None
}
#: ArduSub's custom mode names, for refusals that name what was asked.
ARDUSUB_MODE_NAMES: dict[int, str] = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 7: "CIRCLE",
    9: "SURFACE", 16: "POSHOLD", 19: "MANUAL", 20: "MOTOR_DETECT", 21: "SURFTRAK",
}  # fmt: skip
_CUSTOM_TO_MODE = {v: k for k, v in ARDUSUB_MODE.items()}


def mode_from_custom(custom_mode: int) -> VehicleMode | None:
    """Our mode for an ArduSub custom mode number, or None if we have none."""
    return _CUSTOM_TO_MODE.get(int(custom_mode))


# --------------------------------------------------------------------------- snapshot

#: The law signals carried by the snapshot (6 each), with their NAMED_VALUE_FLOAT prefix.
LAW_SIGNALS: tuple[tuple[str, str], ...] = (
    ("s", "s"), ("f_hat", "fhat"), ("g_hat", "ghat"), ("sigma", "sig"), ("i_term", "int"),
    ("tau_bar", "tau"),
)  # fmt: skip

# header entries (a Python list: an item store costs ~20 ns, a numpy scalar store ~150 ns)
H_T, H_MONO, H_MODE, H_ARMED, H_CYCLE, H_FAILSAFES, H_SOURCES, H_SURFACE = range(8)
HEADER = 8


class Snapshot:
    """What the bridge knows of one control cycle: a header list and a flat float64 buffer.

    ``head``: cycle time t (s, the service's clock), ``time.monotonic()`` at the copy (s),
    mode, armed, cycle status, the active failsafes (tuple), the six source statuses
    (tuple), the surface pressure (Pa). ``arrays``: the arrays of :meth:`array_fields`,
    filled in one ``np.concatenate(..., out=snapshot.arrays)``.
    """

    #: (name, length) of the arrays; ``n`` is the thruster count.
    @staticmethod
    def array_fields(n: int) -> tuple[tuple[str, int], ...]:
        return (
            ("eta", 6), ("eta_dot", 6), ("valid", 6), ("eta_d", 6), ("eta_d_dot", 6),
            ("pressure", 2),  # last accepted [P (Pa), T (°C)]
            *((name, 6) for name, _ in LAW_SIGNALS),
            ("speeds", n), ("driver_V", n), ("driver_A", n),
        )  # fmt: skip

    def __init__(self, n_thrusters: int) -> None:
        self.n = n_thrusters
        fields = self.array_fields(n_thrusters)
        self.head: list[Any] = [
            math.nan, math.nan, VehicleMode.DISARMED, False, CycleStatus.DISARMED, (),
            (SourceStatus.NEVER_SEEN,) * len(Source), math.nan,
        ]  # fmt: skip
        self.arrays: FloatArray = np.full(sum(k for _, k in fields), math.nan)
        o = 0
        self._views: dict[str, FloatArray] = {}
        for name, k in fields:
            self._views[name] = self.arrays[o : o + k]
            o += k
        v = self._views
        self.eta, self.eta_dot, self.valid_f = v["eta"], v["eta_dot"], v["valid"]
        self.eta_d, self.eta_d_dot, self.pressure = v["eta_d"], v["eta_d_dot"], v["pressure"]
        self.speeds, self.driver_V, self.driver_A = v["speeds"], v["driver_V"], v["driver_A"]

    def signal(self, name: str) -> FloatArray:
        """A law signal's 6 values (see :data:`LAW_SIGNALS`)."""
        return self._views[name]

    def copy_from(self, other: Snapshot) -> None:
        self.head[:] = other.head
        np.copyto(self.arrays, other.arrays)

    @property
    def t(self) -> float:
        return float(self.head[H_T])

    @property
    def mono(self) -> float:
        return float(self.head[H_MONO])

    @property
    def filled(self) -> bool:
        """A cycle has been copied in."""
        return math.isfinite(self.head[H_MONO])

    @property
    def mode(self) -> VehicleMode:
        m: VehicleMode = self.head[H_MODE]
        return m

    @property
    def armed(self) -> bool:
        return bool(self.head[H_ARMED])

    @property
    def failsafes(self) -> frozenset[Failsafe]:
        return frozenset(self.head[H_FAILSAFES])

    @property
    def cycle_status(self) -> CycleStatus:
        c: CycleStatus = self.head[H_CYCLE]
        return c

    @property
    def surface_pressure_Pa(self) -> float:
        return float(self.head[H_SURFACE])

    def source(self, s: Source) -> SourceStatus:
        st: SourceStatus = self.head[H_SOURCES][s]
        return st

    @property
    def valid(self) -> npt.NDArray[np.bool_]:
        return self.valid_f > 0.5


# --------------------------------------------------------------------------- pilot

INT16_MAX = 32767  # MANUAL_CONTROL: "this axis is invalid"


def _axis(v: int, scale: float = 1000.0, offset: float = 0.0) -> float:
    if v == INT16_MAX:
        return 0.0
    x = (float(v) - offset) / scale
    return -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)


def manual_control_to_pilot(
    x: int, y: int, z: int, r: int, s: int = 0, t: int = 0, extensions: int = 0
) -> tuple[float, ...]:
    """MANUAL_CONTROL (ArduSub convention) → pilot inputs in [-1, 1] (surge … yaw).

    ``x`` forward, ``y`` right, ``r`` yaw clockwise: −1000…1000; ``z`` throttle 0…1000
    with 500 neutral, 1000 = full *up* (so heave, positive down, is −(z − 500)/500). The
    MAVLink 2 extensions ``s`` (pitch, nose up) and ``t`` (roll, starboard down) are used
    when their bit in ``extensions`` (bit 0: s, bit 1: t) is set. ``INT16_MAX`` marks an
    invalid axis: neutral. Values beyond the range are clipped.
    """
    pitch = _axis(s) if extensions & 1 else 0.0
    roll = _axis(t) if extensions & 2 else 0.0
    heave = -_axis(z, 500.0, 500.0)
    return (_axis(x), _axis(y), heave, roll, pitch, _axis(r))


# --------------------------------------------------------------------------- outputs

PWM_NEUTRAL = 1500
PWM_SPAN = 400  # 1100 … 1900 µs


def speeds_to_pwm(
    speeds_rps: Sequence[float] | FloatArray,
    max_rps: Sequence[float] | FloatArray,
    min_rps: Sequence[float] | FloatArray,
) -> list[int]:
    """Propeller speeds (rev/s) → PWM-style values: 1500 neutral, 1900 full forward
    (``max_rps``), 1100 full reverse (``min_rps``, negative); NaN → 1500."""
    out = []
    for n, hi, lo in zip(speeds_rps, max_rps, min_rps, strict=True):
        if not math.isfinite(n):
            out.append(PWM_NEUTRAL)
            continue
        frac = n / hi if n >= 0.0 else -n / lo
        frac = max(-1.0, min(1.0, frac))
        out.append(PWM_NEUTRAL + round(PWM_SPAN * frac))
    return out


# --------------------------------------------------------------------------- status

#: Estimator source → SYS_STATUS sensor bit.
SOURCE_SENSOR: dict[Source, int] = {
    Source.ATTITUDE: M.MAV_SYS_STATUS_SENSOR_3D_GYRO,  # the board's MEMS roll/pitch
    Source.ACCEL: M.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
    Source.HEADING: M.MAV_SYS_STATUS_SENSOR_3D_MAG,
    Source.PRESSURE: M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
    Source.POSITION: M.MAV_SYS_STATUS_SENSOR_VISION_POSITION,  # DVL/USBL: nearest fit
}
_CONTROL_BITS = (
    (M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL, (0, 1)),
    (M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL, (2,)),
    (M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION, (3, 4)),
    (M.MAV_SYS_STATUS_SENSOR_YAW_POSITION, (5,)),
)
_NOT_BLOCKING = frozenset({Failsafe.POSITION})  # the service arms with POSITION active


@dataclass(frozen=True)
class SensorBits:
    present: int
    enabled: int
    health: int


def sensor_bits(snap: Snapshot, fresh: bool) -> SensorBits:
    """SYS_STATUS ``onboard_control_sensors_*`` from the snapshot.

    Sensors: present (position once seen), enabled, healthy while their source is OK.
    AHRS: healthy while roll and pitch are valid. Motor outputs: enabled when armed,
    healthy without a driver or CAN-send failsafe. Control bits (xy, z, attitude, yaw):
    enabled when closed-loop in the mode, healthy when also valid. Pre-arm check: healthy
    when no failsafe but ``position`` is active and the snapshot is fresh.
    """
    present = enabled = health = 0
    for src, bit in SOURCE_SENSOR.items():
        st = snap.source(src)
        if src is Source.POSITION and st is SourceStatus.NEVER_SEEN:
            continue
        present |= bit
        enabled |= bit
        if st is SourceStatus.OK:
            health |= bit
    valid = snap.valid
    ahrs = M.MAV_SYS_STATUS_AHRS
    present |= ahrs
    enabled |= ahrs
    if valid[3] and valid[4]:
        health |= ahrs
    fs = snap.failsafes
    motors = M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    present |= motors
    if snap.armed:
        enabled |= motors
    if Failsafe.DRIVER not in fs and Failsafe.CAN_SEND not in fs:
        health |= motors
    closed = controlled_dofs(snap.mode, valid)
    for bit, dofs in _CONTROL_BITS:
        present |= bit
        if any(closed[d] for d in dofs):
            enabled |= bit
            health |= bit
    prearm = M.MAV_SYS_STATUS_PREARM_CHECK
    present |= prearm
    enabled |= prearm
    if fresh and not (fs - _NOT_BLOCKING):
        health |= prearm
    return SensorBits(present, enabled, health)


def system_status(snap: Snapshot | None, fresh: bool) -> int:
    """MAV_STATE: BOOT before the first cycle, EMERGENCY when the loop's snapshot is
    stale (the loop stalled), CRITICAL while a failsafe is active, ACTIVE when armed,
    STANDBY otherwise."""
    if snap is None or not snap.filled:
        return int(M.MAV_STATE_BOOT)
    if not fresh:
        return int(M.MAV_STATE_EMERGENCY)
    if snap.failsafes:
        return int(M.MAV_STATE_CRITICAL)
    return int(M.MAV_STATE_ACTIVE if snap.armed else M.MAV_STATE_STANDBY)


def heartbeat_fields(
    snap: Snapshot | None, fresh: bool, arm_mode: VehicleMode
) -> tuple[int, int, int]:
    """(base_mode, custom_mode, system_status) for our HEARTBEAT.

    Disarmed, custom_mode is the mode the vehicle will arm into (``arm_mode``, chosen by
    DO_SET_MODE while disarmed), as ArduSub reports its selected mode while disarmed.
    """
    armed = snap is not None and snap.filled and snap.armed
    mode = snap.mode if armed and snap is not None else arm_mode
    base = int(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if armed:
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED
    spec = MODES[mode]
    if any(spec.pilot):
        base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if spec.closes_loops:
        base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED
    if spec.reference is ModeReference.TRACK:
        base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
    return (
        base,
        ARDUSUB_MODE.get(mode, ARDUSUB_MODE[VehicleMode.MANUAL]),
        system_status(snap, fresh),
    )


# --------------------------------------------------------------------------- text

STATUSTEXT_LEN = 50
MAX_CHUNKS = 4
_ASCII = str.maketrans({"→": "->", "°": "deg", "µ": "u", "θ": "theta", "φ": "phi",
                        "ψ": "psi", "σ": "sigma", "−": "-", "…": "...", "×": "x"})  # fmt: skip


def to_ascii(text: str) -> str:
    """STATUSTEXT is read as ASCII by pymavlink/MAVProxy: transliterate, then '?'."""
    return text.translate(_ASCII).encode("ascii", "replace").decode("ascii")


def statustext_chunks(text: str, text_id: int) -> list[tuple[bytes, int, int]]:
    """``(text, id, chunk_seq)`` for STATUSTEXT: one message with id 0 if the text fits in
    50 characters, else chunks of 50 with ``text_id`` (1 … 65535) and the last one shorter
    (an empty one if needed) so that the receiver sees the end; at most 4 chunks (the
    rest is cut, ending in '...')."""
    b = to_ascii(text).encode("ascii")
    if len(b) <= STATUSTEXT_LEN:
        return [(b, 0, 0)]
    limit = STATUSTEXT_LEN * MAX_CHUNKS - 1
    if len(b) > limit:
        b = b[: limit - 3] + b"..."
    parts = [b[i : i + STATUSTEXT_LEN] for i in range(0, len(b), STATUSTEXT_LEN)]
    if len(parts[-1]) == STATUSTEXT_LEN:
        parts.append(b"")
    return [(p, text_id, i) for i, p in enumerate(parts)]


def wrap_pi(a: float) -> float:
    """Angle (rad) in [-π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _nan_unless(ok: bool, v: float) -> float:
    return float(v) if ok else math.nan


# --------------------------------------------------------------------------- telemetry


class TelemetryEncoder:
    """Telemetry messages from a :class:`Snapshot` (pymavlink message objects).

    Args:
        mav: the pymavlink ``MAVLink`` object whose ``*_encode`` builds the messages.
        max_rps, min_rps: each thruster's full forward / reverse speed (rev/s).
        named_value_dofs: the DOF whose law signals go out as NAMED_VALUE_FLOAT.
        law_signals: the law signal names the active law has (others are not sent).
    """

    def __init__(
        self,
        mav: mavlink2.MAVLink,
        max_rps: Sequence[float],
        min_rps: Sequence[float],
        named_value_dofs: Sequence[str],
        law_signals: Sequence[str],
    ) -> None:
        self.mav = mav
        self.max_rps = tuple(max_rps)
        self.min_rps = tuple(min_rps)
        self.t0 = math.nan  # first snapshot's t: time_boot_ms is counted from there
        dofs = [DOF_NAMES.index(d) for d in named_value_dofs]
        have = set(law_signals)
        self.named: list[tuple[bytes, str, int]] = [
            (f"{prefix}_{DOF_NAMES[i]}".encode("ascii"), sig, i)
            for sig, prefix in LAW_SIGNALS
            if sig in have
            for i in dofs
        ]
        assert all(len(n) <= 10 for n, _, _ in self.named)

    def boot_ms(self, snap: Snapshot) -> int:
        if not math.isfinite(self.t0):
            self.t0 = snap.t
        return int(max(0.0, snap.t - self.t0) * 1000.0) & 0xFFFFFFFF

    def heartbeat(
        self, snap: Snapshot | None, fresh: bool, arm_mode: VehicleMode
    ) -> mavlink2.MAVLink_message:
        base, custom, state = heartbeat_fields(snap, fresh, arm_mode)
        return self.mav.heartbeat_encode(
            M.MAV_TYPE_SUBMARINE, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, custom, state
        )

    def attitude(self, snap: Snapshot) -> mavlink2.MAVLink_message | None:
        """Roll, pitch, yaw (rad) and body rates p, q, r (rad/s) from η̇ (p = φ̇ − ψ̇ sin θ,
        q = θ̇ cos φ + ψ̇ cos θ sin φ, r = −θ̇ sin φ + ψ̇ cos θ cos φ). Not sent without a
        valid roll and pitch; yaw and yawspeed NaN without a valid heading (ψ̇ taken 0)."""
        v = snap.valid
        if not (v[3] and v[4]):
            return None
        phi, th, psi = (float(x) for x in snap.eta[3:6])
        dphi, dth, dpsi = (float(x) for x in snap.eta_dot[3:6])
        yaw_ok = bool(v[5])
        if not yaw_ok:
            dpsi = 0.0
        sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
        p = dphi - dpsi * sth
        q = dth * cphi + dpsi * cth * sphi
        r = -dth * sphi + dpsi * cth * cphi
        return self.mav.attitude_encode(
            self.boot_ms(snap), phi, th, _nan_unless(yaw_ok, wrap_pi(psi)), p, q,
            _nan_unless(yaw_ok, r),
        )  # fmt: skip

    def scaled_pressure(self, snap: Snapshot) -> mavlink2.MAVLink_message | None:
        """press_abs (hPa), press_diff = P − P_surface (hPa, gauge), temperature (cdegC);
        only while the pressure source is OK."""
        if snap.source(Source.PRESSURE) is not SourceStatus.OK:
            return None
        p, temp = float(snap.pressure[0]), float(snap.pressure[1])
        if not (math.isfinite(p) and math.isfinite(temp)):
            return None
        surface = snap.surface_pressure_Pa
        diff = (p - surface) / 100.0 if math.isfinite(surface) else math.nan
        cdeg = max(-32768, min(32767, round(temp * 100.0)))
        return self.mav.scaled_pressure_encode(self.boot_ms(snap), p / 100.0, diff, cdeg, 0)

    def local_position(self, snap: Snapshot) -> mavlink2.MAVLink_message | None:
        v = snap.valid
        if not (v[0] or v[1] or v[2]):
            return None
        e, d = snap.eta, snap.eta_dot
        return self.mav.local_position_ned_encode(
            self.boot_ms(snap),
            *(_nan_unless(bool(v[i]), e[i]) for i in range(3)),
            *(_nan_unless(bool(v[i]), d[i]) for i in range(3)),
        )

    def vfr_hud(self, snap: Snapshot) -> mavlink2.MAVLink_message | None:
        """alt = −depth (m), climb = −ż (m/s), heading (deg, 0…359; the last estimate even
        when stale: SYS_STATUS says so), groundspeed from ẋ, ẏ when valid, throttle = the
        largest thruster speed in % of full speed. Not sent without a valid depth."""
        v = snap.valid
        if not v[2]:
            return None
        e, d = snap.eta, snap.eta_dot
        gs = math.hypot(d[0], d[1]) if v[0] and v[1] else 0.0
        heading = round(math.degrees(float(e[5]) % (2.0 * math.pi))) % 360
        util = 0.0
        for n, hi, lo in zip(snap.speeds, self.max_rps, self.min_rps, strict=True):
            if math.isfinite(n):
                util = max(util, n / hi if n >= 0 else n / lo)
        throttle = max(0, min(100, round(100.0 * util)))
        return self.mav.vfr_hud_encode(0.0, gs, heading, throttle, -float(e[2]), -float(d[2]))

    def sys_status(
        self, snap: Snapshot, fresh: bool, load_permille: int, errors: Sequence[int]
    ) -> mavlink2.MAVLink_message:
        """Sensor bits (:func:`sensor_bits`); load = the loop's cycle time p50 in ‰ of its
        period; voltage = the highest driver supply (mV), current = the drivers' sum (cA);
        errors_comm = rejected packets, errors_count1…4 = unsigned, wrong key, replayed,
        foreign-system commands."""
        bits = sensor_bits(snap, fresh)
        volts = [x for x in snap.driver_V if math.isfinite(x) and x > 0.0]
        mv = min(65534, round(max(volts) * 1000.0)) if volts else 65535
        amps = [x for x in snap.driver_A if math.isfinite(x)]
        ca = max(-1, min(32767, round(sum(amps) * 100.0))) if volts else -1
        e = [min(65535, max(0, int(x))) for x in errors]
        return self.mav.sys_status_encode(
            bits.present, bits.enabled, bits.health, max(0, min(1000, load_permille)), mv, ca,
            -1, 0, e[0], e[1], e[2], e[3], e[4],
        )  # fmt: skip

    def servo_output(self, snap: Snapshot) -> mavlink2.MAVLink_message:
        pwm = speeds_to_pwm(snap.speeds, self.max_rps, self.min_rps)[:16]
        pwm += [0] * (16 - len(pwm))
        t_us = int(max(0.0, snap.t - (self.t0 if math.isfinite(self.t0) else snap.t)) * 1e6)
        return self.mav.servo_output_raw_encode(t_us & 0xFFFFFFFF, 0, *pwm)

    def position_target(self, snap: Snapshot) -> mavlink2.MAVLink_message | None:
        """η_d and η̇_d in LOCAL_NED while a closed-loop mode runs; the DOF not closed-loop
        carry their IGNORE bits (accelerations always ignored)."""
        mode = snap.mode
        if MODES[mode].reference is ModeReference.NONE:
            return None
        closed = controlled_dofs(mode, snap.valid)
        mask = (
            M.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
            | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
        )
        for i, (pos_bit, vel_bit) in enumerate(
            (
                (M.POSITION_TARGET_TYPEMASK_X_IGNORE, M.POSITION_TARGET_TYPEMASK_VX_IGNORE),
                (M.POSITION_TARGET_TYPEMASK_Y_IGNORE, M.POSITION_TARGET_TYPEMASK_VY_IGNORE),
                (M.POSITION_TARGET_TYPEMASK_Z_IGNORE, M.POSITION_TARGET_TYPEMASK_VZ_IGNORE),
            )
        ):
            if not closed[i]:
                mask |= pos_bit | vel_bit
        if not closed[5]:
            mask |= (
                M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
            )
        e, d = snap.eta_d, snap.eta_d_dot
        return self.mav.position_target_local_ned_encode(
            self.boot_ms(snap), M.MAV_FRAME_LOCAL_NED, mask,
            float(e[0]), float(e[1]), float(e[2]), float(d[0]), float(d[1]), float(d[2]),
            0.0, 0.0, 0.0, wrap_pi(float(e[5])), float(d[5]),
        )  # fmt: skip

    def named_values(self, snap: Snapshot) -> list[mavlink2.MAVLink_message]:
        ms = self.boot_ms(snap)
        return [
            self.mav.named_value_float_encode(ms, name, float(snap.signal(sig)[i]))
            for name, sig, i in self.named
        ]
