"""QGroundControl's initial connect, emulated from its sources (not from this vehicle's).

What QGroundControl (4.x/5.x, src/Vehicle/InitialConnectStateMachine.cc and the managers it
calls) asks of an ArduSub vehicle after the first HEARTBEAT, in order, each with QGC's own
wait and retry count:

1. REQUEST_MESSAGE AUTOPILOT_VERSION (COMMAND_LONG to component 1): a COMMAND_ACK, then
   the message (Vehicle::requestMessage: the ack within ~1 s, 3 tries).
2. PROTOCOL_VERSION: skipped for ArduPilot firmware.
3. Standard modes: REQUEST_MESSAGE AVAILABLE_MODES (435); any ACK ends it (QGC falls back
   to the firmware plugin's mode list).
4. Component information: REQUEST_MESSAGE COMPONENT_METADATA (397), then
   COMPONENT_INFORMATION (395); any ACK ends each.
5. Parameters (ParameterManager): PARAM_REQUEST_LIST, the first PARAM_VALUE within 5 s
   (kInitialRequestTimeoutMsDefault), the rest with at most 3 s between them
   (kWaitingParamTimeoutMsDefault); missing indices re-read with PARAM_REQUEST_READ (1 s,
   kWaitForParamValueAckMs, 2 retries).
6. Mission, fence, rally (PlanManager, _ackTimeoutMilliseconds 1500 ms, _maxRetryCount 5):
   MISSION_REQUEST_LIST of type 0, 1 and 2, each answered by a MISSION_COUNT. (The fence
   and rally reads happen when AUTOPILOT_VERSION says MISSION_FENCE / MISSION_RALLY.)
7. Then, as the ArduSub plugin does (ArduSubFirmwarePlugin::initializeStreamRates): seven
   REQUEST_DATA_STREAM (no answer is defined: the rates change), and the home position
   (MAV_CMD_GET_HOME_POSITION / REQUEST_MESSAGE HOME_POSITION).

The emulator records, for every request, how many tries it took and whether an answer
came before QGC would have given up.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from tests.mavlink.gcs import GcsClient, M

#: QGC's waits (s) and tries.
COMMAND_WAIT_S, COMMAND_TRIES = 1.0, 3
PARAM_FIRST_WAIT_S, PARAM_GAP_WAIT_S, PARAM_READ_WAIT_S, PARAM_READ_TRIES = 5.0, 3.0, 1.0, 3
PLAN_WAIT_S, PLAN_TRIES = 1.5, 5
AVAILABLE_MODES, COMPONENT_METADATA, COMPONENT_INFORMATION = 435, 397, 395


@dataclass
class Request:
    name: str
    tries: int = 0
    answered: bool = False
    gave_up: bool = False
    waited_s: float = 0.0  # from the first try to the answer


@dataclass
class QgcReport:
    requests: list[Request] = field(default_factory=list)
    param_count: int = 0
    params_received: int = 0
    capabilities: int = 0

    @property
    def unanswered(self) -> list[Request]:
        return [r for r in self.requests if not r.answered]


class QgcConnect:
    """QGC's connect sequence against one vehicle, stepped by :meth:`step` (the test's
    loop), finished when :attr:`done`."""

    def __init__(self, gcs: GcsClient, target: tuple[int, int] = (1, 1)) -> None:
        self.gcs = gcs
        self.target = target
        self.report = QgcReport()
        self._steps: list[Callable[[], bool]] = [
            self._autopilot_version, self._standard_modes, self._comp_info,
            self._parameters, *(self._plan(t) for t in (0, 1, 2)), self._streams_and_home,
        ]  # fmt: skip
        self._i = 0
        self._state: dict[str, Any] = {}
        self.done = False

    # ---- helpers

    def _since(self) -> float:
        return float(self._state.setdefault("since", time.monotonic()))

    def _command(self, name: str, cmd: int, *params: float,
                 also: Callable[[float], bool] | None = None) -> bool:  # fmt: skip
        """A COMMAND_LONG, retried as QGC does; True when this step is over."""
        st = self._state
        req: Request = st.get("req") or Request(name)
        if "req" not in st:
            st["req"] = req
            self.report.requests.append(req)
        now = time.monotonic()
        if req.tries == 0 or (now - st["sent"] > COMMAND_WAIT_S and not st.get("acked")):
            if req.tries >= COMMAND_TRIES:
                req.gave_up = True
                return True
            p = list(params) + [0.0] * (7 - len(params))
            st["sent"] = now
            st.setdefault("first", now)
            self.gcs.send(self.gcs.mav.command_long_encode(*self.target, cmd, req.tries, *p))
            req.tries += 1
        acks = [a for a in self.gcs.messages("COMMAND_ACK", st["first"]) if a.command == cmd]
        if acks:
            st["acked"] = True
            if also is None or acks[0].result != M.MAV_RESULT_ACCEPTED or also(st["first"]):
                req.answered = True
                req.waited_s = now - st["first"]
                return True
            if now - st["sent"] > COMMAND_WAIT_S:  # acked, the message never came
                req.gave_up = True
                return True
        return False

    def step(self) -> None:
        if self.done:
            return
        if self._steps[self._i]():
            self._i += 1
            self._state = {}
            if self._i == len(self._steps):
                self.done = True

    # ---- the states

    def _autopilot_version(self) -> bool:
        def got(since: float) -> bool:
            av = self.gcs.messages("AUTOPILOT_VERSION", since)
            if av:
                self.report.capabilities = int(av[0].capabilities)
            return bool(av)

        return self._command("REQUEST_MESSAGE AUTOPILOT_VERSION", M.MAV_CMD_REQUEST_MESSAGE,
                             M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, also=got)  # fmt: skip

    def _standard_modes(self) -> bool:
        return self._command("REQUEST_MESSAGE AVAILABLE_MODES", M.MAV_CMD_REQUEST_MESSAGE,
                             AVAILABLE_MODES)  # fmt: skip

    def _comp_info(self) -> bool:
        st = self._state
        if not st.get("metadata_done"):
            if self._command("REQUEST_MESSAGE COMPONENT_METADATA", M.MAV_CMD_REQUEST_MESSAGE,
                             COMPONENT_METADATA):  # fmt: skip
                self._state = {"metadata_done": True}
            return False
        return self._command("REQUEST_MESSAGE COMPONENT_INFORMATION", M.MAV_CMD_REQUEST_MESSAGE,
                             COMPONENT_INFORMATION)  # fmt: skip

    def _parameters(self) -> bool:
        st = self._state
        now = time.monotonic()
        if "req" not in st:
            st["req"] = Request("PARAM_REQUEST_LIST", tries=1)
            self.report.requests.append(st["req"])
            st["first"] = st["last"] = now
            self.gcs.send(self.gcs.mav.param_request_list_encode(*self.target))
        req: Request = st["req"]
        values = self.gcs.messages("PARAM_VALUE", st["first"])
        if values:
            count = values[0].param_count
            have = {v.param_index for v in values}
            self.report.param_count, self.report.params_received = count, len(have)
            if len(values) != st.get("n", 0):
                st["n"], st["last"] = len(values), now
            if len(have) >= count:
                req.answered = True
                req.waited_s = now - st["first"]
                return True
            if now - st["last"] > PARAM_GAP_WAIT_S:  # re-read the missing ones
                missing = sorted(set(range(count)) - have)
                if st.get("rereads", 0) >= PARAM_READ_TRIES:
                    req.gave_up = True
                    return True
                st["rereads"] = st.get("rereads", 0) + 1
                for i in missing:
                    self.gcs.send(self.gcs.mav.param_request_read_encode(*self.target, b"", i))
                st["last"] = now
            return False
        if now - st["first"] > PARAM_FIRST_WAIT_S:
            req.gave_up = True
            return True
        return False

    def _plan(self, mission_type: int) -> Callable[[], bool]:
        def run() -> bool:
            st = self._state
            name = f"MISSION_REQUEST_LIST type {mission_type}"
            if "req" not in st:
                st["req"] = Request(name)
                self.report.requests.append(st["req"])
            req: Request = st["req"]
            now = time.monotonic()
            if req.tries == 0 or now - st["sent"] > PLAN_WAIT_S:
                if req.tries >= PLAN_TRIES:
                    req.gave_up = True  # "Mission request list failed, maximum retries"
                    return True
                st["sent"] = now
                st.setdefault("first", now)
                self.gcs.send(self.gcs.mav.mission_request_list_encode(*self.target,
                                                                       mission_type))
                req.tries += 1
            counts = [c for c in self.gcs.messages("MISSION_COUNT", st["first"])
                      if c.mission_type == mission_type]  # fmt: skip
            if counts:
                req.answered = True
                req.waited_s = now - st["first"]
                return True
            return False

        return run

    def _streams_and_home(self) -> bool:
        st = self._state
        if not st.get("streams"):
            st["streams"] = True
            for sid, hz in ((M.MAV_DATA_STREAM_RAW_SENSORS, 2), (M.MAV_DATA_STREAM_EXTENDED_STATUS,
                            2), (M.MAV_DATA_STREAM_RC_CHANNELS, 2), (M.MAV_DATA_STREAM_POSITION,
                            3), (M.MAV_DATA_STREAM_EXTRA1, 20), (M.MAV_DATA_STREAM_EXTRA2, 10),
                            (M.MAV_DATA_STREAM_EXTRA3, 3)):  # fmt: skip
                self.gcs.send(self.gcs.mav.request_data_stream_encode(*self.target, sid, hz, 1))

        def home(since: float) -> bool:
            return bool(self.gcs.messages("HOME_POSITION", since))

        return self._command("GET_HOME_POSITION", M.MAV_CMD_GET_HOME_POSITION, also=home)
