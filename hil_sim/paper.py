"""The paper's Section V simulation: heave tracking of z_d = 1 − cos(0.1πt) for 60 s.

Each controller (RAFSMC case 1, AFSMC2 case 2, SMC) runs twice on the 6-DOF plant:

* ``ideal`` — as the paper: the controller's body force τ = Jᵀτ̄ reaches the vehicle
  unbounded;
* ``saturated`` — realistic: τ goes through the thrust allocation and each thruster's
  limits [−29.4 N, 49 N]; the vehicle feels B f.

The controller sees the true η and η̇ = J(η)ν (the paper's Assumption 2: states are
measured); sensors and estimation come in with the HIL simulator. Plant and controller
share one fixed step (RK4 for the plant, zero-order hold on τ). Everything random comes
from the case's seed.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.allocation import ThrustAllocator
from controller.config import (
    CONFIG_DIR,
    ControllerConfig,
    SystemConfig,
    load_system_config,
)
from controller.config.loader import bounded, load_toml, parse_config
from controller.control.laws import make_control_law
from controller.kinematics import jacobian_into, jacobian_transpose_into
from hil_sim.disturbances import DisturbanceGenerator, DisturbanceSettings
from hil_sim.plant import Plant, PlantParams, vehicle_plant_params
from hil_sim.progress import Progress

FloatArray = NDArray[np.float64]

PAPER_DIR = CONFIG_DIR / "paper"
PAPER_CASES: tuple[str, ...] = ("rafsmc", "afsmc2", "smc")
RUN_MODES: tuple[str, ...] = ("ideal", "saturated")
#: A second study, not in the paper: the vehicle starts this much (m) below z_d(0), so
#: that s starts outside the boundary layer and the paper's gains meet the thruster limits.
OFFSET_STUDY_M = 0.3
OFFSET_KEY = "start_offset_0.3m"
HEAVE = 2


@dataclass(frozen=True)
class SimulationConfig:
    """Fixed-step simulation settings of a paper case."""

    duration_s: float = bounded(gt=0.0, le=3600.0)
    dt_s: float = bounded(gt=0.0, le=0.05)  # plant RK4 step = control period
    seed: int = bounded(ge=0)
    vehicle_file: Path = Path("../ariana-i.toml")  # relative to the case file
    heave_amplitude_m: float = 1.0  # z_d = A (1 − cos(ω t))
    heave_omega_rad_s: float = bounded(0.1 * math.pi, gt=0.0)
    # the vehicle starts this far above (−) or below (+) z_d(0) = 0; the paper: 0
    initial_heave_offset_m: float = bounded(0.0, ge=-10.0, le=10.0)


@dataclass(frozen=True)
class PaperCaseFile:
    """Schema of ``config/paper/<case>.toml``."""

    simulation: SimulationConfig
    controller: ControllerConfig
    disturbance: DisturbanceSettings = field(default_factory=DisturbanceSettings.paper)


@dataclass(frozen=True)
class PaperCase:
    """A parsed case with its vehicle."""

    name: str
    path: Path
    simulation: SimulationConfig
    controller: ControllerConfig
    disturbance: DisturbanceSettings
    system: SystemConfig


def load_paper_case(name_or_path: str | Path) -> PaperCase:
    """Load ``config/paper/<name>.toml`` (or a path), with the vehicle it names."""
    p = Path(name_or_path)
    if p.suffix != ".toml":
        p = PAPER_DIR / f"{name_or_path}.toml"
    case = parse_config(PaperCaseFile, load_toml(p), str(p))
    vehicle_path = case.simulation.vehicle_file
    if not vehicle_path.is_absolute():
        vehicle_path = (p.parent / vehicle_path).resolve()
    system = load_system_config(vehicle_path)
    return PaperCase(
        name=p.stem,
        path=p,
        simulation=case.simulation,
        controller=case.controller,
        disturbance=case.disturbance,
        system=system,
    )


def plant_params_from(system: SystemConfig) -> PlantParams:
    """Plant parameters from the vehicle config, restoring as the vehicle file says."""
    return vehicle_plant_params(system.vehicle, system.vehicle.restoring)


@dataclass
class RunRecord:
    """Time series of one run (preallocated; row i is time t[i])."""

    t: FloatArray
    eta: FloatArray
    eta_dot: FloatArray
    eta_d: FloatArray
    eta_d_dot: FloatArray
    tau_bar: FloatArray  # controller output, earth frame
    tau_body: FloatArray  # what reached the vehicle, body frame
    thruster_force: FloatArray  # N per thruster (ideal: B⁺τ, unbounded)
    s: FloatArray
    f_hat: FloatArray
    g_hat: FloatArray
    sigma: FloatArray

    @classmethod
    def empty(cls, n: int, n_thr: int) -> RunRecord:
        z6 = lambda: np.zeros((n, 6))  # noqa: E731
        return cls(
            t=np.zeros(n), eta=z6(), eta_dot=z6(), eta_d=z6(), eta_d_dot=z6(), tau_bar=z6(),
            tau_body=z6(), thruster_force=np.zeros((n, n_thr)), s=z6(), f_hat=z6(), g_hat=z6(),
            sigma=z6(),
        )  # fmt: skip

    def metrics(self) -> dict[str, float]:
        e = self.eta_d[:, HEAVE] - self.eta[:, HEAVE]
        half = len(e) // 2
        tz = self.tau_body[:, HEAVE]
        err_all = self.eta_d - self.eta
        return {
            "heave_rms_m": float(np.sqrt(np.mean(e**2))),
            "heave_max_abs_m": float(np.max(np.abs(e))),
            "heave_rms_last_half_m": float(np.sqrt(np.mean(e[half:] ** 2))),
            "heave_velocity_rms_mps": float(
                np.sqrt(np.mean((self.eta_d_dot[:, HEAVE] - self.eta_dot[:, HEAVE]) ** 2))
            ),
            "control_total_variation_N": float(np.sum(np.abs(np.diff(tz)))),
            "peak_heave_force_N": float(np.max(np.abs(tz))),
            "peak_thruster_force_N": float(np.max(np.abs(self.thruster_force))),
            "other_dof_max_abs_error": float(np.max(np.abs(np.delete(err_all, HEAVE, axis=1)))),
        }


def heave_reference(
    t: float, amplitude: float, omega: float, eta_d: FloatArray, eta_d_dot: FloatArray,
    eta_d_ddot: FloatArray,
) -> None:  # fmt: skip
    """z_d = A(1 − cos ωt), the other DOF held at 0 (paper Section V)."""
    eta_d[:] = 0.0
    eta_d_dot[:] = 0.0
    eta_d_ddot[:] = 0.0
    eta_d[HEAVE] = amplitude * (1.0 - math.cos(omega * t))
    eta_d_dot[HEAVE] = amplitude * omega * math.sin(omega * t)
    eta_d_ddot[HEAVE] = amplitude * omega * omega * math.cos(omega * t)


def run_case(case: PaperCase, mode: str, initial_heave_offset_m: float | None = None) -> RunRecord:
    """One 6-DOF run of ``case`` in ``mode`` (``ideal`` or ``saturated``).

    ``initial_heave_offset_m`` overrides the case's start offset (m, + is deeper).
    """
    if mode not in RUN_MODES:
        raise ValueError(f"mode must be one of {RUN_MODES}, got {mode!r}")
    sim = case.simulation
    dt = sim.dt_s
    n = round(sim.duration_s / dt) + 1
    law = make_control_law(case.controller, case.system.vehicle)
    alloc = ThrustAllocator.from_config(case.system.vehicle, case.system.allocation)
    pinv = np.linalg.pinv(alloc.B)
    x0 = np.zeros(12)
    x0[HEAVE] = (
        sim.initial_heave_offset_m if initial_heave_offset_m is None else initial_heave_offset_m
    )
    plant = Plant(plant_params_from(case.system), x0)
    dist = DisturbanceGenerator(case.disturbance, sim.seed)
    rec = RunRecord.empty(n, alloc.n)
    J = np.zeros((6, 6))
    JT = np.zeros((6, 6))
    eta_dot = np.zeros(6)
    eta_d, eta_d_dot, eta_d_ddot = np.zeros(6), np.zeros(6), np.zeros(6)
    active = np.ones(6, dtype=bool)
    tau_body = np.zeros(6)
    x = plant.state
    sig = law.signals
    for i in range(n):
        t = i * dt
        eta, nu = x[:6], x[6:]
        jacobian_into(eta, J)
        np.dot(J, nu, out=eta_dot)
        heave_reference(t, sim.heave_amplitude_m, sim.heave_omega_rad_s, eta_d, eta_d_dot,
                        eta_d_ddot)  # fmt: skip
        tau_bar = law.step(t, dt, eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot, active)
        jacobian_transpose_into(eta, JT)
        np.dot(JT, tau_bar, out=tau_body)
        if mode == "saturated":
            f = alloc.allocate(tau_body)
            applied = alloc.achieved
        else:
            f = pinv @ tau_body
            applied = tau_body
        rec.t[i] = t
        rec.eta[i] = eta
        rec.eta_dot[i] = eta_dot
        rec.eta_d[i] = eta_d
        rec.eta_d_dot[i] = eta_d_dot
        rec.tau_bar[i] = tau_bar
        rec.tau_body[i] = applied
        rec.thruster_force[i] = f
        rec.s[i] = sig["s"]
        rec.f_hat[i] = sig["f_hat"]
        if "g_hat" in sig:
            rec.g_hat[i] = sig["g_hat"]
        if "sigma" in sig:
            rec.sigma[i] = sig["sigma"]
        if i + 1 < n:
            p = dist.sample(t, dt, eta[3:])
            x = plant.step(t, dt, applied, p, dist.current_ned(t))
    return rec


def run_paper(
    out_dir: Path | None,
    cases: tuple[str, ...] = PAPER_CASES,
    plots: bool = True,
    initial_heave_offset_m: float | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run every case in both modes; write results.json and figures when ``out_dir`` is set."""
    results: dict[str, Any] = {"cases": {}}
    done = 0
    records: dict[str, dict[str, RunRecord]] = {}
    offset_records: dict[str, dict[str, RunRecord]] = {}
    for name in cases:
        case = load_paper_case(name)
        records[name] = {}
        offset_records[name] = {}
        entry: dict[str, Any] = {}
        offset_entry: dict[str, Any] = {}
        for mode in RUN_MODES:
            rec = run_case(case, mode, initial_heave_offset_m)
            records[name][mode] = rec
            entry[mode] = rec.metrics()
            rec = run_case(case, mode, OFFSET_STUDY_M)
            offset_records[name][mode] = rec
            offset_entry[mode] = rec.metrics()
            done += 2
            if progress is not None:
                progress.update(done, f"{name} {mode}")
        entry[OFFSET_KEY] = offset_entry
        entry["config"] = str(case.path)
        entry["seed"] = case.simulation.seed
        entry["dt_s"] = case.simulation.dt_s
        entry["duration_s"] = case.simulation.duration_s
        results["cases"][name] = entry
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "results.json").write_text(json.dumps(results, indent=2) + "\n")
        if plots:
            from hil_sim.paper_plots import write_paper_figures

            figs = write_paper_figures(records, offset_records, out_dir)
            results["figures"] = [str(p) for p in figs]
    return results


