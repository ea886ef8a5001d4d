"""What QGroundControl's ArduSub plugin and MAVProxy ask for, answered as ArduSub answers
it: the mission protocol, FTP, every parameter request, message intervals and data
streams, HOME_POSITION, TIMESYNC, the depth (GLOBAL_POSITION_INT, ALTITUDE), the battery,
the time, SYS_STATUS bits."""

from __future__ import annotations

import math
import struct
import time
from typing import Any

import pytest

from tests.mavlink.conftest import Rig
from tests.mavlink.gcs import M

HDR = struct.Struct("<HBBBBBBI")


def to_gcs(m: object, rig: Rig) -> bool:
    return (m.target_system, m.target_component) == rig.gcs.ids  # type: ignore[attr-defined]


# ---------------------------------------------------------------------------- missions


@pytest.mark.parametrize("mission_type", [0, 1, 2])
def test_a_plan_download_is_an_empty_list(rig: Rig, mission_type: int) -> None:
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.mission_request_list_encode(1, 1, mission_type))
    c = rig.wait_for("MISSION_COUNT", since)
    assert c.count == 0 and c.mission_type == mission_type and to_gcs(c, rig)


def test_an_upload_is_refused_clearly_and_an_empty_one_accepted(rig: Rig) -> None:
    mav = rig.gcs.mav
    since = time.monotonic()
    rig.gcs.send(mav.mission_count_encode(1, 1, 3, 0))
    ack = rig.wait_for("MISSION_ACK", since)
    assert ack.type == M.MAV_MISSION_UNSUPPORTED and to_gcs(ack, rig)
    assert "no missions" in rig.wait_text("upload refused", since)
    for msg, result in ((mav.mission_count_encode(1, 1, 0, 0), M.MAV_MISSION_ACCEPTED),
                        (mav.mission_clear_all_encode(1, 1, 1), M.MAV_MISSION_ACCEPTED),
                        (mav.mission_request_int_encode(1, 1, 0, 0),
                         M.MAV_MISSION_INVALID_SEQUENCE),
                        (mav.mission_item_int_encode(1, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0,
                                                     0, 0), M.MAV_MISSION_UNSUPPORTED)):
        since = time.monotonic()
        rig.gcs.send(msg)
        assert rig.wait_for("MISSION_ACK", since).type == result, msg


# ---------------------------------------------------------------------------- FTP


def test_ftp_gets_a_nak_at_once(rig: Rig) -> None:
    """MAVProxy's first request for the parameters: NAKed, so it falls back at once."""
    name = b"@PARAM/param.pck?withdefaults=1"
    payload = (HDR.pack(7, 0, 4, len(name), 0, 0, 0, 0) + name).ljust(251, b"\0")
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.file_transfer_protocol_encode(0, 1, 1, list(payload)))
    r = rig.wait_for("FILE_TRANSFER_PROTOCOL", since)
    seq, _s, opcode, size, req, *_ = HDR.unpack_from(bytes(r.payload))
    assert (seq, opcode, size, req, r.payload[12]) == (8, 129, 1, 4, 10)  # NAK FileNotFound
    assert (r.target_system, r.target_component) == rig.gcs.ids
    # and what it asked for, the parameters, follow as PARAM_VALUE without a second request
    n = len(rig.bridge.gains) + 39
    rig.until(lambda: len(rig.gcs.messages("PARAM_VALUE", since)) >= n, 3.0, "the list")


# ---------------------------------------------------------------------------- parameters


def param_error(rig: Rig, since: float, name: str) -> object:
    return rig.wait_for("PARAM_ERROR", since, lambda m: m.param_id == name)


def test_an_unknown_parameter_is_answered(rig: Rig) -> None:
    mav = rig.gcs.mav
    since = time.monotonic()
    rig.gcs.send(mav.param_request_read_encode(1, 1, b"FRAME_CONFIG", -1))
    e = param_error(rig, since, "FRAME_CONFIG")
    assert e.error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST and to_gcs(e, rig)
    rig.gcs.send(mav.param_request_read_encode(1, 1, b"", 9999))
    assert rig.wait_for("PARAM_ERROR", since, lambda m: m.param_index == 9999).error == 1
    rig.gcs.send(mav.param_set_encode(1, 1, b"NO_SUCH", 1.0, M.MAV_PARAM_TYPE_REAL32))
    assert param_error(rig, since, "NO_SUCH").error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST
    rig.wait_text("no such parameter", since)


