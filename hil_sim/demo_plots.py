"""The plots of a HIL run (PNG): references vs estimates vs truth per DOF, thruster speeds
and forces, the controller's internals (s, σ, ĝ) and the loop's lateness."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from controller.dof import DOF_NAMES

if TYPE_CHECKING:
    from hil_sim.demo import HilRun

_UNITS = ("m", "m", "m", "deg", "deg", "deg")


def _k(i: int) -> float:
    return 1.0 if i < 3 else 180.0 / math.pi


def _shade_failsafes(ax: plt.Axes, run: HilRun) -> None:
    from controller.supervision.failsafes import FailsafeEvent

    start: dict[str, float] = {}
    for ev in run.events:
        if isinstance(ev, FailsafeEvent):
            t = run._sim_time_of(ev.t)
            if ev.active:
                start.setdefault(ev.failsafe.value, t)
            elif ev.failsafe.value in start:
                ax.axvspan(start.pop(ev.failsafe.value), t, color="red", alpha=0.08)
    for t0 in start.values():
        ax.axvspan(t0, run.duration, color="red", alpha=0.08)


def write_demo_plots(run: HilRun, out: Path) -> list[Path]:
    paths: list[Path] = []
    st, tr = run.svc_trace, run.truth
    ts, tt = st.times, tr.times
    # 1. tracking per DOF
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for i, ax in enumerate(axes.T.ravel()):
        k = _k(i)
        ax.plot(ts, st.view("eta_d")[:, i] * k, "k--", lw=1.2, label="reference")
        est = np.where(st.view("valid")[:, i] > 0.5, st.view("eta")[:, i], np.nan)
        ax.plot(ts, est * k, lw=0.9, label="estimate")
        ax.plot(tt, tr.view("eta")[:, i] * k, lw=0.9, alpha=0.8, label="truth")
        _shade_failsafes(ax, run)
        ax.set_ylabel(f"{DOF_NAMES[i]} ({_UNITS[i]})")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("time t (s)")
    fig.suptitle(f"{run.sc.name}: reference, estimate and truth (red: failsafe active)")
    fig.tight_layout()
    p = out / "tracking.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(p)
    # 2. thrusters
    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    for j in range(tr.cols["rotor"].shape[1]):
        axes[0].plot(tt, tr.view("rotor")[:, j], lw=0.8, label=f"T{j + 1}")
        axes[1].plot(tt, tr.view("thrust")[:, j], lw=0.8, label=f"T{j + 1}")
    axes[0].set_ylabel("propeller speed n (rev/s)")
    axes[1].set_ylabel("thrust T (N)")
    axes[1].axhline(49.0, color="k", ls=":", lw=0.8)
    axes[1].axhline(-29.4, color="k", ls=":", lw=0.8)
    axes[1].set_xlabel("time t (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=8, loc="upper right")
    fig.suptitle(f"{run.sc.name}: thrusters (measured by the emulated drivers)")
    fig.tight_layout()
    p = out / "thrusters.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(p)
    # 3. controller internals
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    for i in range(6):
        axes[0].plot(ts, st.view("s")[:, i], lw=0.8, label=DOF_NAMES[i])
        axes[1].plot(ts, st.view("sigma")[:, i], lw=0.8, label=DOF_NAMES[i])
        axes[2].plot(ts, st.view("g_hat")[:, i], lw=0.8, label=DOF_NAMES[i])
    axes[0].set_ylabel("s (m/s | rad/s)")
    axes[1].set_ylabel("σ")
    axes[1].set_yscale("log")
    axes[2].set_ylabel("ĝ (1/kg | 1/(kg·m²))")
    axes[2].set_yscale("log")
    axes[2].set_xlabel("time t (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=6, loc="upper right")
    fig.suptitle(f"{run.sc.name}: {run.system.controller.kind.value} internals")
    fig.tight_layout()
    p = out / "controller.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(p)
    # 4. f̂ against the injected disturbance mapped into each DOF's acceleration
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    truth = tr.view("dist_accel")
    for i, ax in enumerate(axes.T.ravel()):
        ax.plot(tt, truth[:, i], lw=0.7, alpha=0.7, label="injected, J M⁻¹ F (truth)")
        ax.plot(ts, st.view("f_hat")[:, i], lw=1.0, label="f̂ (the law)")
        _shade_failsafes(ax, run)
        ax.set_ylabel(f"{DOF_NAMES[i]} ({'m/s²' if i < 3 else 'rad/s²'})")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("time t (s)")
    fig.suptitle(f"{run.sc.name}: f̂ against the disturbance the simulator injects")
    fig.tight_layout()
    p = out / "fhat.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(p)
    # 5. lateness
    fig, ax = plt.subplots(figsize=(7, 3.6))
    lat = st.view("lateness")[:, 0]
    lat = lat[np.isfinite(lat)]
    if run.lockstep or lat.size == 0:
        ax.text(0.5, 0.5, "lockstep run: the loop runs on the simulated clock,\nno wall-clock "
                "lateness", ha="center", va="center", transform=ax.transAxes)  # fmt: skip
    else:
        ax.hist(lat, bins=60, log=True)
        ax.set_xlabel("wake-up lateness (µs)")
        ax.set_ylabel("cycles")
        p99 = float(np.percentile(lat, 99))
        ax.axvline(p99, color="r", ls="--", label=f"p99 {p99:.0f} µs")
        ax.legend()
    ax.set_title(f"{run.sc.name}: control loop lateness")
    fig.tight_layout()
    p = out / "lateness.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(p)
    return paths
