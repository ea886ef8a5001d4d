"""Configuration schema of the vehicle, its thrusters and its controllers.

Parsed once from ``config/ariana-i.toml`` (see :func:`load_system_config`) into
frozen dataclasses. Per-DOF vectors are ordered ``x, y, z, roll, pitch, yaw``
(earth frame η, NED, z down) or ``surge, sway, heave, roll, pitch, yaw`` (body
frame ν) and have 6 elements. Units are in the field names or the comments.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from pathlib import Path

from controller.configfile import (
    ConfigError,
    ConfigValueError,
    bounded,
    load_toml,
    parse_config,
)
from controller.dof import DOF_NAMES, N_DOF
from controller.estimation import EstimatorConfig
from controller.mavlink_config import MavlinkConfig
from controller.references import SetpointConfig

#: The repository's ``config/`` folder (the project runs from a checkout or an editable install).
CONFIG_DIR = Path(__file__).resolve().parents[1] / "config"
DEFAULT_VEHICLE_CONFIG = CONFIG_DIR / "ariana-i.toml"

Vec6 = tuple[float, ...]
Vec3 = tuple[float, ...]


class ControllerKind(enum.Enum):
    """Which control law runs in each DOF."""

    RAFSMC = "rafsmc"  # robust adaptive fuzzy sliding mode (the paper's case 1)
    AFSMC2 = "afsmc2"  # adaptive fuzzy SMC, ĝ fixed with a model error (the paper's case 2)
    SMC = "smc"  # sliding mode with the nominal model (eq. 15 with sat)
    PID = "pid"  # PID with anti-windup, the practitioner's baseline


# --------------------------------------------------------------------------- vehicle


@dataclass(frozen=True)
class RestoringConfig:
    """Restoring forces g(η) (Fossen 2011, eq. 4.6). Off for the paper's cases."""

    enabled: bool = False
    weight_N: float = bounded(0.0, ge=0.0)  # W = m g
    buoyancy_N: float = bounded(0.0, ge=0.0)  # B = ρ g ∇
    cg_m: Vec3 = bounded((0.0, 0.0, 0.0), length=3)  # r_g, body frame
    cb_m: Vec3 = bounded((0.0, 0.0, 0.0), length=3)  # r_b, body frame

    def __post_init__(self) -> None:
        if self.enabled and self.weight_N == 0.0 and self.buoyancy_N == 0.0:
            raise ConfigValueError("enabled", "restoring enabled but weight_N = buoyancy_N = 0")


@dataclass(frozen=True)
class ThrusterConfig:
    """One fixed-pitch thruster: placement, force limits and T = C_T n|n| (eq. 7)."""

    name: str
    node_id: int = bounded(gt=0, le=8)  # CAN node of its driver (docs/protocol.md)
    position_m: Vec3 = bounded(length=3)  # body frame, from the origin (CG)
    direction: Vec3 = bounded(length=3)  # unit vector of positive thrust, body frame
    force_min_N: float = bounded(lt=0.0)  # full reverse thrust (negative)
    force_max_N: float = bounded(gt=0.0)  # full forward thrust
    ct_forward_N_per_rps2: float = bounded(gt=0.0)  # C_T for n > 0, N/(rev/s)²
    ct_reverse_N_per_rps2: float = bounded(gt=0.0)  # C_T for n < 0, N/(rev/s)²
    time_constant_s: float = bounded(0.05, gt=0.0)  # rotor speed first-order lag (simulator)

    def __post_init__(self) -> None:
        norm = math.sqrt(sum(c * c for c in self.direction))
        if abs(norm - 1.0) > 1e-6:
            raise ConfigValueError("direction", f"must be a unit vector (norm {norm:.6g})")
        if self.force_min_N >= self.force_max_N:
            raise ConfigValueError("force_min_N", "must be < force_max_N")

    @property
    def max_speed_rps(self) -> float:
        """Propeller speed at full forward thrust, rev/s."""
        return math.sqrt(self.force_max_N / self.ct_forward_N_per_rps2)

    @property
    def min_speed_rps(self) -> float:
        """Propeller speed at full reverse thrust (negative), rev/s."""
        return -math.sqrt(-self.force_min_N / self.ct_reverse_N_per_rps2)


