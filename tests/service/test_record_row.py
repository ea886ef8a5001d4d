"""The service's record row (run.csv): every column the value it names, for every law."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller.config import ControllerKind, load_system_config
from controller.dof import DOF_NAMES
from controller.service.loop import RECORD_COLUMNS
from hil_sim.harness import Harness


class Sink:
    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []

    def record(self, row: np.ndarray) -> bool:
        self.rows.append(row.copy())
        return True


def _expected(h: Harness) -> dict[str, float]:
    """The row as the cycle's values name it, built column by column."""
    svc = h.service
    est = svc.estimator.output
    sig = svc.pipeline.law.signals
    per_dof = {"eta": est.eta, "eta_dot": est.eta_dot, "valid": est.valid.astype(float),
               "eta_d": svc.eta_d, "eta_d_dot": svc.eta_d_dot, "tau_bar": svc.pipeline.tau_bar,
               "tau_body": svc.pipeline.tau_body, "s": sig["s"],
               "f_hat": sig.get("f_hat", np.zeros(6)), "g_hat": sig.get("g_hat", np.zeros(6)),
               "sigma": sig.get("sigma", np.zeros(6))}  # fmt: skip
    out: dict[str, float] = {}
    for name, arr in per_dof.items():
        for i, dof in enumerate(DOF_NAMES):
            out[f"{name}_{dof}"] = float(arr[i])
    for i in range(8):
        out[f"force_T{i + 1}"] = float(svc.pipeline.alloc.forces[i])
        out[f"speed_T{i + 1}"] = float(svc.pipeline.speeds[i])
    out["armed"] = 1.0 if svc.modes.armed else 0.0
    return out


@pytest.mark.parametrize("kind", [k.value for k in ControllerKind])
def test_each_record_column_is_the_value_it_names(kind: str) -> None:
    base = load_system_config()
    cfg = dataclasses.replace(base, controller=dataclasses.replace(
        base.controller, kind=ControllerKind(kind)))  # fmt: skip
    h = Harness(cfg)
    try:
        sink = Sink()
        h.service.recorder = sink
        h.settle(1.0)
        h.arm("track")
        h.step(40)
        assert h.service.modes.armed
        want = _expected(h)
        row = sink.rows[-1]
        assert row.shape == (len(RECORD_COLUMNS),)
        assert row[0] == h.service._last_cycle_t
        assert row[3] == 0.0  # CycleStatus.OK, the first code
        for name, v in want.items():
            got = row[RECORD_COLUMNS.index(name)]
            assert got == v, f"{kind}: column {name} is {got}, the cycle's value {v}"
        # the law's adaptive signals really are in the row (not all zero) where it has them
        if kind == "rafsmc":
            assert np.any(row[RECORD_COLUMNS.index("sigma_x"):][:6] != 0.0)
        assert np.any(row[RECORD_COLUMNS.index("speed_T1"):][:8] != 0.0)
    finally:
        h.close()