def test_parameters_are_typed(rig: Rig) -> None:
    mav = rig.gcs.mav
    law = rig.svc.pipeline.law
    k = float(law.k[2])
    # a gain is REAL32: an INT32 set is a type mismatch, nothing changes
    since = time.monotonic()
    rig.gcs.send(mav.param_set_encode(1, 1, b"RAFSMC_K_Z", 2.0, M.MAV_PARAM_TYPE_INT32))
    assert param_error(rig, since, "RAFSMC_K_Z").error == 7  # MAV_PARAM_ERROR_TYPE_MISMATCH
    pv = rig.wait_for("PARAM_VALUE", since, lambda m: m.param_id == "RAFSMC_K_Z")
    assert pv.param_value == pytest.approx(k) and pv.param_type == M.MAV_PARAM_TYPE_REAL32
    assert "REAL32" in rig.wait_text("RAFSMC_K_Z is REAL32", since)
    assert float(law.k[2]) == k
    # a button function is INT8, and only ArduSub's values
    since = time.monotonic()
    rig.gcs.send(mav.param_set_encode(1, 1, b"BTN2_FUNCTION", 8.0, M.MAV_PARAM_TYPE_INT8))
    pv = rig.wait_for("PARAM_VALUE", since, lambda m: m.param_id == "BTN2_FUNCTION")
    assert pv.param_value == 8.0 and pv.param_type == M.MAV_PARAM_TYPE_INT8
    since = time.monotonic()
    for bad in (200.0, 7.5, math.nan):
        rig.gcs.send(mav.param_set_encode(1, 1, b"BTN2_FUNCTION", bad, M.MAV_PARAM_TYPE_INT8))

    def btn2(typ: str) -> list[Any]:
        return [m for m in rig.gcs.messages(typ, since) if m.param_id == "BTN2_FUNCTION"]

    # each refusal is a PARAM_ERROR and then the unchanged PARAM_VALUE: wait for all six,
    # or a late answer to the last refusal is taken for the answer to the next set
    rig.until(lambda: len(btn2("PARAM_ERROR")) == 3 and len(btn2("PARAM_VALUE")) == 3, 3.0,
              "3 PARAM_ERROR and 3 PARAM_VALUE")
    assert [m.param_value for m in btn2("PARAM_VALUE")] == [8.0] * 3
    # an integer may be sent as any integer type it fits (as C-cast floats)
    since = time.monotonic()
    rig.gcs.send(mav.param_set_encode(1, 1, b"BTN2_FUNCTION", 7.0, M.MAV_PARAM_TYPE_INT32))
    assert rig.wait_for("PARAM_VALUE", since,
                        lambda m: m.param_id == "BTN2_FUNCTION").param_value == 7.0
    # SYSID_THISMAV is read-only
    since = time.monotonic()
    rig.gcs.send(mav.param_set_encode(1, 1, b"SYSID_THISMAV", 3.0, M.MAV_PARAM_TYPE_INT16))
    assert param_error(rig, since, "SYSID_THISMAV").error == M.MAV_PARAM_ERROR_READ_ONLY
    assert rig.wait_for("PARAM_VALUE", since,
                        lambda m: m.param_id == "SYSID_THISMAV").param_value == 1.0


def test_a_repeated_list_request_is_not_sent_twice(rig: Rig) -> None:
    since = time.monotonic()
    for _ in range(20):
        rig.gcs.send(rig.gcs.mav.param_request_list_encode(1, 1))
    n = len(rig.bridge.gains) + 39
    rig.until(lambda: len(rig.gcs.messages("PARAM_VALUE", since)) >= n, 5.0, "the list")

    def quiet() -> bool:  # the lists have all gone out: nothing for 0.5 s
        return time.monotonic() - rig.gcs.stamped("PARAM_VALUE", since)[-1][0] >= 0.5

    rig.until(quiet, 10.0, "the end of the list")
    got = len(rig.gcs.messages("PARAM_VALUE", since))
    elapsed = time.monotonic() - since
    # merged, not 20 lists (20 × n): a request handled after a parameter went out sends it
    # again, so not a fixed count (a loaded machine takes longer over the 20 requests), but
    # paced (param_rate_per_s over the time taken, + one list) and far from 20 lists
    rate = rig.bridge.cfg.param_rate_per_s
    assert n <= got <= rate * elapsed + n, (got, elapsed)
    assert got <= 10 * n, got


# ---------------------------------------------------------------------------- streams


