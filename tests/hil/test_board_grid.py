"""The emulated board keeps each stream's grid when the simulator's clock is a sum of
physics steps (whose float sum rounds off the grid's by ~1e-15 s)."""

from __future__ import annotations

import numpy as np
import pytest

from hil_sim.batch.board_nb import K_ATTITUDE, CompiledBoard
from hil_sim.board_emulation import STREAMS, BoardConfig, BoardEmulation


@pytest.mark.parametrize("dt", [0.001, 0.0005, 0.002])
def test_samples_fall_on_their_grid_of_physics_steps(dt: float) -> None:
    cfg = BoardConfig()
    board = BoardEmulation(cfg, lambda b: None, 1)
    z6 = np.zeros(6)
    taken: dict[str, list[int]] = {s: [] for s in STREAMS}
    t = 0.0
    n = round(30.0 / dt)
    for k in range(n):
        t = t + dt  # as HilSimulator.step and _quiet_steps_nb advance the time
        before = dict(board.sent)
        board.step(t, z6, z6, z6)
        for s in STREAMS:
            if board.sent[s] > before[s]:
                taken[s].append(k)
    for s in STREAMS:
        m = getattr(cfg, s)
        if not m.enabled:
            continue
        gaps = set(np.diff(taken[s]).tolist())
        # every sample exactly one period of steps after the last: none a step late
        assert gaps == {round(1.0 / (m.rate_hz * dt))}, (s, sorted(gaps))


def test_the_compiled_board_keeps_the_same_grid() -> None:
    cfg = BoardConfig()
    dt = 0.001
    nb = CompiledBoard(cfg, 1, 30.0)
    z6 = np.zeros(6)
    steps: list[int] = []
    t = 0.0
    for k in range(30_000):
        t = t + dt
        got = nb.step(t, z6, z6, z6)
        if any(f[2] == K_ATTITUDE for f in got):
            steps.append(k)
    assert set(np.diff(steps).tolist()) == {10}