def format_table(results: dict[str, Any]) -> str:
    """A fixed-width table of the headline metrics."""
    cols = [
        ("heave_rms_m", "RMS e_z m", "{:.4f}"),
        ("heave_max_abs_m", "max|e_z| m", "{:.4f}"),
        ("heave_rms_last_half_m", "RMS 30-60s m", "{:.4f}"),
        ("control_total_variation_N", "TV(τ_z) N", "{:.1f}"),
        ("peak_heave_force_N", "peak τ_z N", "{:.1f}"),
        ("peak_thruster_force_N", "peak thr N", "{:.1f}"),
    ]
    head = f"{'controller':<10} {'forces':<10} " + " ".join(f"{c[1]:>13}" for c in cols)
    lines = []
    for title, pick in (
        ("As the paper: the vehicle starts on the reference", lambda e: e),
        (f"Study: the vehicle starts {OFFSET_STUDY_M} m below z_d(0)", lambda e: e[OFFSET_KEY]),
    ):
        lines += ["", title, head, "-" * len(head)]
        for name, entry in results["cases"].items():
            for mode in RUN_MODES:
                m = pick(entry)[mode]
                lines.append(
                    f"{name:<10} {mode:<10} "
                    + " ".join(f"{c[2].format(m[c[0]]):>13}" for c in cols)
                )
    return "\n".join(lines).lstrip("\n")
