"""The control laws' gains (``[controller]``) and the allocation's priorities (``[allocation]``).

Per-DOF vectors are ordered x, y, z, roll, pitch, yaw (earth frame, NED, z down).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from controller.config.loader import ConfigValueError, bounded
from controller.dof import N_DOF

Vec6 = tuple[float, ...]

class ControllerKind(enum.Enum):
    """Which control law runs in each DOF."""

    RAFSMC = "rafsmc"  # robust adaptive fuzzy sliding mode (the paper's case 1)
    AFSMC2 = "afsmc2"  # adaptive fuzzy SMC, ĝ fixed with a model error (the paper's case 2)
    SMC = "smc"  # sliding mode with the nominal model (eq. 15 with sat)
    PID = "pid"  # PID with anti-windup, the practitioner's baseline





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
    # Not in the paper (docs/tuning.md). A dead zone of this half-width on s for the three
    # adaptation laws, s_Δ = s − δ sat(s/δ), sized to the noise of s rather than to φ;
    # 0: none (m/s, rad/s). Exclusive with adapt_in_boundary_layer.
    dead_zone: Vec6 = bounded((0.0,) * 6, length=6, ge=0.0)
    # σ-modification (leakage) of Θ̂_f towards Θ_f0 and of the ĝ rules towards ĝ(0),
    # weighted by each rule's firing strength, 1/s; 0: none (the paper)
    leakage_f: Vec6 = bounded((0.0,) * 6, length=6, ge=0.0)
    leakage_m: Vec6 = bounded((0.0,) * 6, length=6, ge=0.0)
    # Not in the paper (its case 1 knows nothing of F): f̂ = f_nom(η, η̇) + Ω(s)ᵀΘ̂_f, with
    # f_nom the nominal model's (vehicle file) damping and Coriolis acceleration, so that
    # the approximator learns the model's error and the disturbance (docs/tuning.md)
    nominal_model: bool = False
    # Not in the paper (docs/tuning.md): f̂ also takes the estimator's disturbance estimate
    # d̂ (the acceleration the nominal model does not explain with the commanded wrench),
    # low-passed at this cut-off per DOF, Hz; 0: off (the paper). Needs nominal_model and
    # the estimator's command model.
    disturbance_feedforward_hz: Vec6 = bounded((0.0,) * 6, length=6, ge=0.0, le=50.0)

    def __post_init__(self) -> None:
        if any(self.disturbance_feedforward_hz) and not self.nominal_model:
            raise ConfigValueError(
                "disturbance_feedforward_hz",
                "needs nominal_model = true: d̂ is what the nominal model does not explain, "
                "f̂ = f_nom + d̂ + Ω(s)ᵀΘ̂_f",
            )
        if self.adapt_in_boundary_layer and any(self.dead_zone):
            raise ConfigValueError(
                "dead_zone", "is exclusive with adapt_in_boundary_layer (which uses φ)"
            )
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
    # as RAFSMC's (not in the paper): a dead zone on s, leakage of Θ̂_f, the nominal prior
    dead_zone: Vec6 = bounded((0.0,) * 6, length=6, ge=0.0)  # m/s | rad/s
    leakage_f: Vec6 = bounded((0.0,) * 6, length=6, ge=0.0)  # 1/s
    nominal_model: bool = False

    def __post_init__(self) -> None:
        if self.adapt_in_boundary_layer and any(self.dead_zone):
            raise ConfigValueError(
                "dead_zone", "is exclusive with adapt_in_boundary_layer (which uses φ)"
            )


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
    # reference feed-forward with the nominal mass: + M_ii η̈_d (the same model RAFSMC's ĝ(0)
    # and u carry)
    mass_feedforward: bool = False
    # and the nominal damping and Coriolis terms cancelled: + M_ii (−f_nom(η, η̇)), as
    # RAFSMC's nominal_model (the same knowledge of the vehicle for both)
    nominal_model: bool = False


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
    # first-order low-pass on every law's τ̄ per DOF (cut-off, Hz; 0: none), applied by the
    # pipeline before Jᵀ and the allocation: smooth thruster commands (docs/tuning.md)
    command_filter_hz: Vec6 = bounded((0.0,) * 6, length=6, ge=0.0, le=100.0)

    def __post_init__(self) -> None:
        if getattr(self, self.kind.value) is None:
            raise ConfigValueError(
                self.kind.value, f"kind = {self.kind.value!r} needs a [{self.kind.value}] table"
            )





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