@dataclass(frozen=True)
class VehicleConfig:
    """The body-frame model M ν̇ + C(ν)ν + D(ν)ν + g(η) + P = τ (paper eq. 8)."""

    name: str
    # M = M_RB + M_A, diagonal: kg (surge, sway, heave), kg·m² (roll, pitch, yaw)
    mass_diag: Vec6 = bounded(length=6, gt=0.0)
    # D(ν)ν = diag(d_lin + d_quad |ν|) ν: N·s/m, N·m·s/rad
    damping_linear: Vec6 = bounded(length=6, ge=0.0)
    # N·s²/m², N·m·s²/rad²
    damping_quadratic: Vec6 = bounded(length=6, ge=0.0)
    thrusters: tuple[ThrusterConfig, ...] = bounded(min_len=6)
    restoring: RestoringConfig = RestoringConfig()

    def __post_init__(self) -> None:
        names = [t.name for t in self.thrusters]
        if len(set(names)) != len(names):
            raise ConfigValueError("thrusters", "thruster names must be unique")
        nodes = [t.node_id for t in self.thrusters]
        if len(set(nodes)) != len(nodes):
            raise ConfigValueError("thrusters", "thruster node_id values must be unique")


# --------------------------------------------------------------------------- controllers


@dataclass(frozen=True)
class FuzzyConfig:
    """Zero-order Sugeno approximator on s (eq. 17-20): uniform triangular sets."""

    # half-width of the universe of s per DOF (m/s, rad/s): centres span [-s_range, s_range]
    s_range: Vec6 = bounded(length=6, gt=0.0)
    n_sets: int = bounded(13, ge=3, le=101)


@dataclass(frozen=True)
class RafsmcConfig:
    """RAFSMC gains (paper Section V, case 1) and the projection bounds the paper omits."""

    k: Vec6 = bounded(length=6, ge=0.0)  # K: switching gain, m/s² | rad/s²
    lam: Vec6 = bounded(length=6, gt=0.0)  # Λ: sliding-surface slope, 1/s
    phi: Vec6 = bounded(length=6, gt=0.0)  # Φ: boundary-layer width, m/s | rad/s
    eps0: float = bounded(gt=0.0)  # ε0: regulariser of the inverse of ĝ
    eps_m_bar: Vec6 = bounded(length=6, ge=0.0)  # ε̄_m: bound of the ĝ approximation error
    eps_f_bar: Vec6 = bounded(length=6, ge=0.0)  # ε̄_f: bound of the f̂ error, m/s²
    gamma_f: Vec6 = bounded(length=6, ge=0.0)  # γ_f: f̂ adaptation rate
    gamma_m: Vec6 = bounded(length=6, ge=0.0)  # γ_m: ĝ adaptation rate
    mu0: float = bounded(gt=0.0)  # μ0 of Assumption 1 (M̄⁻¹ > μ0 I)
    gamma_0: Vec6 = bounded(length=6, ge=0.0)  # γ_0: σ adaptation rate
    sigma0: Vec6 = bounded(length=6, gt=0.0)  # σ(0), also σ's upper bound (not in the paper)
    sigma_min: Vec6 = bounded(length=6, gt=0.0)  # σ's lower projection bound (σ_min > 0)
    g_min: Vec6 = bounded(length=6, gt=0.0)  # ĝ lower bound, 1/kg | 1/(kg·m²)
    g_max: Vec6 = bounded(length=6, gt=0.0)  # ĝ upper bound
    theta_f0: float = 0.0  # initial rule outputs of f̂, m/s² (paper: 0)
    theta_m0: Vec6 = bounded((0.1,) * 6, length=6, gt=0.0)  # initial rules of ĝ (paper: 0.1)
    theta_f_max: float = bounded(100.0, gt=0.0)  # |Θ_f| projection bound, m/s²
    fuzzy: FuzzyConfig = FuzzyConfig(s_range=(0.5,) * 6)
    # Adapt on s_Δ = s − φ sat(s/φ) (eq. 42: a dead zone inside the boundary layer)
    # instead of s (eq. 29-31 as written). Off for the paper's cases.
    adapt_in_boundary_layer: bool = False

    def __post_init__(self) -> None:
        for i in range(N_DOF):
            if self.sigma_min[i] > self.sigma0[i]:
                raise ConfigValueError(f"sigma_min[{i}]", "must be <= sigma0")
            if self.g_min[i] >= self.g_max[i]:
                raise ConfigValueError(f"g_min[{i}]", "must be < g_max")
            if not self.g_min[i] <= self.theta_m0[i] <= self.g_max[i]:
                raise ConfigValueError(f"theta_m0[{i}]", "must lie in [g_min, g_max]")


