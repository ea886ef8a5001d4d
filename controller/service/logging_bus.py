"""A python-can bus that hands every frame it sends or receives to a CAN log."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import can

from firmware_iface.pair_bus import RawFrame, SocketPairBus


class FrameSink(Protocol):
    """Where the frames go (:class:`controller.service.records.CanTrafficLog`)."""

    def log(self, msg: can.Message) -> bool: ...

    def log_frame(self, timestamp: float, arbitration_id: int, flags: int, dlc: int,
                  data: bytes, channel: int | None, is_rx: bool) -> bool: ...  # fmt: skip


class LoggingBus(can.BusABC):
    """Wraps ``inner``: frames sent are logged with the time ``clock()`` gives (s).

    On a :class:`~firmware_iface.pair_bus.SocketPairBus` it keeps the pair's path without a
    Message (:class:`~firmware_iface.pair_bus.RawFrameBus`): the same frames, the same log
    lines (a test compares the files)."""

    def __init__(self, inner: can.BusABC, sink: FrameSink, clock: Callable[[], float]) -> None:
        self._inner = inner
        # (its own frames would be logged as received: is_rx is not in a raw frame)
        own = isinstance(inner, SocketPairBus) and inner.receives_own_messages
        self._pair = inner if isinstance(inner, SocketPairBus) and not own else None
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

    # the pair's path without a Message

    @property
    def raw_frames(self) -> bool:
        pair = self._pair
        return pair is not None and not self.filters and pair.raw_frames

    def send_classic(self, arbitration_id: int, data: bytes, timeout: float | None = None) -> None:
        assert self._pair is not None  # (raw_frames said so)
        self._pair.send_classic(arbitration_id, data, timeout)
        self._sink.log_frame(self._clock(), arbitration_id, 0, len(data), bytes(data), None,
                             False)  # fmt: skip

    def send_classic_pair(self, id_a: int, a: bytes, id_b: int, b: bytes,
                          timeout: float | None = None
                          ) -> tuple[Exception | None, Exception | None]:  # fmt: skip
        assert self._pair is not None  # (raw_frames said so)
        ea, eb = self._pair.send_classic_pair(id_a, a, id_b, b, timeout)
        if ea is None:  # what went out, as send_classic logs it
            self._sink.log_frame(self._clock(), id_a, 0, len(a), bytes(a), None, False)
        if eb is None:
            self._sink.log_frame(self._clock(), id_b, 0, len(b), bytes(b), None, False)
        return ea, eb

    def recv_raw(self) -> RawFrame | None:
        pair = self._pair
        assert pair is not None
        frame = pair.recv_raw()
        if frame is not None:
            ts, arb, flags, dlc, data = frame
            self._sink.log_frame(ts, arb, flags, dlc, data, pair.fileno(), True)
        return frame

    def waiting(self) -> bool:
        pair = self._pair
        assert pair is not None
        return pair.waiting()

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()
