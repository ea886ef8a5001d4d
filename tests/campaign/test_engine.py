"""Campaigns on a local Ray instance: a 20-episode run, an episode that raises, a worker
that dies, a kill and a resume, an unreachable cluster."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from rov_config import shipped

from hil_sim.campaign.engine import connect, run_episodes
from hil_sim.campaign.episodes import EpisodeSpec, draw_episodes
from hil_sim.campaign.spec import load_campaign
from hil_sim.campaign.store import CampaignStore

SMOKE = shipped("campaigns", "smoke.toml")
CLI = [sys.executable, "-m", "hil_sim.cli"]


@pytest.fixture(scope="module")
def ray_local() -> Iterator[None]:
    """One local Ray for the module (it takes seconds to start)."""
    import ray

    connect(None, num_cpus=2)
    yield
    ray.shutdown()


def _table(path: Path) -> list[dict[str, object]]:
    return pq.read_table(path).to_pylist()


def test_a_campaign_of_20_episodes_writes_its_table_summary_and_plots(tmp_path: Path) -> None:
    out = tmp_path / "c"
    r = subprocess.run([*CLI, "campaign", "--runs", "10", "--controllers", "rafsmc,pid",
                        "--perturb", str(SMOKE), "--out", str(out), "--seed", "5"],
                       capture_output=True, text=True, timeout=900)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    rows = _table(out / "episodes.parquet")
    assert len(rows) == 20 and len({x["episode_id"] for x in rows}) == 20
    assert {x["status"] for x in rows} <= {"ok", "diverged"}, [x["message"] for x in rows]
    for x in rows:  # every draw and every figure is in the row
        assert 0.5 <= x["disturbance.level"] <= 2.0 and x["rms_z"] >= 0.0
        assert x["thrust_peak_N"] <= 49.0 + 1e-6
    import json

    s = json.loads((out / "summary.json").read_text())
    assert set(s["controllers"]) == {"rafsmc", "pid"} and s["episodes"] == 20
    assert s["controllers"]["rafsmc"]["dof"]["z"]["rms"]["n"] == 10
    assert s["episodes_per_min"] > 0 and len(s["worst"]) == 10
    assert (out / "cdf.png").stat().st_size > 0
    assert (out / "envelope_disturbance_level.png").stat().st_size > 0
    assert "episodes/min" in r.stderr  # the progress lines


def test_an_episode_that_raises_is_an_error_row_and_the_rest_run(
    ray_local: None, tmp_path: Path
) -> None:
    spec = load_campaign(SMOKE)
    eps = draw_episodes(spec, 2, ("rafsmc",), seed=1)
    bad = EpisodeSpec(9, "rafsmc", 123, eps[0].params, str(tmp_path / "missing.toml"), 10.0)
    store = CampaignStore(tmp_path / "c")
    store.create({"note": "test"})
    res = run_episodes([*eps, bad], spec, store, chunk_size=3)
    rows = {x["episode_id"]: x for x in _table(store.table_path)}
    assert res.ran == 3 and res.errors == 1
    assert rows["rafsmc-00009"]["status"] == "error" and rows["rafsmc-00009"]["seed"] == 123
    assert "missing.toml" in str(rows["rafsmc-00009"]["message"])
    assert rows["rafsmc-00000"]["status"] == "ok" and rows["rafsmc-00001"]["status"] == "ok"


def test_a_worker_that_dies_has_its_chunk_retried(ray_local: None, tmp_path: Path) -> None:
    spec = load_campaign(SMOKE)
    eps = draw_episodes(spec, 1, ("rafsmc",), seed=2)
    store = CampaignStore(tmp_path / "c")
    store.create({"note": "test"})
    marker = tmp_path / "crashed"
    res = run_episodes(eps, spec, store, crash_marker=str(marker))
    assert marker.exists()  # the first attempt killed its worker process
    (row,) = _table(store.table_path)
    assert res.errors == 0 and row["status"] == "ok"


def _descendants(root: int) -> list[int]:
    """Every process below ``root`` (from /proc), so that only those are killed: never
    another campaign's Ray on the same machine."""
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            children.setdefault(ppid, []).append(int(d.name))
    out, todo = [], [root]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def test_a_killed_campaign_resumes_without_losing_or_repeating_an_episode(tmp_path: Path) -> None:
    out = tmp_path / "c"
    # enough work that the kill lands mid-campaign: the compiled batch runner steps a 30-s
    # episode in ≈ 0.06 s, so 80 of them take a few seconds on two workers
    runs = 40
    args = ["campaign", "--runs", str(runs), "--controllers", "rafsmc,pid", "--perturb",
            str(SMOKE), "--duration", "30", "--out", str(out), "--chunk", "1",
            "--no-plots"]  # fmt: skip
    proc = subprocess.Popen([*CLI, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)  # fmt: skip
    try:
        t_end = time.monotonic() + 600.0
        while time.monotonic() < t_end:
            if (out / "episodes.parquet").exists() and len(_table(out / "episodes.parquet")) >= 3:
                break
            assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
            time.sleep(0.5)
        family = _descendants(proc.pid)  # the driver and the Ray it started, by their ids
        os.killpg(proc.pid, signal.SIGKILL)
        for pid in family:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    before = {x["episode_id"]: x["wall_s"] for x in _table(out / "episodes.parquet")}
    assert 3 <= len(before) < 2 * runs
    r = subprocess.run([*CLI, "campaign", "--resume", str(out), "--no-plots"],
                       capture_output=True, text=True, timeout=900)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    rows = _table(out / "episodes.parquet")
    ids = [x["episode_id"] for x in rows]
    assert sorted(ids) == sorted(f"{c}-{i:05d}" for c in ("rafsmc", "pid") for i in range(runs))
    assert all(x["wall_s"] == before[x["episode_id"]] for x in rows if x["episode_id"] in before)


def test_an_unreachable_cluster_fails_within_10_s_with_the_reason(tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    r = subprocess.run([*CLI, "campaign", "--runs", "2", "--address", f"ray://127.0.0.1:{port}",
                        "--out", str(tmp_path / "c")], capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    assert time.monotonic() - t0 < 30.0  # 10 s for the cluster, the rest Python's start-up
    assert r.returncode == 1
    assert f"Ray cluster at ray://127.0.0.1:{port} does not answer" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "c").exists()


def test_resume_of_a_folder_that_is_no_campaign_is_a_clear_error(tmp_path: Path) -> None:
    r = subprocess.run([*CLI, "campaign", "--resume", str(tmp_path)], capture_output=True,
                       text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2 and "not a campaign folder" in r.stderr
