"""Pure MAVLink mappings of the ground-station bridge: no I/O, no clock, no threads.

* our modes ↔ ArduSub custom modes (:data:`ARDUSUB_MODE`), and why the others are refused
  (:data:`ARDUSUB_REFUSED`);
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

import numpy as np
import numpy.typing as npt
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from controller.dof import DOF_NAMES
from controller.estimation import Source, SourceStatus
from controller.gcs.snapshot import LAW_SIGNALS, Snapshot
from controller.supervision.failsafes import FAILSAFES, Failsafe
from controller.supervision.modes import MODES, ModeReference, VehicleMode, controlled_dofs

__all__ = [
    "ARDUSUB_MODE",
    "ARDUSUB_MODE_NAMES",
    "ARDUSUB_REFUSED",
    "CAPABILITIES",
    "Origin",
    "TelemetryEncoder",
    "autopilot_version",
    "heartbeat_fields",
    "manual_control_to_pilot",
    "mode_from_custom",
    "mode_refusal",
    "sensor_bits",
    "speeds_to_pwm",
    "statustext_chunks",
    "wrap_pi",
]

FloatArray = npt.NDArray[np.float64]
M = mavlink2

# --------------------------------------------------------------------------- modes

#: Our modes as ArduSub custom modes (ArduSub/mode.h: Mode::Number), from the table.
ARDUSUB_MODE: dict[VehicleMode, int] = {
    m: s.ardusub_mode for m, s in MODES.items() if s.ardusub_mode is not None
}
#: ArduSub's custom mode names (ArduSub/mode.h Mode::Number), for refusals and the docs.
ARDUSUB_MODE_NAMES: dict[int, str] = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 7: "CIRCLE",
    9: "SURFACE", 16: "POSHOLD", 19: "MANUAL", 20: "MOTOR_DETECT", 21: "SURFTRAK",
}  # fmt: skip
#: The ArduSub modes we do not have, and why (the refusal's STATUSTEXT).
ARDUSUB_REFUSED: dict[int, str] = {
    1: "no body-rate control (ACRO): use STABILIZE",
    3: "no missions (uploads are refused): use GUIDED targets",
    7: "no CIRCLE: it needs a mission-style position controller",
    20: "no motor detection: the thruster layout is in the vehicle config",
    21: "no SURFTRAK: the vehicle has no rangefinder (altitude above the bottom)",
}
_CUSTOM_TO_MODE = {v: k for k, v in ARDUSUB_MODE.items()}
if set(ARDUSUB_REFUSED) & set(_CUSTOM_TO_MODE) or (
    set(ARDUSUB_REFUSED) | set(_CUSTOM_TO_MODE)
) != set(ARDUSUB_MODE_NAMES):
    raise AssertionError("every ArduSub mode is either ours or refused with a reason")


def mode_from_custom(custom_mode: int) -> VehicleMode | None:
    """Our mode for an ArduSub custom mode number, or None if we have none."""
    return _CUSTOM_TO_MODE.get(int(custom_mode))


def mode_refusal(custom_mode: int) -> str:
    """Why ArduSub mode ``custom_mode`` is refused (a STATUSTEXT)."""
    ours = ", ".join(ARDUSUB_MODE_NAMES[c] for c in sorted(_CUSTOM_TO_MODE))
    name = ARDUSUB_MODE_NAMES.get(int(custom_mode))
    if name is None:
        return f"mode {custom_mode} is not an ArduSub mode (ours: {ours})"
    return f"mode {name} ({custom_mode}) not supported: {ARDUSUB_REFUSED[int(custom_mode)]}"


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
#: Failsafes the service arms with (the FAILSAFES table's blocks_arming, read once)
_NOT_BLOCKING = frozenset(f for f, spec in FAILSAFES.items() if not spec.blocks_arming)


@dataclass(frozen=True)
class SensorBits:
    present: int
    enabled: int
    health: int


def sensor_bits(snap: Snapshot, fresh: bool) -> SensorBits:
    """SYS_STATUS ``onboard_control_sensors_*`` from the snapshot.

    Sensors: present (position once seen), enabled, healthy while their source is OK.
    Geofence: not present, healthy (no fence, so never breached).
    AHRS: healthy while roll and pitch are valid. Motor outputs: enabled when armed,
    healthy without a driver or CAN-send failsafe. Control bits (xy, z, attitude, yaw):
    enabled when closed-loop in the mode, healthy when also valid. Pre-arm check: healthy
    when no failsafe that blocks arming is active and the snapshot is fresh.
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
    # no geofence: never breached. ArduPilot keeps this health bit set unless the fence
    # is breached, and MAVProxy's fence module reports "fence breach" when it is clear
    health |= M.MAV_SYS_STATUS_GEOFENCE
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

