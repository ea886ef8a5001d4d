"""Fault-matrix rows "sensor freezes" (the same value repeated), HIL lockstep: the board
emulation's streams are noisy, so a frozen stream is the only one repeating exactly.
Expected: the stream is declared stale and its failsafe raised within 1 s of the freeze.

Finding F1 (docs/reliability.md): before the estimator's freeze detection
(``frozen_after_s``), a frozen stream kept arriving with fresh sequence numbers and
timestamps and was accepted."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.supervision.failsafes import Failsafe, FailsafeEvent
from tests.reliability.hil_rows import FREEZE_START_S, run_freeze

ROWS = [("pressure", Failsafe.DEPTH), ("attitude", Failsafe.ATTITUDE),
        ("heading", Failsafe.HEADING), ("position", Failsafe.POSITION)]  # fmt: skip


@pytest.mark.parametrize(("stream", "fs"), ROWS, ids=[r[0] for r in ROWS])
def test_sensor_freezes_is_detected(tmp_path: Path, stream: str, fs: Failsafe) -> None:
    run, _ = run_freeze(stream, tmp_path)
    raised = [e for e in run.events if isinstance(e, FailsafeEvent) and e.failsafe is fs
              and e.active]  # fmt: skip
    assert raised, f"a frozen {stream} stream was never detected"
    assert raised[0].t - FREEZE_START_S <= 1.0