@dataclass(frozen=True)
class Afsmc2Config:
    """AFSMC2 (paper case 2): f̂ adapted, ĝ fixed from the nominal mass with an error."""

    k: Vec6 = bounded(length=6, ge=0.0)  # m/s² | rad/s²
    lam: Vec6 = bounded(length=6, gt=0.0)  # 1/s
    phi: Vec6 = bounded(length=6, gt=0.0)  # m/s | rad/s
    gamma_f: Vec6 = bounded(length=6, ge=0.0)
    # relative error of the fixed ĝ = (1 + e)/M_ii; the paper allows up to ±40 %
    g_model_error: Vec6 = bounded(length=6, gt=-1.0, lt=10.0)
    theta_f0: float = 0.0  # m/s²
    theta_f_max: float = bounded(100.0, gt=0.0)  # m/s²
    fuzzy: FuzzyConfig = FuzzyConfig(s_range=(0.5,) * 6)
    adapt_in_boundary_layer: bool = False


@dataclass(frozen=True)
class SmcConfig:
    """SMC (eq. 15 with sat(s/φ)) on the nominal, uncertain, decoupled model."""

    k: Vec6 = bounded(length=6, ge=0.0)  # m/s² | rad/s²
    lam: Vec6 = bounded(length=6, gt=0.0)  # 1/s
    phi: Vec6 = bounded(length=6, gt=0.0)  # m/s | rad/s
    mass_model_error: Vec6 = bounded((0.0,) * 6, length=6, gt=-1.0, lt=10.0)  # m̂ = (1+e) M
    damping_model_error: Vec6 = bounded((0.0,) * 6, length=6, ge=-1.0, lt=10.0)  # D̂ = (1+e) D


@dataclass(frozen=True)
class PidConfig:
    """PID per DOF on the earth-frame error, output an earth-frame force/moment."""

    kp: Vec6 = bounded(length=6, ge=0.0)  # N/m | N·m/rad
    ki: Vec6 = bounded(length=6, ge=0.0)  # N/(m·s) | N·m/(rad·s)
    kd: Vec6 = bounded(length=6, ge=0.0)  # N·s/m | N·m·s/rad
    output_limit: Vec6 = bounded(length=6, gt=0.0)  # |τ̄| limit, N | N·m (anti-windup)
    integral_limit: Vec6 = bounded(length=6, ge=0.0)  # |Ki ∫e| limit, N | N·m


@dataclass(frozen=True)
class ControllerConfig:
    """The control law in use, with the gains of every law that is configured."""

    kind: ControllerKind
    rafsmc: RafsmcConfig | None = None
    afsmc2: Afsmc2Config | None = None
    smc: SmcConfig | None = None
    pid: PidConfig | None = None
    # |τ̄| clamp on any law's output before allocation, N | N·m (keeps numbers finite)
    output_limit: Vec6 = bounded((1.0e4,) * 6, length=6, gt=0.0)

    def __post_init__(self) -> None:
        if getattr(self, self.kind.value) is None:
            raise ConfigValueError(
                self.kind.value, f"kind = {self.kind.value!r} needs a [{self.kind.value}] table"
            )


# --------------------------------------------------------------------------- allocation


class AllocationPriority(enum.Enum):
    """Groups of body-frame DOF served in order when the demand is infeasible."""

    HEAVE_ATTITUDE = "heave_roll_pitch"
    YAW = "yaw"
    TRANSLATION = "surge_sway"


@dataclass(frozen=True)
class AllocationConfig:
    """Thrust allocation: priority levels, highest first (docs/assumptions.md)."""

    priorities: tuple[AllocationPriority, ...] = (
        AllocationPriority.HEAVE_ATTITUDE,
        AllocationPriority.YAW,
        AllocationPriority.TRANSLATION,
    )

    def __post_init__(self) -> None:
        if sorted(p.value for p in self.priorities) != sorted(p.value for p in AllocationPriority):
            raise ConfigValueError(
                "priorities", "must name each of heave_roll_pitch, yaw, surge_sway exactly once"
            )


# --------------------------------------------------------------------------- service


