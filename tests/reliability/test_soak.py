"""The 2-minute CI version of the soak (the figure: python -m hil_sim.soak --duration 3600)."""

from __future__ import annotations

import json

import pytest

from hil_sim import soak


def test_two_minute_soak(capsys: pytest.CaptureFixture[str]) -> None:
    rc = soak.main(["--duration", "120"])
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["checks"] == {k: True for k in res["checks"]}, res
    assert rc == 0
    assert res["missed_cycles"] == 0 and res["cycles"] == 24000


def test_bad_duration_is_exit_2() -> None:
    assert soak.main(["--duration", "5"]) == 2
    assert soak.main(["--duration", "abc"]) == 2
