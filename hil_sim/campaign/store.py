"""A campaign's folder: its definition, one Parquet part per finished chunk, the table.

    DIR/campaign.json       what was asked (the campaign file's tables, runs, controllers,
                            seed, runner, duration): ``--resume DIR`` reads it back
    DIR/parts/*.parquet     one file per finished chunk, written whole or not at all
    DIR/episodes.parquet    every row so far, rewritten (atomically) after each chunk

Every write is a temporary file renamed into place, so a campaign killed at any instant
leaves readable files, and an episode is in the table once or not at all.
"""

from __future__ import annotations

import json
import os
import uuid
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["CampaignStore"]


def _atomic_write_table(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


class CampaignStore:
    """The files of one campaign folder."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.parts = root / "parts"
        self.table_path = root / "episodes.parquet"
        self.meta_path = root / "campaign.json"
        self._rows: list[dict[str, Any]] | None = None

    def create(self, meta: dict[str, Any]) -> None:
        """A new campaign: refuses a folder that already holds one (``--resume`` it)."""
        if self.meta_path.exists():
            raise FileExistsError(
                f"{self.root} already holds a campaign (campaign.json); --resume {self.root} "
                "finishes it, or give another --out"
            )
        self.parts.mkdir(parents=True, exist_ok=True)
        tmp = self.meta_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(meta, indent=2) + "\n")
        os.replace(tmp, self.meta_path)
        self._rows = []

    def meta(self) -> dict[str, Any]:
        if not self.meta_path.exists():
            raise FileNotFoundError(f"{self.root}: no campaign.json, not a campaign folder")
        data: dict[str, Any] = json.loads(self.meta_path.read_text())
        return data

    def rows(self) -> list[dict[str, Any]]:
        """Every row of the finished chunks (each episode once)."""
        if self._rows is None:
            rows: list[dict[str, Any]] = []
            seen: set[str] = set()
            for part in sorted(self.parts.glob("*.parquet")):
                for r in pq.read_table(part).to_pylist():
                    if r["episode_id"] not in seen:
                        seen.add(r["episode_id"])
                        rows.append(r)
            self._rows = rows
        return self._rows

    def done_ids(self) -> set[str]:
        return {r["episode_id"] for r in self.rows()}

    def append(self, rows: list[dict[str, Any]]) -> None:
        """A finished chunk: its part, then the whole table again."""
        if not rows:
            return
        known = self.done_ids()
        rows = [r for r in rows if r["episode_id"] not in known]
        if not rows:
            return
        part = self.parts / f"chunk-{uuid.uuid4().hex}.parquet"
        _atomic_write_table(pa.Table.from_pylist(rows), part)
        self.rows().extend(rows)
        self.write_table()

    def write_table(self) -> None:
        rows = sorted(self.rows(), key=lambda r: (r["controller"], r["index"]))
        if rows:
            _atomic_write_table(pa.Table.from_pylist(rows), self.table_path)
