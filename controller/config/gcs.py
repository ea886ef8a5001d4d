"""Configuration of the MAVLink ground-station bridge (``[mavlink]``, docs/mavlink.md).

Kept apart from :mod:`controller.gcs.bridge` so that :mod:`controller.config` can hold a
:class:`MavlinkConfig` without importing pymavlink.

The signing key file holds a passphrase; the key is SHA-256 of its ASCII bytes, exactly
what MAVProxy's ``signing setup <passphrase>`` / ``signing key <passphrase>`` derive.
"""

from __future__ import annotations

import hashlib
import os
import stat
from dataclasses import dataclass
from pathlib import Path

from controller.config.loader import ConfigValueError, bounded
from controller.dof import DOF_NAMES

__all__ = [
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

    def __post_init__(self) -> None:
        if not self.address.strip():
            raise ConfigValueError(
                "address", "must name a connection (e.g. udpout:127.0.0.1:14550)"
            )
        if self.gcs_system_id == self.source_system:
            raise ConfigValueError("gcs_system_id", "must differ from source_system")
        for i, name in enumerate(self.named_value_dofs):
            if name not in DOF_NAMES:
                raise ConfigValueError(
                    f"named_value_dofs[{i}]", f"must be one of {list(DOF_NAMES)} (got {name!r})"
                )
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
