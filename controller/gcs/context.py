"""What every handler of the bridge shares: the way out and the way to the loop.

:class:`Outbox` sends a MAVLink message (built with :attr:`Outbox.mav`'s ``*_encode``) to
every destination of the link and queues STATUSTEXTs. :class:`LoopRequests` hands a
request to the control loop's side (:mod:`controller.gcs.channel`) and calls back with
its :class:`~controller.gcs.channel.Reply`, or with None and why when no answer came in
time; at most :data:`MAX_PENDING` wait at once.
"""

from __future__ import annotations

import itertools
import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

from controller.gcs.channel import BridgeCounters, Reply, Request
from controller.gcs.codec import statustext_chunks

__all__ = ["ANSWER_MARGIN_S", "MAX_PENDING", "LoopRequests", "Outbox"]

log = logging.getLogger("rov.gcs")

#: Requests waiting for the loop at once; more are refused (TEMPORARILY_REJECTED).
MAX_PENDING = 16
#: The FAILED answer waits this much longer than the deadline that drops the request, s.
ANSWER_MARGIN_S = 0.25
#: STATUSTEXTs queued at most (oldest dropped): a flood of refusals cannot grow it.
MAX_TEXTS = 256

OnReply = Callable[[Reply | None, str], None]


class Outbox:
    """Messages out through ``mav`` (a pymavlink ``MAVLink`` whose file is the link)."""

    def __init__(self, mav: Any, counters: BridgeCounters) -> None:
        self.mav = mav
        self.counters = counters
        self._texts: deque[tuple[int, str]] = deque(maxlen=MAX_TEXTS)
        self._text_id = 0
        #: called before each send (the signing timestamp)
        self.before_send: Callable[[], None] | None = None

    def send(self, msg: Any) -> None:
        if self.before_send is not None:
            self.before_send()
        try:
            self.mav.send(msg)
            self.counters.tx_messages += 1
        except OSError:
            self.counters.send_errors += 1

    def text(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT (sent by :meth:`flush_texts`)."""
        self._texts.append((int(severity), text))

    def send_text(self, severity: int, text: str) -> None:
        """A STATUSTEXT now (chunked when longer than 50 characters)."""
        self._text_id = self._text_id % 65535 + 1
        for chunk, tid, seq in statustext_chunks(text, self._text_id):
            self.send(self.mav.statustext_encode(severity, chunk, tid, seq))

    def flush_texts(self) -> None:
        while self._texts:
            self.send_text(*self._texts.popleft())


@dataclass
class _Waiting:
    answer_by: float
    on_reply: OnReply


class LoopRequests:
    """Requests to the loop's side over ``conn``, answered through callbacks.

    Args:
        conn: the bridge's end of the duplex pipe.
        clock: the bridge's monotonic clock (s).
        timeout_s: a request the loop has not run within this is dropped there.
    """

    def __init__(
        self,
        conn: Connection,
        clock: Callable[[], float],
        timeout_s: float,
        counters: BridgeCounters,
    ) -> None:
        self.conn = conn
        self.clock = clock
        self.timeout_s = timeout_s
        self.counters = counters
        self._ids = itertools.count(1)
        self._waiting: dict[int, _Waiting] = {}
        self.broken = False

    @property
    def pending(self) -> int:
        return len(self._waiting)

    def post(self, msg: Request) -> None:
        """A request without an answer (pilot input, failsafe report, GCS state)."""
        if self.broken:
            return
        try:
            self.conn.send(msg)
        except (OSError, EOFError, ValueError) as exc:
            self.broken = True
            log.error("MAVLink: the control service's side is gone (%s)", exc)

    def submit(self, make: Callable[[int, float], Request], on_reply: OnReply) -> bool:
        """Send ``make(id, deadline)``; False (nothing sent) when too many are waiting."""
        if len(self._waiting) >= MAX_PENDING or self.broken:
            return False
        rid = next(self._ids)
        now = self.clock()
        deadline = now + self.timeout_s
        self._waiting[rid] = _Waiting(deadline + ANSWER_MARGIN_S, on_reply)
        self.counters.commands += 1
        self.post(make(rid, deadline))
        return True

    def on_reply(self, reply: Reply) -> None:
        w = self._waiting.pop(reply.id, None)
        if w is None:
            return  # answered FAILED already (late)
        if reply.code in ("expired", "failed"):
            self.counters.commands_failed += 1
            w.on_reply(None, reply.reason)
            return
        w.on_reply(reply, "")

    def expire(self, now: float) -> None:
        late = [rid for rid, w in self._waiting.items() if now > w.answer_by]
        for rid in late:
            w = self._waiting.pop(rid)
            self.counters.commands_failed += 1
            w.on_reply(None, "no answer from the control loop")
