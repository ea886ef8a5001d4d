"""Configuration of the MAVLink ground-station bridge (``[mavlink]``, docs/mavlink.md).

Kept apart from :mod:`controller.gcs.bridge` so that :mod:`controller.config` can hold a
:class:`MavlinkConfig` without importing pymavlink.

The signing key file holds a passphrase; the key is SHA-256 of its ASCII bytes, exactly
what MAVProxy's ``signing setup <passphrase>`` / ``signing key <passphrase>`` derive.
"""

from __future__ import annotations

import enum
import hashlib
import os
import stat
from dataclasses import dataclass
from pathlib import Path

from controller.config.loader import ConfigValueError, bounded
from controller.dof import DOF_NAMES

__all__ = [
    "DEFAULT_BUTTONS",
    "ButtonFunction",
    "MavlinkConfig",
    "SigningKeyError",
    "load_signing_key",
    "passphrase_to_key",
    "read_passphrase",
]

#: Longest passphrase accepted (MAVProxy has no limit; a line, not a document).
MAX_PASSPHRASE_LEN = 256


class SigningKeyError(ValueError):
    """The signing key file is missing, unreadable or not a usable passphrase."""


def passphrase_to_key(passphrase: str) -> bytes:
    """The 32-byte MAVLink 2 signing key: SHA-256 of the ASCII passphrase (as MAVProxy)."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def read_passphrase(path: str | Path) -> str:
    """The passphrase in ``path``: one line of printable ASCII without spaces.

    Surrounding whitespace (the trailing newline) is dropped. MAVProxy takes the
    passphrase as one command argument, so it cannot hold spaces; it hashes ASCII.

    Raises:
        SigningKeyError: missing, unreadable, empty, several lines, spaces, non-ASCII.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"cannot read {p}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        raise SigningKeyError(f"{p}: the passphrase must be ASCII") from None
    phrase = text.strip()
    if not phrase:
        raise SigningKeyError(f"{p}: empty (it must hold a passphrase)")
    if len(phrase) > MAX_PASSPHRASE_LEN:
        raise SigningKeyError(f"{p}: passphrase longer than {MAX_PASSPHRASE_LEN} characters")
    if any(c.isspace() for c in phrase):
        raise SigningKeyError(f"{p}: one passphrase on one line, without spaces")
    if not phrase.isprintable():
        raise SigningKeyError(f"{p}: the passphrase must be printable ASCII")
    return phrase


def load_signing_key(path: str | Path) -> bytes:
    """Read the passphrase in ``path`` and return the 32-byte key (see :func:`read_passphrase`)."""
    return passphrase_to_key(read_passphrase(path))