def test_message_intervals_are_honoured(rig: Rig) -> None:
    since = time.monotonic()
    ack = rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    ack = rig.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    mi = rig.wait_for("MESSAGE_INTERVAL", since)
    assert (mi.message_id, mi.interval_us) == (M.MAVLINK_MSG_ID_ATTITUDE, -1)
    rig.run(0.3)
    quiet = time.monotonic()
    rig.run(0.6)
    assert not rig.gcs.messages("ATTITUDE", quiet)
    assert rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE,
                       0).result == M.MAV_RESULT_ACCEPTED  # back to the default
    back = time.monotonic()
    rig.wait_for("ATTITUDE", back)
    for bad in (math.nan, math.inf, 10.0):  # NaN, inf, 100 kHz
        ack = rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, bad)
        assert ack.result == M.MAV_RESULT_DENIED
    assert rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 1e5).result == \
        M.MAV_RESULT_UNSUPPORTED


def test_a_data_stream_request_is_honoured(rig: Rig) -> None:
    rig.gcs.send(rig.gcs.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTRA1, 0, 0))
    rig.run(0.3)
    quiet = time.monotonic()
    rig.run(0.6)
    assert not rig.gcs.messages("ATTITUDE", quiet)
    assert rig.gcs.messages("VFR_HUD", quiet)  # another group
    rig.gcs.send(rig.gcs.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTRA1, 5, 1))
    rig.wait_for("ATTITUDE", time.monotonic())


def test_home_position_timesync_and_the_version(rig: Rig) -> None:
    since = time.monotonic()
    assert rig.command(M.MAV_CMD_GET_HOME_POSITION).result == M.MAV_RESULT_ACCEPTED
    home = rig.wait_for("HOME_POSITION", since)
    assert (home.latitude, home.longitude, home.x, home.y, home.z) == (0, 0, 0.0, 0.0, 0.0)
    assert rig.command(M.MAV_CMD_REQUEST_MESSAGE, 242).result == M.MAV_RESULT_ACCEPTED
    assert rig.command(M.MAV_CMD_REQUEST_MESSAGE, 30).result == M.MAV_RESULT_ACCEPTED
    assert rig.command(M.MAV_CMD_REQUEST_MESSAGE, 9999).result == M.MAV_RESULT_UNSUPPORTED
    assert rig.command(M.MAV_CMD_REQUEST_MESSAGE, math.nan).result == M.MAV_RESULT_DENIED
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.timesync_encode(0, 123456789))
    ts = rig.wait_for("TIMESYNC", since)
    assert ts.ts1 == 123456789 and ts.tc1 > 0
    since = time.monotonic()
    assert rig.command(M.MAV_CMD_REQUEST_MESSAGE, 148).result == M.MAV_RESULT_ACCEPTED
    av = rig.wait_for("AUTOPILOT_VERSION", since)
    caps = av.capabilities
    assert caps & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert not caps & M.MAV_PROTOCOL_CAPABILITY_FTP  # QGC then reads PARAM_REQUEST_LIST


# ---------------------------------------------------------------------------- telemetry


def test_depth_battery_time_and_fence_as_ardusub(rig: Rig) -> None:
    rig.h.truth.depth_m = 3.0
    rig.run(1.5)
    since = time.monotonic()
    rig.run(0.8)
    gp = rig.gcs.messages("GLOBAL_POSITION_INT", since)[-1]
    assert gp.relative_alt == pytest.approx(-3000, abs=50)  # mm, up positive: QGC's depth
    assert gp.alt == pytest.approx(-3000, abs=50)  # origin at sea level
    alt = rig.gcs.messages("ALTITUDE", since)[-1]
    assert alt.altitude_relative == pytest.approx(-3.0, abs=0.05)
    assert alt.altitude_local == pytest.approx(-3.0, abs=0.05)
    assert math.isnan(alt.bottom_clearance)
    bat = rig.gcs.messages("BATTERY_STATUS", since)[-1]
    assert 0 < bat.voltages[0] < 65535 and bat.voltages[1] == 65535
    assert bat.battery_remaining == -1
    st = rig.gcs.messages("SYSTEM_TIME", since)[-1]
    assert abs(st.time_unix_usec / 1e6 - time.time()) < 5.0
    ss = rig.gcs.messages("SYS_STATUS", since)[-1]
    fence = M.MAV_SYS_STATUS_GEOFENCE
    assert ss.onboard_control_sensors_health & fence  # no fence, never breached
    assert not ss.onboard_control_sensors_present & fence
    names = {m.name for m in rig.gcs.messages("NAMED_VALUE_FLOAT", since)}
    assert {"PilotGain", "InputHold"} <= names  # what QGC's ArduSub plugin shows