@dataclass(frozen=True)
class ServiceConfig:
    """The fixed-rate loop (docs/service.md)."""

    rate_hz: float = bounded(200.0, ge=10.0, le=2000.0)  # control rate, Hz
    fifo_priority: int = bounded(0, ge=0, le=99)  # SCHED_FIFO priority; 0: stay SCHED_OTHER
    # the stall watchdog sends neutral commands when no cycle completed for this long, s
    stall_timeout_s: float = bounded(0.1, gt=0.0, le=5.0)
    status_log_period_s: float = bounded(10.0, gt=0.0)  # one INFO line of loop figures, s
    capture_surface_pressure: bool = True  # average pressure over the first cycles as P_surface


@dataclass(frozen=True)
class SerialConfig:
    """The sensor board's link (docs/protocol.md §1)."""

    url: str = "/dev/ttyUSB0"  # pyserial URL: a device, a pty path, loop://, socket://h:p
    baudrate: int = bounded(921_600, gt=0)  # Bd, 8N1


@dataclass(frozen=True)
class CanConfig:
    """The thruster drivers' bus (docs/protocol.md §2), opened through python-can."""

    interface: str = "socketcan"  # python-can interface name: socketcan, virtual, pcan, ...
    channel: str = "can0"
    bitrate: int = bounded(500_000, gt=0)  # bit/s
    send_timeout_s: float = bounded(0.002, gt=0.0, le=0.1)  # per frame


@dataclass(frozen=True)
class FailsafeConfig:
    """Triggers and actions of the failsafes (docs/service.md has the table)."""

    driver_timeout_s: float = bounded(0.25, gt=0.0)  # no status from a driver for this long
    max_depth_m: float = bounded(100.0, gt=0.0)  # deeper than this: ascend override
    max_depth_hysteresis_m: float = bounded(0.5, ge=0.0)  # clears this far above max_depth_m
    ascend_force_N: float = bounded(60.0, gt=0.0)  # upward body heave force while too deep
    clear_after_s: float = bounded(0.5, ge=0.0)  # a cleared trigger must stay clear this long
    pilot_input_timeout_s: float = bounded(0.5, gt=0.0)  # pilot share goes to zero after this


@dataclass(frozen=True)
class PilotConfig:
    """Pilot inputs in [-1, 1] per body DOF become forces: input × max_wrench."""

    max_wrench: Vec6 = bounded((60.0, 60.0, 80.0, 10.0, 10.0, 20.0), length=6, gt=0.0)  # N, N·m


@dataclass(frozen=True)
class RecordsConfig:
    """Run record and CAN log (written by a background thread, never by the loop)."""

    directory: str = ""  # "" disables the run record; else a folder for run.csv
    can_log: str = ""  # "" disables; else a .asc or .log path for python-can's logger
    flush_period_s: float = bounded(0.5, gt=0.0)
    ring_rows: int = bounded(8192, ge=64)  # rows buffered between the loop and the writer


# --------------------------------------------------------------------------- top level


@dataclass(frozen=True)
class SystemConfig:
    """Everything ``config/ariana-i.toml`` holds."""

    vehicle: VehicleConfig
    controller: ControllerConfig
    allocation: AllocationConfig = AllocationConfig()
    service: ServiceConfig = ServiceConfig()
    serial: SerialConfig = SerialConfig()
    can: CanConfig = CanConfig()
    failsafe: FailsafeConfig = FailsafeConfig()
    pilot: PilotConfig = PilotConfig()
    records: RecordsConfig = RecordsConfig()
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    setpoint: SetpointConfig = field(default_factory=SetpointConfig)
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)


def load_system_config(path: str | Path = DEFAULT_VEHICLE_CONFIG) -> SystemConfig:
    """Parse the vehicle file; raises :class:`ConfigError` naming the file and key."""
    p = Path(path)
    return parse_config(SystemConfig, load_toml(p), str(p))


__all__ = [
    "CONFIG_DIR",
    "DEFAULT_VEHICLE_CONFIG",
    "DOF_NAMES",
    "N_DOF",
    "Afsmc2Config",
    "AllocationConfig",
    "AllocationPriority",
    "ConfigError",
    "ControllerConfig",
    "ControllerKind",
    "FuzzyConfig",
    "PidConfig",
    "RafsmcConfig",
    "RestoringConfig",
    "SmcConfig",
    "SystemConfig",
    "ThrusterConfig",
    "VehicleConfig",
    "load_system_config",
]