def key_file_is_private(path: str | Path) -> bool:
    """True if neither group nor others may read ``path`` (mode 0600 or stricter)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not mode & (stat.S_IRGRP | stat.S_IROTH | stat.S_IWGRP | stat.S_IWOTH)


class ButtonFunction(enum.IntEnum):
    """ArduSub's joystick button functions by their BTNn_FUNCTION value
    (libraries/AP_JSButton/AP_JSButton.h); controller.gcs.joystick says which act here."""

    DISABLED = 0
    SHIFT = 1
    ARM_TOGGLE = 2
    ARM = 3
    DISARM = 4
    MODE_MANUAL = 5
    MODE_STABILIZE = 6
    MODE_DEPTH_HOLD = 7
    MODE_POSHOLD = 8
    MODE_AUTO = 9
    MODE_CIRCLE = 10
    MODE_GUIDED = 11
    MODE_ACRO = 12
    MODE_SURFTRAK = 13
    MOUNT_CENTER = 21
    MOUNT_TILT_UP = 22
    MOUNT_TILT_DOWN = 23
    CAMERA_TRIGGER = 24
    CAMERA_SOURCE_TOGGLE = 25
    MOUNT_PAN_RIGHT = 26
    MOUNT_PAN_LEFT = 27
    LIGHTS1_CYCLE = 31
    LIGHTS1_BRIGHTER = 32
    LIGHTS1_DIMMER = 33
    LIGHTS2_CYCLE = 34
    LIGHTS2_BRIGHTER = 35
    LIGHTS2_DIMMER = 36
    GAIN_TOGGLE = 41
    GAIN_INC = 42
    GAIN_DEC = 43
    TRIM_ROLL_INC = 44
    TRIM_ROLL_DEC = 45
    TRIM_PITCH_INC = 46
    TRIM_PITCH_DEC = 47
    INPUT_HOLD_SET = 48
    ROLL_PITCH_TOGGLE = 49
    RELAY_1_ON = 51
    RELAY_1_OFF = 52
    RELAY_1_TOGGLE = 53
    RELAY_2_ON = 54
    RELAY_2_OFF = 55
    RELAY_2_TOGGLE = 56
    RELAY_3_ON = 57
    RELAY_3_OFF = 58
    RELAY_3_TOGGLE = 59
    SERVO_1_INC = 61
    SERVO_1_DEC = 62
    SERVO_1_MIN = 63
    SERVO_1_MAX = 64
    SERVO_1_CENTER = 65
    SERVO_2_INC = 66
    SERVO_2_DEC = 67
    SERVO_2_MIN = 68
    SERVO_2_MAX = 69
    SERVO_2_CENTER = 70
    SERVO_3_INC = 71
    SERVO_3_DEC = 72
    SERVO_3_MIN = 73
    SERVO_3_MAX = 74
    SERVO_3_CENTER = 75
    CUSTOM_1 = 91
    CUSTOM_2 = 92
    CUSTOM_3 = 93
    CUSTOM_4 = 94
    CUSTOM_5 = 95
    CUSTOM_6 = 96


_B = ButtonFunction
#: ArduSub's default FUNCTION of buttons 0…15 (ArduSub/joystick.cpp default_js_buttons).
DEFAULT_BUTTONS: tuple[int, ...] = (
    _B.DISABLED, _B.MODE_MANUAL, _B.MODE_DEPTH_HOLD, _B.MODE_STABILIZE,
    _B.DISARM, _B.SHIFT, _B.ARM, _B.MOUNT_CENTER,
    _B.INPUT_HOLD_SET, _B.MOUNT_TILT_DOWN, _B.MOUNT_TILT_UP, _B.GAIN_INC,
    _B.GAIN_DEC, _B.LIGHTS1_DIMMER, _B.LIGHTS1_BRIGHTER, _B.DISABLED,
)  # fmt: skip
_BUTTON_VALUES = frozenset(int(b) for b in ButtonFunction)


#: Connection kinds (pymavlink's), each followed by HOST:PORT.
_NET_KINDS = ("udpin", "udpout", "udp", "tcp", "tcpin")


def address_problem(address: str) -> str | None:
    """Why ``address`` is not a connection string we can open, or None.

    ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``udp:HOST:PORT``, ``tcp:HOST:PORT``,
    ``tcpin:HOST:PORT``, or a serial device path (``/dev/ttyUSB0``, ``/dev/ttyUSB0,57600``).
    """
    a = address.strip()
    expected = ("expected udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT "
                f"or a serial device path (/dev/...), got {address!r}")  # fmt: skip
    if not a:
        return expected
    kind, sep, rest = a.partition(":")
    if sep and kind in _NET_KINDS:
        host, sep2, port = rest.rpartition(":")
        if not sep2 or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            return expected
        return None
    if a.startswith("/") or a.upper().startswith("COM"):
        return None
    return expected


@dataclass(frozen=True)
class MavlinkConfig:
    """The ground-station link: address, ids, telemetry rates, GCS failsafe, signing.

    Rates are in Hz on the wall clock of the bridge's thread; 0 disables a message
    (HEARTBEAT cannot be disabled).
    """

    enabled: bool = False
    # pymavlink connection string: udpout:HOST:PORT (we send to the GCS, it answers to our
    # port), udpin:HOST:PORT (we listen), tcp:HOST:PORT, or a serial device
    address: str = "udpout:127.0.0.1:14550"
    source_system: int = bounded(1, ge=1, le=254)  # our MAVLink system id
    source_component: int = bounded(1, ge=1, le=255)  # MAV_COMP_ID_AUTOPILOT1
    gcs_system_id: int = bounded(255, ge=1, le=255)  # the only system that may command
    heartbeat_hz: float = bounded(1.0, ge=0.2, le=10.0)
    attitude_hz: float = bounded(10.0, ge=0.0, le=50.0)
    scaled_pressure_hz: float = bounded(5.0, ge=0.0, le=50.0)
    local_position_hz: float = bounded(5.0, ge=0.0, le=50.0)
    vfr_hud_hz: float = bounded(4.0, ge=0.0, le=50.0)
    sys_status_hz: float = bounded(1.0, ge=0.0, le=10.0)
    servo_output_hz: float = bounded(4.0, ge=0.0, le=50.0)
    position_target_hz: float = bounded(4.0, ge=0.0, le=50.0)
    named_value_hz: float = bounded(2.0, ge=0.0, le=20.0)  # per name
    # DOF whose controller internals go out as NAMED_VALUE_FLOAT (x y z roll pitch yaw)
    named_value_dofs: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
    # no HEARTBEAT from gcs_system_id for this long (after one was seen): the failsafe, s
    gcs_timeout_s: float = bounded(5.0, gt=0.0, le=60.0)
    # "" = no signing; else a file holding the passphrase (docs/mavlink.md)
    signing_key_file: str = ""
    # without a key: act on unsigned commands (True) or be telemetry-only (False)
    allow_unsigned_when_no_key: bool = True
    # the loop's snapshot older than this: HEARTBEAT says EMERGENCY, state messages stop, s
    stale_after_s: float = bounded(0.5, gt=0.0, le=10.0)
    # a command the loop has not run within this is dropped and answered FAILED, s
    command_timeout_s: float = bounded(1.0, gt=0.0, le=10.0)
    # a live gain stays within [configured / f, configured × f]; 1 makes them read-only
    param_range_factor: float = bounded(4.0, ge=1.0, le=100.0)
    global_position_hz: float = bounded(5.0, ge=0.0, le=50.0)  # GLOBAL_POSITION_INT
    altitude_hz: float = bounded(5.0, ge=0.0, le=50.0)  # ALTITUDE
    system_time_hz: float = bounded(1.0, ge=0.0, le=10.0)  # SYSTEM_TIME
    battery_hz: float = bounded(1.0, ge=0.0, le=10.0)  # BATTERY_STATUS
    # the bridge in its own process (true), talking to the loop through a pipe and shared
    # memory, or in a thread of the service's process (false: tests, tools)
    separate_process: bool = True
    process_nice: int = bounded(5, ge=0, le=19)  # the bridge process's niceness (Linux)
    # peers: sources of a valid (signed, with a key) packet; with udpin the destinations
    max_peers: int = bounded(8, ge=1, le=64)
    peer_timeout_s: float = bounded(10.0, gt=0.0, le=3600.0)  # a silent peer is dropped
    peer_rate_per_s: float = bounded(500.0, gt=0.0, le=100_000.0)  # datagrams per peer
    crowd_rate_per_s: float = bounded(200.0, gt=0.0, le=100_000.0)  # all other sources
    param_rate_per_s: float = bounded(500.0, gt=0.0, le=10_000.0)  # PARAM_VALUE of a list
    # an RC_CHANNELS_OVERRIDE stays in force this long after the last one (ArduPilot's
    # RC_OVERRIDE_TIME), s
    rc_override_timeout_s: float = bounded(3.0, gt=0.0, le=10.0)
    # the vehicle's own telemetry log (MAVLink .tlog: everything sent, everything accepted)
    tlog: str = ""
    tlog_max_MiB: float = bounded(256.0, gt=0.0, le=65536.0)  # then it stops (counted)
    # the local frame's origin (the dive site): HOME_POSITION, GLOBAL_POSITION_INT lat/lon
    origin_lat_deg: float = bounded(0.0, ge=-90.0, le=90.0)
    origin_lon_deg: float = bounded(0.0, ge=-180.0, le=180.0)
    origin_alt_m: float = bounded(0.0, ge=-1000.0, le=10_000.0)  # the surface, AMSL (m)
    # joystick (MANUAL_CONTROL.buttons): each button's ArduSub function, and with shift
    buttons: tuple[int, ...] = bounded(DEFAULT_BUTTONS, length=16, ge=0, le=255)
    shift_buttons: tuple[int, ...] = bounded((0,) * 16, length=16, ge=0, le=255)
    # the pilot gain (ArduSub JS_GAIN_*): a fraction of [pilot] max_wrench per full stick
    pilot_gain: float = bounded(1.0, ge=0.1, le=1.0)
    pilot_gain_min: float = bounded(0.25, ge=0.1, le=0.8)
    pilot_gain_max: float = bounded(1.0, ge=0.1, le=1.0)
    pilot_gain_steps: int = bounded(4, ge=1, le=10)

    def __post_init__(self) -> None:
        why = address_problem(self.address)
        if why is not None:
            raise ConfigValueError("address", why)
        if self.gcs_system_id == self.source_system:
            raise ConfigValueError("gcs_system_id", "must differ from source_system")
        for i, name in enumerate(self.named_value_dofs):
            if name not in DOF_NAMES:
                raise ConfigValueError(
                    f"named_value_dofs[{i}]", f"must be one of {list(DOF_NAMES)} (got {name!r})"
                )
        for key in ("buttons", "shift_buttons"):
            for i, v in enumerate(getattr(self, key)):
                if v not in _BUTTON_VALUES:
                    raise ConfigValueError(f"{key}[{i}]", f"{v} is not an ArduSub button "
                                           "function (AP_JSButton.h)")  # fmt: skip
        if not self.pilot_gain_min <= self.pilot_gain_max:
            raise ConfigValueError("pilot_gain_min", "must be <= pilot_gain_max")
        if self.signing_key_file:
            try:
                read_passphrase(self.signing_key_file)
            except SigningKeyError as exc:
                raise ConfigValueError("signing_key_file", str(exc)) from None

    @property
    def signing(self) -> bool:
        """A signing key is configured."""
        return bool(self.signing_key_file)

    @property
    def accepts_commands(self) -> bool:
        """Commands are acted on: signed ones with a key, else only if allowed unsigned."""
        return self.signing or self.allow_unsigned_when_no_key
