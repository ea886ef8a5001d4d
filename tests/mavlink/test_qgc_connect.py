"""QGroundControl's connect sequence (tests/mavlink/qgc.py, from QGC's sources): every
request answered before QGC would give up, the plan loads empty, the depth shows."""

from __future__ import annotations

import time

from tests.mavlink.conftest import Rig
from tests.mavlink.gcs import M
from tests.mavlink.qgc import QgcConnect


def test_qgcs_connect_sequence_is_answered(rig: Rig) -> None:
    rig.h.truth.depth_m = 4.0
    qgc = QgcConnect(rig.gcs)
    since = time.monotonic()

    def step() -> bool:
        qgc.step()
        return qgc.done

    rig.until(step, 60.0, "QGC's connect sequence")
    r = qgc.report
    names = [q.name for q in r.requests]
    assert names == [
        "REQUEST_MESSAGE AUTOPILOT_VERSION", "REQUEST_MESSAGE AVAILABLE_MODES",
        "REQUEST_MESSAGE COMPONENT_METADATA", "REQUEST_MESSAGE COMPONENT_INFORMATION",
        "PARAM_REQUEST_LIST", "MISSION_REQUEST_LIST type 0", "MISSION_REQUEST_LIST type 1",
        "MISSION_REQUEST_LIST type 2", "GET_HOME_POSITION",
    ]  # fmt: skip
    assert r.unanswered == [], r.unanswered
    assert r.params_received == r.param_count > 0
    caps = r.capabilities
    assert caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE  # so QGC reads fence and rally
    assert not caps & M.MAV_PROTOCOL_CAPABILITY_FTP  # so it reads parameters the old way
    # the data streams QGC's ArduSub plugin asks for are honoured: ATTITUDE at 20 Hz
    assert rig.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, 30).result == M.MAV_RESULT_ACCEPTED
    mi = rig.wait_for("MESSAGE_INTERVAL", since, lambda m: m.message_id == 30)
    assert mi.interval_us == 50_000
    # and the depth on QGC's panel: GLOBAL_POSITION_INT.relative_alt (mm, up)
    gp = rig.wait_for("GLOBAL_POSITION_INT", time.monotonic())
    assert abs(gp.relative_alt + 4000) < 60
