"""The MAVLink parameter protocol over a :class:`~controller.gcs.params.ParamTable`.

Every request is answered (https://mavlink.io/en/services/parameter.html):

* PARAM_REQUEST_LIST: every parameter as PARAM_VALUE, paced at ``rate_per_s`` so that
  the list cannot flood the link; a list asked for again while one is going out is not
  sent twice (the requests merge);
* PARAM_REQUEST_READ by name or index: its PARAM_VALUE, or PARAM_ERROR
  ``MAV_PARAM_ERROR_DOES_NOT_EXIST`` (MAVLink's answer for an unknown one, which
  QGroundControl takes as final instead of retrying);
* PARAM_SET: the value is checked against the parameter's type (as sent: C-cast
  float32, ArduPilot's encoding), its range or allowed values; refused → PARAM_ERROR
  (``VALUE_OUT_OF_RANGE``, ``READ_ONLY``, ``DOES_NOT_EXIST`` or type mismatch), then
  PARAM_VALUE with the value in use, and a STATUSTEXT saying why. A gain is applied on
  the loop's thread and its PARAM_VALUE sent when the loop has done it.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from controller.gcs.channel import Reply, SetGain
from controller.gcs.context import LoopRequests, Outbox
from controller.gcs.link import Budget
from controller.gcs.params import ParamKind, ParamSpec, ParamTable

__all__ = ["MAV_PARAM_ERROR_TYPE_MISMATCH", "ParamServer"]

log = logging.getLogger("rov.gcs")
M = mavlink2

#: common.xml MAV_PARAM_ERROR_TYPE_MISMATCH (newer than pymavlink's enum here).
MAV_PARAM_ERROR_TYPE_MISMATCH = 7


class ParamServer:
    """Answers the parameter messages for ``table``.

    Args:
        table: the parameters and their values.
        outbox, requests: the way out and the way to the loop (gains).
        for_us: the addressing check (counts what is not for us).
        on_local_change: called with the name after a LOCAL parameter changed.
        rate_per_s: PARAM_VALUEs of a list sent per second at most.
        now: the bridge's clock at creation (s).
    """

    def __init__(
        self,
        table: ParamTable,
        outbox: Outbox,
        requests: LoopRequests,
        for_us: Callable[[int, int | None], bool],
        on_local_change: Callable[[str], None],
        rate_per_s: float,
        now: float,
    ) -> None:
        self.table = table
        self.out = outbox
        self.mav = outbox.mav
        self.requests = requests
        self.for_us = for_us
        self.on_local_change = on_local_change
        self._pending: deque[int] = deque()
        self._queued: set[int] = set()
        self._budget = Budget(rate_per_s, max(1.0, rate_per_s / 10.0), now)

    # ---- out

    def send_value(self, spec: ParamSpec) -> None:
        i = self.table.index[spec.name]
        self.out.send(self.mav.param_value_encode(
            spec.name.encode("ascii"), self.table.values[i], spec.type, len(self.table), i))

    def _error(self, m: Any, name: str, index: int, error: int) -> None:
        self.out.send(self.mav.param_error_encode(
            m.get_srcSystem(), m.get_srcComponent(), name.encode("ascii", "replace")[:16],
            index, error))  # fmt: skip

    # ---- list

    def on_request_list(self, m: Any) -> None:
        if not self.for_us(m.target_system, m.target_component):
            return
        self.send_list()

    def send_list(self) -> None:
        """Queue every parameter (paced by :meth:`tick`; one already queued is not twice)."""
        for i in range(len(self.table)):
            if i not in self._queued:
                self._queued.add(i)
                self._pending.append(i)

    @property
    def sending(self) -> bool:
        return bool(self._pending)

    def tick(self, now: float) -> None:
        while self._pending and self._budget.take(now):
            i = self._pending.popleft()
            self._queued.discard(i)
            self.send_value(self.table.specs[i])

    # ---- read

    def on_request_read(self, m: Any) -> None:
        if not self.for_us(m.target_system, m.target_component):
            return
        idx = int(m.param_index)
        name = str(m.param_id)
        if idx >= 0:
            if idx < len(self.table):
                self.send_value(self.table.specs[idx])
            else:
                self._error(m, name, idx, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return
        spec = self.table.find(name)
        if spec is None:
            self._error(m, name, -1, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
        else:
            self.send_value(spec)

    # ---- set

    def on_set(self, m: Any) -> None:
        if not self.for_us(m.target_system, m.target_component):
            return
        name = str(m.param_id)
        spec = self.table.find(name)
        if spec is None:
            self._error(m, name, -1, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            self.out.text(M.MAV_SEVERITY_WARNING, f"PARAM_SET {name}: no such parameter")
            return
        index = self.table.index[name]
        value = float(m.param_value)
        if not spec.accepts_type(int(m.param_type)):
            why = spec.type_refusal(int(m.param_type))
            self._refuse(m, spec, index, MAV_PARAM_ERROR_TYPE_MISMATCH, why)
            return
        refusal = spec.check(value)
        if refusal is not None:
            self._refuse(m, spec, index, M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE, refusal)
            return
        if spec.kind is ParamKind.READ_ONLY:
            self._refuse(m, spec, index, M.MAV_PARAM_ERROR_READ_ONLY,
                         f"{name} is read-only: set it in the vehicle's config")  # fmt: skip
            return
        if spec.kind is ParamKind.LOCAL:
            self.table.set(name, value)
            self.send_value(spec)
            self.on_local_change(name)
            log.info("MAVLink: %s = %g", name, self.table.value(name))
            return

        def done(r: Reply | None, why: str) -> None:
            if r is not None and r.accepted:
                self.table.set(name, r.value)
                self.send_value(spec)
                log.info("MAVLink: %s", r.reason)
            elif r is not None:
                self._refuse(m, spec, index, M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE, r.reason)
            else:
                self.send_value(spec)
                self.out.text(M.MAV_SEVERITY_ERROR, f"{name}: {why}")

        if not self.requests.submit(lambda i, d: SetGain(i, d, name, value), done):
            self.send_value(spec)
            self.out.text(M.MAV_SEVERITY_WARNING, f"{name}: busy, too many commands waiting")

    def _refuse(self, m: Any, spec: ParamSpec, index: int, error: int, why: str) -> None:
        self._error(m, spec.name, index, error)
        self.send_value(spec)  # the unchanged value: the GCS sees the set did not take
        self.out.text(M.MAV_SEVERITY_WARNING, why)
