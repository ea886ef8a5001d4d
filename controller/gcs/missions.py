"""The mission protocol, answered as a vehicle that flies no missions.

QGroundControl reads the plan at connect (MISSION_REQUEST_LIST for the mission, the fence
and the rally points; ~1.5 s per try, 5 tries, then "Mission request list failed,
maximum retries exceeded"). This vehicle has no AUTO mode: its references are the
GUIDED targets and the missions of the service's own files. So:

* a download is an empty list (MISSION_COUNT 0, the list's type echoed);
* an upload (MISSION_COUNT > 0) is refused at once: MISSION_ACK
  ``MAV_MISSION_UNSUPPORTED`` and a STATUSTEXT saying why; an empty upload (count 0) and
  MISSION_CLEAR_ALL are accepted (there is nothing to clear);
* an item asked for (MISSION_REQUEST[_INT]) does not exist: ``MAV_MISSION_INVALID_SEQUENCE``;
  an item sent without an upload: ``MAV_MISSION_UNSUPPORTED``;
* MISSION_SET_CURRENT: MISSION_CURRENT with 0 items.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from controller.gcs.context import Outbox

__all__ = ["MissionHandler"]

M = mavlink2
_TYPES = {0: "mission", 1: "fence", 2: "rally point"}
WHY = "mission upload refused: this vehicle flies no missions (no AUTO); use GUIDED targets"


class MissionHandler:
    def __init__(self, outbox: Outbox, for_us: Callable[[int, int | None], bool]) -> None:
        self.out = outbox
        self.mav = outbox.mav
        self.for_us = for_us

    @staticmethod
    def _type(m: Any) -> int:
        t = int(getattr(m, "mission_type", 0))
        return t if t in _TYPES or t == M.MAV_MISSION_TYPE_ALL else 0

    def _ack(self, m: Any, result: int) -> None:
        self.out.send(self.mav.mission_ack_encode(
            m.get_srcSystem(), m.get_srcComponent(), result, self._type(m)))  # fmt: skip

    def on_request_list(self, m: Any) -> None:
        if not self.for_us(m.target_system, m.target_component):
            return
        self.out.send(self.mav.mission_count_encode(
            m.get_srcSystem(), m.get_srcComponent(), 0, self._type(m)))  # fmt: skip

    def on_count(self, m: Any) -> None:
        if not self.for_us(m.target_system, m.target_component):
            return
        if int(m.count) == 0:
            self._ack(m, M.MAV_MISSION_ACCEPTED)
            return
        self._ack(m, M.MAV_MISSION_UNSUPPORTED)
        what = _TYPES.get(self._type(m), "mission")
        self.out.text(M.MAV_SEVERITY_WARNING, WHY.replace("mission upload", f"{what} upload"))

    def on_clear_all(self, m: Any) -> None:
        if self.for_us(m.target_system, m.target_component):
            self._ack(m, M.MAV_MISSION_ACCEPTED)

    def on_request(self, m: Any) -> None:  # MISSION_REQUEST and MISSION_REQUEST_INT
        if self.for_us(m.target_system, m.target_component):
            self._ack(m, M.MAV_MISSION_INVALID_SEQUENCE)

    def on_item(self, m: Any) -> None:  # MISSION_ITEM and MISSION_ITEM_INT
        if self.for_us(m.target_system, m.target_component):
            self._ack(m, M.MAV_MISSION_UNSUPPORTED)

    def on_set_current(self, m: Any) -> None:
        if self.for_us(m.target_system, m.target_component):
            self.out.send(self.mav.mission_current_encode(0))
