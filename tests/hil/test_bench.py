"""rov-bench --quick --json prints one JSON object with every key finite (values unchecked)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

from hil_sim.bench import GROUPS, KEYS


def test_bench_quick_json_has_every_key_finite() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "hil_sim.bench", "--quick", "--json"],
        capture_output=True, text=True, timeout=600, check=True,
    )  # fmt: skip
    res = json.loads(r.stdout)
    for key, *_ in KEYS:
        assert key in res, key
        if key.startswith("loop_missed_in_stops_") and math.isnan(res[key]):
            # no attribution without probes at SCHED_FIFO on the right side of the loop
            group = "loaded" if key.endswith("_loaded") else "realtime"
            assert res[f"machine_stall_probe_trusted_{group}"] == 0.0, key
            continue
        assert isinstance(res[key], float) and math.isfinite(res[key]), (key, res[key])
        if "missed" in key or key.startswith(("machine_stalls", "machine_gaps", "machine_lost",
                                              "host_steal")):
            assert res[key] >= 0.0, key  # counts and a steal time: none is a fine answer
        else:
            assert res[key] > 0.0, key
    for name, *_ in GROUPS:  # how many repetitions each figure is over
        assert name in res["repetitions"], name
        assert not res["repetitions"][name].startswith("unavailable"), res["repetitions"][name]
    assert res["realtime_simulator"] == "process, socketpair"
    assert res["realtime_udp_simulator"] in ("process, udp_multicast", "thread")
    assert res["quick"] is True
