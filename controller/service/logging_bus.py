"""A python-can bus that hands every frame it sends or receives to a CAN log."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import can


class FrameSink(Protocol):
    """Where the frames go (:class:`controller.service.records.CanTrafficLog`)."""

    def log(self, msg: can.Message) -> bool: ...


class LoggingBus(can.BusABC):
    """Wraps ``inner``: frames sent are logged with the time ``clock()`` gives (s)."""

    def __init__(self, inner: can.BusABC, sink: FrameSink, clock: Callable[[], float]) -> None:
        self._inner = inner
        self._sink = sink
        self._clock = clock
        super().__init__(channel=getattr(inner, "channel_info", "logged"))
        self.channel_info = f"logged:{getattr(inner, 'channel_info', '?')}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._inner.send(msg, timeout=timeout)
        self._sink.log(can.Message(timestamp=self._clock(), arbitration_id=msg.arbitration_id,
                                   data=msg.data, is_extended_id=msg.is_extended_id,
                                   is_rx=False))  # fmt: skip

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self._inner.recv(timeout=timeout)
        if msg is not None:
            self._sink.log(msg)
        return msg, False

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()
