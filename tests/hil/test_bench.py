"""rov-bench --quick --json prints one JSON object with every key finite (values unchecked)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

from hil_sim.bench import FIGURES


def test_bench_quick_json_has_every_key_finite() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "hil_sim.bench", "--quick", "--json"],
        capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    res = json.loads(r.stdout)
    for key, *_ in FIGURES:
        assert key in res, key
        assert isinstance(res[key], float) and math.isfinite(res[key]), (key, res[key])
        assert res[key] > 0.0
    assert res["quick"] is True
