"""A campaign's summary (``summary.json``) and plots, from its episode table.

* percentiles (50, 90, 95, max) of the RMS error per controller and controlled DOF, the
  same of the standing offset's magnitude, thrust figures, failures by status;
* ``envelope_<parameter>.png``: the RMS error against each swept parameter, per controller
  and DOF (the robustness envelope);
* ``cdf.png``: the RMS error's distribution per controller and DOF;
* ``worst.png``: the ten worst episodes (largest RMS relative to the controller's median).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controller.dof import DOF_NAMES

__all__ = ["summarise", "write_plots", "write_summary"]

PERCENTILES = (50, 90, 95)
_BASE = {"episode_id", "index", "controller", "seed", "status", "message", "wall_s"}


def _finite(v: Sequence[Any]) -> np.ndarray:
    a = np.array([x for x in v if x is not None], dtype=float)
    return a[np.isfinite(a)]


def _pct(v: np.ndarray) -> dict[str, float]:
    if v.size == 0:
        return {**{f"p{p}": math.nan for p in PERCENTILES}, "max": math.nan, "n": 0}
    out = {f"p{p}": float(np.percentile(v, p)) for p in PERCENTILES}
    out["max"] = float(v.max())
    out["n"] = int(v.size)
    return out


def param_columns(rows: list[dict[str, Any]]) -> list[str]:
    """The swept parameters: every column that is neither an id nor a figure."""
    if not rows:
        return []
    from hil_sim.campaign.metrics import METRIC_COLUMNS

    return [k for k in rows[0] if k not in _BASE and k not in METRIC_COLUMNS]


def _controlled(rows: list[dict[str, Any]], dof: str) -> bool:
    return any(r.get(f"controlled_{dof}") == 1.0 for r in rows)


def worst(rows: list[dict[str, Any]], n: int = 10) -> list[dict[str, Any]]:
    """The ``n`` ok/diverged episodes with the largest RMS relative to their controller's
    median in any controlled DOF (errors first)."""
    errs = [r for r in rows if r["status"] == "error"]
    scored: list[tuple[float, dict[str, Any]]] = []
    by_ctrl: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        if r["status"] != "error":
            by_ctrl.setdefault(r["controller"], []).append(r)
    for ctrl_rows in by_ctrl.values():
        med = {d: np.median(_finite([r[f"rms_{d}"] for r in ctrl_rows])) if ctrl_rows else 1.0
               for d in DOF_NAMES}  # fmt: skip
        for r in ctrl_rows:
            score = max((r[f"rms_{d}"] / med[d] for d in DOF_NAMES
                         if r.get(f"controlled_{d}") == 1.0 and med[d] > 0
                         and math.isfinite(r[f"rms_{d}"])), default=0.0)  # fmt: skip
            scored.append((score if r["status"] == "ok" else math.inf, r))
    scored.sort(key=lambda x: -x[0])
    out = [{"episode_id": r["episode_id"], "status": r["status"], "message": r["message"]}
           for r in errs][:n]  # fmt: skip
    for score, r in scored[: n - len(out)]:
        out.append({"episode_id": r["episode_id"], "status": r["status"],
                    "rms_over_median": round(score, 3) if math.isfinite(score) else None,
                    **{d: r[f"rms_{d}"] for d in DOF_NAMES if r.get(f"controlled_{d}") == 1.0},
                    "params": {k: r[k] for k in param_columns([r])}})  # fmt: skip
    return out


def summarise(rows: list[dict[str, Any]], meta: dict[str, Any], wall_s: float,
              episodes_per_min: float) -> dict[str, Any]:  # fmt: skip
    ctrls = sorted({r["controller"] for r in rows})
    per: dict[str, Any] = {}
    for c in ctrls:
        cr = [r for r in rows if r["controller"] == c]
        ok = [r for r in cr if r["status"] != "error"]
        statuses = {s: sum(1 for r in cr if r["status"] == s) for s in ("ok", "diverged", "error")}
        dofs = {}
        for d in DOF_NAMES:
            if not _controlled(ok, d):
                continue
            dofs[d] = {
                "rms": _pct(_finite([r[f"rms_{d}"] for r in ok])),
                "abs_offset": _pct(np.abs(_finite([r[f"offset_{d}"] for r in ok]))),
                "max": _pct(_finite([r[f"max_{d}"] for r in ok])),
            }
        per[c] = {
            "episodes": len(cr), "status": statuses, "dof": dofs,
            "thrust_peak_N": _pct(_finite([r["thrust_peak_N"] for r in ok])),
            "thrust_tv_N_per_s": _pct(_finite([r["thrust_tv_N_per_s"] for r in ok])),
            "thrust_at_limit_share": _pct(_finite([r["thrust_at_limit_share"] for r in ok])),
        }  # fmt: skip
    keys = ("source", "scenario", "runs", "controllers", "seed", "runner")
    return {
        "campaign": {k: meta[k] for k in keys if k in meta},
        "episodes": len(rows),
        "failures": sum(1 for r in rows if r["status"] != "ok"),
        "episodes_per_min": (
            round(episodes_per_min, 1) if math.isfinite(episodes_per_min) else None
        ),
        "wall_s": round(wall_s, 2),
        "controllers": per,
        "worst": worst(rows),
        "swept": param_columns(rows),
    }


def write_summary(out: Path, summary: dict[str, Any]) -> Path:
    p = out / "summary.json"
    p.write_text(json.dumps(_clean(summary), indent=2, allow_nan=False) + "\n")
    return p


def _clean(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_clean(v) for v in o]
    return o


def write_plots(out: Path, rows: list[dict[str, Any]]) -> list[Path]:
    """The envelope, CDF and worst-episode plots (PNG); nothing when no episode ran."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] != "error"]
    if not ok or not any(_controlled(ok, d) for d in DOF_NAMES):
        return []
    ctrls = sorted({r["controller"] for r in ok})
    dofs = [d for d in DOF_NAMES if _controlled(ok, d)]
    written: list[Path] = []
    colors = {c: f"C{i}" for i, c in enumerate(ctrls)}
    for param in param_columns(ok):
        x_all = _finite([r[param] for r in ok])
        if x_all.size < 2 or np.ptp(x_all) == 0.0:
            continue
        fig, axes = plt.subplots(1, len(dofs), figsize=(3.2 * len(dofs), 3.0), squeeze=False)
        for ax, d in zip(axes[0], dofs, strict=True):
            for c in ctrls:
                cr = [r for r in ok if r["controller"] == c]
                ax.scatter([r[param] for r in cr], [r[f"rms_{d}"] for r in cr], s=8,
                           color=colors[c], label=c, alpha=0.7)  # fmt: skip
            ax.set_title(f"RMS {d}")
            ax.set_xlabel(param)
            ax.set_yscale("log")
        axes[0][0].legend(fontsize=7)
        fig.tight_layout()
        p = out / f"envelope_{param.replace('[', '_').replace(']', '').replace('.', '_')}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        written.append(p)
    fig, axes = plt.subplots(1, max(1, len(dofs)), figsize=(3.2 * max(1, len(dofs)), 3.0),
                             squeeze=False)  # fmt: skip
    for ax, d in zip(axes[0], dofs, strict=False):
        for c in ctrls:
            v = np.sort(_finite([r[f"rms_{d}"] for r in ok if r["controller"] == c]))
            if v.size:
                ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", color=colors[c],
                        label=c)  # fmt: skip
        ax.set_title(f"CDF of RMS {d}")
        ax.set_xscale("log")
        ax.set_ylim(0, 1)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    p = out / "cdf.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    written.append(p)
    w = [x for x in worst(rows) if x.get("rms_over_median") is not None]
    if w:
        fig, ax = plt.subplots(figsize=(7.0, 3.2))
        ax.barh([x["episode_id"] for x in w][::-1], [x["rms_over_median"] for x in w][::-1])
        ax.set_xlabel("largest RMS / the controller's median RMS (controlled DOF)")
        ax.set_title("the ten worst episodes (rov-hil demo --replay DIR:EPISODE_ID)")
        fig.tight_layout()
        p = out / "worst.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        written.append(p)
    return written
