"""Firmware interfaces of the Ariana-I ROV: bytes on a wire <-> typed, timestamped values.

Data path, by file (normative wire description: ``docs/protocol.md``):

* sensor board, serial: ``board_protocol`` (sans-I/O codec: COBS + CRC-16 frames,
  ``BoardDecoder``, ``encode``) → ``serial_link`` (pyserial transport, ``SerialLink``);
* thrusters, CAN: ``config/ariana-i.dbc`` → ``thruster_protocol`` (sans-I/O, cantools:
  command encoder, bus decoder, counter/checksum validator) → ``can_link`` (python-can
  transport, ``CanLink``); ``driver_gate``: the drivers' own acceptance, arming and
  watchdog rules, compiled over a bank of drivers (the HIL's emulated drivers run them);
* ``errors``: the one exception hierarchy; ``bench``: hot-path measurements for ``rov-bench``.

Submodules are imported explicitly (``from firmware_iface.serial_link import SerialLink``) so
that a serial-only user does not import cantools.
"""

# before any module here imports numba: its cache follows every source file, not only the
# kernel's own (firmware_iface.jit_cache)
from firmware_iface import jit_cache as _jit_cache

_jit_cache.configure()

from firmware_iface.errors import (  # noqa: E402
    CommandRangeError,
    DatabaseError,
    EncodeError,
    FirmwareIfaceError,
    LinkClosedError,
    LinkError,
    ProtocolError,
)

__all__ = [
    "CommandRangeError",
    "DatabaseError",
    "EncodeError",
    "FirmwareIfaceError",
    "LinkClosedError",
    "LinkError",
    "ProtocolError",
]
