"""Exception hierarchy of :mod:`firmware_iface`.

One root, two layers::

    FirmwareIfaceError
    ├── ProtocolError          codec layer (sans-I/O): bytes <-> typed values
    │   ├── EncodeError        a value cannot be represented on the wire (NaN, inf, range)
    │   │   └── CommandRangeError   thruster speed command refused (never a NaN on the bus)
    │   └── DatabaseError      the DBC file does not describe the frames this code expects
    └── LinkError              transport layer: opening a port/bus failed
        └── LinkClosedError    a link was used after close()/shutdown()

Decoders never raise on bad input bytes: they count rejections instead (see
``board_protocol.DecoderStats`` and ``thruster_protocol.BusDecoderStats``). Transports never
raise on I/O failures after a successful open: they count them and report a state.
"""

from __future__ import annotations

__all__ = [
    "CommandRangeError",
    "DatabaseError",
    "EncodeError",
    "FirmwareIfaceError",
    "LinkClosedError",
    "LinkError",
    "ProtocolError",
]


class FirmwareIfaceError(Exception):
    """Root of every exception raised on purpose by :mod:`firmware_iface`."""


class ProtocolError(FirmwareIfaceError):
    """A codec (sans-I/O) error."""


class EncodeError(ProtocolError, ValueError):
    """A value cannot be encoded: not finite, out of the wire range, or of the wrong type."""


class CommandRangeError(EncodeError):
    """A thruster speed command is NaN, infinite, out of range or of the wrong shape."""


class DatabaseError(ProtocolError):
    """The CAN database (DBC) does not match the frame layout this package expects."""


class LinkError(FirmwareIfaceError):
    """A transport could not be opened."""


class LinkClosedError(LinkError):
    """A transport was used after it was closed."""
