"""MAVLink FTP, answered as a vehicle with no files: every request gets its NAK.

MAVProxy asks for the parameters over FTP first and falls back to PARAM_REQUEST_LIST
only when FTP fails: unanswered, after its retries (~12 s); NAKed, at once. This vehicle
does not advertise MAV_PROTOCOL_CAPABILITY_FTP (QGroundControl then never asks), and
answers whoever asks anyway, as the protocol says (https://mavlink.io/en/services/ftp.html):

* OpenFileRO, ListDirectory, CalcFileCRC32, RemoveFile, RemoveDirectory, Rename,
  TruncateFile: NAK ``FileNotFound`` (there are no files);
* CreateFile, OpenFileWO, CreateDirectory, WriteFile: NAK ``FileProtected`` (read-only);
* ReadFile, BurstReadFile: NAK ``InvalidSession`` (no file is open);
* TerminateSession, ResetSessions: ACK (nothing to end);
* anything else (ListDirectoryWithTime included): NAK ``UnknownCommand``.

The reply is the request's header with ``seq`` + 1, opcode NAK (129) or ACK (128),
``req_opcode`` = the request's, ``size`` 1 and the error code as data.

A request to open the parameter file (``@PARAM/param.pck``) is a ground station asking
for the parameters: the bridge NAKs it and sends the list as PARAM_VALUEs at once, as
for PARAM_REQUEST_LIST (our choice, not ArduPilot's, which serves the file): MAVProxy
takes unsolicited PARAM_VALUEs, so its list is complete without waiting for its next
one-second check to fall back to PARAM_REQUEST_LIST.
"""

from __future__ import annotations

import struct

__all__ = ["asks_for_parameters", "ftp_reply"]

ACK, NAK = 128, 129
ERR_FAIL, ERR_INVALID_SESSION, ERR_UNKNOWN_COMMAND = 1, 4, 7
ERR_FILE_PROTECTED, ERR_FILE_NOT_FOUND = 9, 10
_NOT_FOUND = {3, 4, 8, 10, 12, 13, 14}
_PROTECTED = {6, 7, 9, 11}
_NO_SESSION = {5, 15}
_ACKED = {1, 2}
_HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst, pad, ofs
PAYLOAD_LEN = 251


def ftp_reply(payload: bytes | list[int]) -> bytes | None:
    """The reply payload (251 bytes) to an FTP request payload, or None if it is too
    short to be one (a malformed request is not answered: it has no sequence number)."""
    data = bytes(payload)
    if len(data) < _HEADER.size:
        return None
    seq, session, opcode, _size, _req, _burst, _pad, offset = _HEADER.unpack_from(data)
    if opcode in _ACKED:
        reply, body = ACK, b""
    elif opcode in _NOT_FOUND:
        reply, body = NAK, bytes([ERR_FILE_NOT_FOUND])
    elif opcode in _PROTECTED:
        reply, body = NAK, bytes([ERR_FILE_PROTECTED])
    elif opcode in _NO_SESSION:
        reply, body = NAK, bytes([ERR_INVALID_SESSION])
    else:
        reply, body = NAK, bytes([ERR_UNKNOWN_COMMAND])
    head = _HEADER.pack((seq + 1) & 0xFFFF, session, reply, len(body), opcode, 0, 0, offset)
    return (head + body).ljust(PAYLOAD_LEN, b"\0")


def asks_for_parameters(payload: bytes | list[int]) -> bool:
    """The request opens ArduPilot's parameter file (``@PARAM/param.pck``, MAVProxy's
    first way to fetch the parameters)."""
    data = bytes(payload)
    if len(data) < _HEADER.size:
        return False
    _seq, _session, opcode, size, *_ = _HEADER.unpack_from(data)
    path = data[_HEADER.size : _HEADER.size + size]
    return opcode == 4 and path.startswith(b"@PARAM/")