#: Mean Earth radius (m), for the flat-earth offset of GLOBAL_POSITION_INT from the origin.
EARTH_RADIUS_M = 6_371_000.0
UINT16_MAX = 65535
INT16_MAX = 32767


@dataclass(frozen=True)
class Origin:
    """The local frame's origin on Earth: latitude, longitude (deg), surface AMSL (m)."""

    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0

    def offset(self, north_m: float, east_m: float) -> tuple[int, int]:
        """(lat, lon) in 1e-7 deg of a point north_m, east_m (m) from the origin
        (flat earth: fine over an ROV's tether length)."""
        lat = self.lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
        coslat = max(math.cos(math.radians(self.lat_deg)), 1e-6)
        lon = self.lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * coslat))
        lon = (lon + 180.0) % 360.0 - 180.0
        return round(max(-90.0, min(90.0, lat)) * 1e7), round(lon * 1e7)



class TelemetryEncoder:
    """Telemetry messages from a :class:`Snapshot` (pymavlink message objects).

    Args:
        mav: the pymavlink ``MAVLink`` object whose ``*_encode`` builds the messages.
        max_rps, min_rps: each thruster's full forward / reverse speed (rev/s).
        named_value_dofs: the DOF whose law signals go out as NAMED_VALUE_FLOAT.
        law_signals: the law signal names the active law has (others are not sent).
        origin: where the local frame is on Earth (HOME_POSITION, GLOBAL_POSITION_INT).
    """

    def __init__(
        self,
        mav: mavlink2.MAVLink,
        max_rps: Sequence[float],
        min_rps: Sequence[float],
        named_value_dofs: Sequence[str],
        law_signals: Sequence[str],
        origin: Origin | None = None,
    ) -> None:
        self.mav = mav
        self.max_rps = tuple(max_rps)
        self.min_rps = tuple(min_rps)
        self.origin = origin or Origin()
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

    def global_position(self, snap: Snapshot) -> mavlink2.MAVLink_message | None:
        """GLOBAL_POSITION_INT as ArduSub fills it: ``relative_alt`` = −depth (mm, up is
        positive: QGroundControl's depth), ``alt`` = origin − depth (mm AMSL), lat/lon the
        origin offset by x, y when they are valid (else the origin), velocities (cm/s,
        NED), heading (cdeg, UINT16_MAX without a valid one). Not sent without a valid
        depth."""
        v = snap.valid
        if not v[2]:
            return None
        e, d = snap.eta, snap.eta_dot
        north = float(e[0]) if v[0] and v[1] else 0.0
        east = float(e[1]) if v[0] and v[1] else 0.0
        lat, lon = self.origin.offset(north, east)
        depth = float(e[2])
        rel_mm = round(-depth * 1000.0)
        alt_mm = round((self.origin.alt_m - depth) * 1000.0)

        def cm_s(i: int) -> int:
            return max(-32768, min(32767, round(float(d[i]) * 100.0))) if v[i] else 0

        hdg = UINT16_MAX
        if v[5]:
            hdg = round(math.degrees(float(e[5]) % (2.0 * math.pi)) * 100.0) % 36000
        return self.mav.global_position_int_encode(
            self.boot_ms(snap), lat, lon, alt_mm, rel_mm, cm_s(0), cm_s(1), cm_s(2), hdg,
        )  # fmt: skip

    def altitude(self, snap: Snapshot) -> mavlink2.MAVLink_message | None:
        """ALTITUDE: monotonic, local and relative = −depth (m, up positive), AMSL =
        origin − depth; terrain and bottom clearance NaN (no altimeter). Needs a valid
        depth."""
        if not snap.valid[2]:
            return None
        up = -float(snap.eta[2])
        t_us = int(max(0.0, snap.t - (self.t0 if math.isfinite(self.t0) else snap.t)) * 1e6)
        return self.mav.altitude_encode(
            t_us, up, self.origin.alt_m + up, up, up, math.nan, math.nan
        )

    def battery_status(self, snap: Snapshot) -> mavlink2.MAVLink_message | None:
        """BATTERY_STATUS: the highest driver supply as cell 0 (mV, the total: cells
        unknown), the drivers' current sum (cA); consumed and remaining unknown (−1).
        Not sent while no driver reports a supply."""
        volts = [x for x in snap.driver_V if math.isfinite(x) and x > 0.0]
        if not volts:
            return None
        mv = min(UINT16_MAX - 1, round(max(volts) * 1000.0))
        amps = [x for x in snap.driver_A if math.isfinite(x)]
        ca = max(-1, min(32767, round(sum(amps) * 100.0))) if amps else -1
        cells = [mv] + [UINT16_MAX] * 9
        return self.mav.battery_status_encode(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_UNKNOWN, INT16_MAX, cells, ca,
            -1, -1, -1,
        )  # fmt: skip

    def system_time(self, snap: Snapshot | None, unix_s: float) -> mavlink2.MAVLink_message:
        """SYSTEM_TIME: the wall clock (µs since 1970) and the boot time of the others."""
        ms = self.boot_ms(snap) if snap is not None and snap.filled else 0
        return self.mav.system_time_encode(int(unix_s * 1e6), ms)

    def home_position(self, unix_s: float) -> mavlink2.MAVLink_message:
        """HOME_POSITION: the origin (the local frame's 0, 0, 0 at the surface)."""
        lat, lon = self.origin.offset(0.0, 0.0)
        return self.mav.home_position_encode(
            lat, lon, round(self.origin.alt_m * 1000.0), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
            0.0, 0.0, 0.0, int(unix_s * 1e6),
        )  # fmt: skip

    def extra_named(self, snap: Snapshot, values: Sequence[tuple[bytes, float]]
                    ) -> list[mavlink2.MAVLink_message]:  # fmt: skip
        ms = self.boot_ms(snap) if snap.filled else 0
        return [self.mav.named_value_float_encode(ms, n, float(v)) for n, v in values]


#: AUTOPILOT_VERSION capabilities: MAVLink 2, C-cast float parameters (ArduPilot's), the
#: mission protocol with INT items for missions, fences and rally points (answered with
#: empty lists), COMMAND_INT, local position targets. No FTP: a GCS then uses
#: PARAM_REQUEST_LIST at once (QGroundControl asks FTP only when this bit is set).
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)  # fmt: skip


def autopilot_version(mav: mavlink2.MAVLink, version: Sequence[int],
                      uid: int = 0) -> mavlink2.MAVLink_message:  # fmt: skip
    """AUTOPILOT_VERSION: :data:`CAPABILITIES`, ``flight_sw_version`` = major.minor.patch
    (FIRMWARE_VERSION_TYPE_OFFICIAL)."""
    parts = [int(x) & 0xFF for x in list(version)[:3]] + [0] * (3 - len(version))
    sw = (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
    return mav.autopilot_version_encode(CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                        0, 0, uid)  # fmt: skip
