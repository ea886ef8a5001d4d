"""Figures of the paper run in the manner of the paper's Fig. 3, 4 and 5 (PNG, Agg)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

if TYPE_CHECKING:
    from hil_sim.paper import RunRecord

HEAVE = 2
_STYLE = {"ideal": "-", "saturated": "--"}
_LABEL = {"rafsmc": "RAFSMC (case 1)", "afsmc2": "AFSMC2 (case 2)", "smc": "SMC"}


def _case_figures(
    name: str, fig_no: int, runs: dict[str, RunRecord], out: Path
) -> list[Path]:
    paths: list[Path] = []
    ideal = runs["ideal"]
    t = ideal.t
    panels = (
        ("a", "displacement", "heave z (m)", lambda r: (r.eta_d[:, HEAVE], r.eta[:, HEAVE])),
        ("b", "velocity", "heave rate ż (m/s)",
         lambda r: (r.eta_d_dot[:, HEAVE], r.eta_dot[:, HEAVE])),
    )  # fmt: skip
    for letter, what, ylabel, get in panels:
        fig, ax = plt.subplots(figsize=(7, 3.6))
        desired, _ = get(ideal)
        ax.plot(t, desired, "k:", lw=2.0, label="desired")
        for mode, rec in runs.items():
            ax.plot(rec.t, get(rec)[1], _STYLE[mode], lw=1.0, label=f"actual ({mode} forces)")
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(ylabel)
        ax.set_title(f"Fig. {fig_no}({letter}) desired and actual {what}, {_LABEL[name]}")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        p = out / f"fig{fig_no}{letter}_{name}_{what}.png"
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for mode, rec in runs.items():
        ax.plot(rec.t, rec.tau_body[:, HEAVE], _STYLE[mode], lw=0.8, label=f"{mode} forces")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("heave force τ_z (N)")
    ax.set_title(f"Fig. {fig_no}(c) control signal, {_LABEL[name]}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    p = out / f"fig{fig_no}c_{name}_control.png"
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths


def write_paper_figures(
    records: dict[str, dict[str, RunRecord]],
    offset_records: dict[str, dict[str, RunRecord]],
    out: Path,
) -> list[Path]:
    """Fig. 3 (RAFSMC), Fig. 4 (AFSMC2), Fig. 5 (tracking error of all three), and
    Fig. 6: the start-offset study (error and heave force, ideal vs saturated)."""
    paths: list[Path] = []
    for name, fig_no in (("rafsmc", 3), ("afsmc2", 4)):
        if name in records:
            paths += _case_figures(name, fig_no, records[name], out)
    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for ax, mode in zip(axes, ("ideal", "saturated"), strict=True):
        for name, runs in records.items():
            rec = runs[mode]
            ax.plot(rec.t, 1000.0 * (rec.eta_d[:, HEAVE] - rec.eta[:, HEAVE]), lw=0.9,
                    label=_LABEL.get(name, name))  # fmt: skip
        ax.set_ylabel("heave error z_d − z (mm)")
        ax.set_title(f"Fig. 5 tracking error, {mode} forces")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time t (s)")
    p = out / "fig5_tracking_error.png"
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    if offset_records:
        paths.append(_offset_figure(offset_records, out))
    return paths


def _offset_figure(offset_records: dict[str, dict[str, RunRecord]], out: Path) -> Path:
    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for name, runs in offset_records.items():
        for mode, rec in runs.items():
            lab = f"{_LABEL.get(name, name)}, {mode}"
            axes[0].plot(rec.t, rec.eta_d[:, HEAVE] - rec.eta[:, HEAVE], _STYLE[mode], lw=0.9,
                         label=lab)  # fmt: skip
            axes[1].plot(rec.t, rec.tau_body[:, HEAVE], _STYLE[mode], lw=0.8, label=lab)
    axes[0].set_ylabel("heave error z_d − z (m)")
    axes[0].set_title("Fig. 6 (not in the paper) start 0.3 m below the reference")
    axes[1].set_ylabel("heave force τ_z (N)")
    axes[1].set_yscale("symlog", linthresh=100.0)
    axes[1].set_xlim(0.0, 10.0)
    axes[1].set_xlabel("time t (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    p = out / "fig6_start_offset_study.png"
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
