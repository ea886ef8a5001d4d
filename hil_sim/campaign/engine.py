"""Running a campaign on Ray: chunks of episodes as tasks, locally or on a cluster.

With no address, a local Ray instance starts on this machine's cores (embedded: nothing to
install or start by hand) and stops at the end. ``--address auto`` joins the cluster this
machine belongs to, ``--address ray://HOST:10001`` (Ray Client) or ``HOST:6379`` another
one; the project's packages travel with the job (``runtime_env.py_modules``), numpy,
numba, python-can, cantools and pyarrow must be installed on the nodes. An address that
does not answer fails within ``CONNECT_TIMEOUT_S`` with the reason.

Episodes go out in chunks (one task steps a chunk). A worker that dies has its chunk
retried (``MAX_RETRIES``); an episode that raises is recorded as an error with its seed and
message, and the campaign goes on. Each finished chunk is written at once (store.py), so an
interrupted campaign (Ctrl-C, a lost node, a kill) keeps what is written and ``--resume``
runs the rest: no episode lost, none run twice.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import socket
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil_sim.campaign.episodes import EpisodeSpec
from hil_sim.campaign.metrics import METRIC_COLUMNS
from hil_sim.campaign.runners import chunks, run_chunk
from hil_sim.campaign.spec import CampaignSpec
from hil_sim.campaign.store import CampaignStore

__all__ = ["CONNECT_TIMEOUT_S", "CampaignRun", "ClusterError", "connect", "run_episodes"]

log = logging.getLogger("rov.hil.campaign")

#: An address that does not answer within this fails (s).
CONNECT_TIMEOUT_S = 10.0
#: A chunk whose worker dies is run again this many times.
MAX_RETRIES = 3
#: Chunks kept in flight per CPU of the cluster.
IN_FLIGHT_PER_CPU = 2


class ClusterError(RuntimeError):
    """Ray could not be started or reached."""


def _probe(address: str, timeout_s: float) -> None:
    """A TCP connection to ``HOST:PORT`` (or ``ray://HOST:PORT``) within ``timeout_s``."""
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise ClusterError(f"--address {address!r}: expected auto, ray://HOST:PORT or HOST:PORT")
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ClusterError(f"Ray cluster at {address} does not answer: {exc}") from None


def connect(address: str | None, num_cpus: int | None = None) -> bool:
    """Start (no address) or join a Ray cluster; True when this call started Ray."""
    import ray

    if ray.is_initialized():
        return False
    quiet: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.WARNING}
    if address is None:
        ray.init(num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False,
                 **quiet)  # fmt: skip
        return True
    if address != "auto":
        _probe(address, CONNECT_TIMEOUT_S)
    import rov_config

    import controller
    import firmware_iface
    import hil_sim

    env = {"py_modules": [controller, firmware_iface, hil_sim, rov_config]}
    try:
        ray.init(address=address, runtime_env=env, **quiet)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ClusterError(f"cannot join the Ray cluster at {address}: {exc}") from None
    return True


@dataclass
class CampaignRun:
    """What a run did (this call; a resumed campaign counts only its own episodes)."""

    total: int
    already_done: int
    ran: int
    errors: int
    wall_s: float
    interrupted: bool

    @property
    def episodes_per_min(self) -> float:
        return 60.0 * self.ran / self.wall_s if self.wall_s > 0 else math.nan


def _chunk_failed(chunk: list[EpisodeSpec], exc: BaseException) -> list[dict[str, Any]]:
    msg = f"chunk failed after {MAX_RETRIES} retries: {type(exc).__name__}: {exc}"
    rows = []
    for ep in chunk:
        row: dict[str, Any] = {"episode_id": ep.episode_id, "index": ep.index,
                               "controller": ep.controller, "seed": ep.seed,
                               **dict(ep.params)}  # fmt: skip
        row.update(dict.fromkeys(METRIC_COLUMNS, math.nan))
        row.update(status="error", message=msg.splitlines()[0][:500], wall_s=math.nan)
        rows.append(row)
    return rows


def run_episodes(
    episodes: list[EpisodeSpec],
    spec: CampaignSpec,
    store: CampaignStore,
    *,
    runner: str = "hil",
    chunk_size: int = 4,
    address: str | None = None,
    num_cpus: int | None = None,
    on_progress: Callable[[int, int, int], None] | None = None,
    crash_marker: str | None = None,
) -> CampaignRun:
    """Run the episodes the store does not hold yet; return what this call did."""
    import ray

    done = store.done_ids()
    todo = [e for e in episodes if e.episode_id not in done]
    total, already = len(episodes), len(episodes) - len(todo)
    t0 = time.monotonic()
    ran = errors = 0
    interrupted = False
    if not todo:
        return CampaignRun(total, already, 0, 0, 0.0, False)
    started = connect(address, num_cpus)
    try:
        task = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(run_chunk)
        window = max(1, int(ray.cluster_resources().get("CPU", 1)) * IN_FLIGHT_PER_CPU)
        queue = chunks(todo, chunk_size)
        raw_spec = (dict(spec.raw), spec.source)
        pending: dict[Any, list[EpisodeSpec]] = {}

        def submit() -> None:
            while queue and len(pending) < window:
                chunk = queue.pop(0)
                payload = {"spec": raw_spec, "episodes": chunk, "runner": runner,
                           "crash_marker": crash_marker}  # fmt: skip
                pending[task.remote(payload)] = chunk

        submit()
        if on_progress is not None:
            on_progress(already, total, 0)
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
                for ref in ready:
                    chunk = pending.pop(ref)
                    try:
                        rows = ray.get(ref)
                    except Exception as exc:  # retries exhausted: the chunk is errors
                        log.error("chunk of %d episodes failed: %s", len(chunk),
                                  traceback.format_exception_only(exc)[-1].strip())  # fmt: skip
                        rows = _chunk_failed(chunk, exc)
                    store.append(rows)
                    ran += len(rows)
                    errors += sum(1 for r in rows if r["status"] == "error")
                submit()
                if on_progress is not None:
                    on_progress(already + ran, total, errors)
        except KeyboardInterrupt:
            interrupted = True
            for ref in pending:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
    finally:
        if started:
            ray.shutdown()
    return CampaignRun(total, already, ran, errors, time.monotonic() - t0, interrupted)


def campaign_meta(spec: CampaignSpec, runs: int, controllers: tuple[str, ...], seed: int,
                  runner: str, scenario: str | None) -> dict[str, Any]:  # fmt: skip
    from controller import version

    return {
        "version": version(),
        "source": spec.source,
        "tables": dict(spec.raw),
        "scenario": scenario or spec.scenario,
        "runs": runs,
        "controllers": list(controllers),
        "seed": seed,
        "runner": runner,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def default_out_dir() -> Path:
    return Path("runs") / f"campaign-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}"
