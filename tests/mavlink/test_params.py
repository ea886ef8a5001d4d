"""The parameter protocol: the live gains with their bounds, applied on the loop's thread."""

from __future__ import annotations

import time
from typing import Any

import pytest

from controller.config import ControllerKind, load_system_config
from controller.control.laws import make_control_law
from controller.gcs.params import GainTable
from tests.mavlink.conftest import Rig
from tests.mavlink.gcs import M


def param_values(rig: Rig, since: float, name: str | None = None) -> list[Any]:
    return [m for m in rig.gcs.messages("PARAM_VALUE", since) if name is None or m.param_id == name]


def param_set(rig: Rig, name: str, value: float) -> Any:
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.param_set_encode(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32))
    rig.until(lambda: param_values(rig, since, name), 3.0, f"PARAM_VALUE {name}")
    return param_values(rig, since, name)[0]


def test_the_list_has_every_live_gain_of_the_law(rig: Rig) -> None:
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.param_request_list_encode(1, 1))
    n = len(rig.bridge.gains) + 39  # gains, SYSID_* 2, ARMING_CHECK, JS_GAIN_* 4, BTNn_* 32
    rig.until(lambda: len(param_values(rig, since)) >= n, 3.0, f"{n} PARAM_VALUE")
    got = param_values(rig, since)
    assert len(got) == n and {m.param_count for m in got} == {n}
    assert sorted(m.param_index for m in got) == list(range(n))
    names = {m.param_id for m in got}
    gains = [m for m in got if m.param_id.startswith("RAFSMC_")]
    assert len(gains) == 18 and {m.param_type for m in gains} == {M.MAV_PARAM_TYPE_REAL32}
    assert {"RAFSMC_K_Z", "RAFSMC_LAM_PITCH", "RAFSMC_PHI_YAW"} <= names
    k = {m.param_id: m.param_value for m in got}
    cfg = rig.svc.cfg.controller.rafsmc
    assert k["RAFSMC_K_Z"] == pytest.approx(cfg.k[2], rel=1e-6)
    # by name and by index
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.param_request_read_encode(1, 1, b"RAFSMC_PHI_Z", -1))
    rig.gcs.send(rig.gcs.mav.param_request_read_encode(1, 1, b"", 0))
    rig.until(lambda: len(param_values(rig, since)) >= 2, 3.0, "two PARAM_VALUE")
    assert {m.param_id for m in param_values(rig, since)} == {"RAFSMC_PHI_Z", got[0].param_id}


def test_a_gain_within_bounds_is_applied_consistently(rig: Rig) -> None:
    law = rig.svc.pipeline.law
    cfg = rig.svc.cfg.controller.rafsmc
    k_new, lam_new, phi_new = cfg.k[2] * 1.5, cfg.lam[2] * 2.0, cfg.phi[2] * 0.5
    for name, v in (("RAFSMC_K_Z", k_new), ("RAFSMC_LAM_Z", lam_new), ("RAFSMC_PHI_Z", phi_new)):
        pv = param_set(rig, name, v)
        assert pv.param_value == pytest.approx(v, rel=1e-6)
    assert law.k[2] == pytest.approx(k_new, rel=1e-6)
    assert law.lam[2] == pytest.approx(lam_new, rel=1e-6)
    assert law.phi[2] == pytest.approx(phi_new, rel=1e-6)
    assert law.inv_phi[2] == pytest.approx(1.0 / law.phi[2])
    for attr, v in (("k", k_new), ("lam", lam_new), ("phi", phi_new)):
        assert law.gain(attr)[2] == pytest.approx(v, rel=1e-6)
    assert law.k[1] == cfg.k[1]  # the other DOF untouched


def test_a_gain_out_of_bounds_is_refused_with_the_value_unchanged(rig: Rig) -> None:
    law = rig.svc.pipeline.law
    before = float(law.k[2])
    since = time.monotonic()
    pv = param_set(rig, "RAFSMC_K_Z", before * 100.0)
    assert pv.param_value == pytest.approx(before, rel=1e-6)
    assert "outside" in rig.wait_text("RAFSMC_K_Z", since)
    assert law.k[2] == before
    pv = param_set(rig, "RAFSMC_K_Z", float("nan"))
    assert pv.param_value == pytest.approx(before, rel=1e-6)
    since = time.monotonic()
    rig.gcs.send(rig.gcs.mav.param_set_encode(1, 1, b"NO_SUCH", 1.0, M.MAV_PARAM_TYPE_REAL32))
    rig.wait_text("no such parameter", since)


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_every_law_has_its_table(kind: ControllerKind) -> None:
    import dataclasses

    base = load_system_config()
    cfg = dataclasses.replace(base.controller, kind=kind)
    law = make_control_law(cfg, base.vehicle)
    table = GainTable(law, 4.0)
    assert len(table) == 18
    assert all(len(p.name) <= 16 for p in table.params)
    for p in table.params:
        assert p.lo <= table.value(p) <= p.hi
        assert table.apply(p, p.hi).accepted and table.value(p) == p.hi
        assert not table.apply(p, p.hi * 1.01 + 1e-9).accepted
    if kind is ControllerKind.PID:
        assert table.find("PID_KD_YAW") is not None
