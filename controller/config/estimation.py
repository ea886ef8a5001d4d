"""The state estimator's parameters (``[estimator]``): physics, timeouts, ranges, noise."""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.config.loader import ConfigValueError, bounded

STANDARD_GRAVITY_M_S2: float = 9.80665  # g_n, CGPM 1901 (m/s²)
SEAWATER_DENSITY_KG_M3: float = 1025.0  # typical surface seawater (kg/m³); fresh water: 997
STANDARD_ATMOSPHERE_PA: float = 101325.0  # ISO 2533 sea-level pressure (Pa)

SURFACE_RING = 512  # pressure samples kept for the surface capture (10 s at 50 Hz)


@dataclass(frozen=True)
class EstimatorConfig:
    """Parameters of :class:`StateEstimator` (SI units; names carry them).

    Noise densities are one-sided white-noise amplitudes: a density ``d`` in
    ``m/s²/√Hz`` is a continuous process noise with PSD ``d²`` (m²/s³).
    """

    # physics
    water_density_kg_m3: float = bounded(SEAWATER_DENSITY_KG_M3, ge=900.0, le=1100.0)
    gravity_m_s2: float = bounded(STANDARD_GRAVITY_M_S2, ge=9.7, le=9.9)
    surface_pressure_Pa: float = bounded(STANDARD_ATMOSPHERE_PA, ge=70_000.0, le=110_000.0)
    # the compass reads magnetic north (docs/protocol.md §1.8); NED x is true north: the
    # local declination (east positive, rad; the site's, from a magnetic model) is added to
    # every heading
    magnetic_declination_rad: float = bounded(0.0, ge=-math.pi, le=math.pi)
    # surface capture (capture_surface_pressure)
    surface_capture_window_s: float = bounded(2.0, gt=0.0, le=10.0)
    surface_capture_min_samples: int = bounded(10, ge=1, le=SURFACE_RING)
    surface_capture_max_spread_Pa: float = bounded(1000.0, gt=0.0)  # ≈ 10 cm of water
    # staleness timeouts
    pressure_timeout_s: float = bounded(0.2, gt=0.0)
    attitude_timeout_s: float = bounded(0.2, gt=0.0)
    heading_timeout_s: float = bounded(0.3, gt=0.0)
    accel_timeout_s: float = bounded(0.2, gt=0.0)
    rates_timeout_s: float = bounded(0.1, gt=0.0)
    position_timeout_s: float = bounded(1.0, gt=0.0)
    # range checks (a sample outside is rejected)
    pressure_min_Pa: float = bounded(80_000.0, gt=0.0)  # below any surface pressure we dive at
    pressure_max_Pa: float = bounded(2_000_000.0, gt=0.0)  # ≈ 189 m of seawater
    temperature_min_C: float = bounded(-5.0)
    temperature_max_C: float = bounded(50.0)
    roll_limit_rad: float = bounded(1.2, gt=0.0, lt=math.pi)  # |φ| ≤ 69°
    pitch_limit_rad: float = bounded(1.2, gt=0.0, lt=1.5)  # |θ| ≤ 69°, away from T's singularity
    accel_limit_m_s2: float = bounded(50.0, gt=0.0)  # per axis, ≈ 5 g
    rate_limit_rad_s: float = bounded(8.7, gt=0.0)  # per axis, ≈ 500 °/s
    position_limit_m: float = bounded(10_000.0, gt=0.0)  # |x|, |y|
    # measurement noise (standard deviations)
    pressure_noise_Pa: float = bounded(20.0, gt=0.0)
    attitude_noise_rad: float = bounded(0.005, gt=0.0)
    heading_noise_rad: float = bounded(0.01, gt=0.0)
    rates_noise_rad_s: float = bounded(0.01, gt=0.0)
    position_noise_m: float = bounded(0.1, gt=0.0)
    accel_noise_m_s2: float = bounded(0.02, gt=0.0)  # accelerometer, per sample and axis
    # the attitude estimate's error, through which g leaks into the horizontal acceleration
    accel_tilt_noise_rad: float = bounded(0.002, ge=0.0)
    # process noise of the [p, v, d, b] filters (p̈ = a_m + d + w_v, ḋ = w_d, ḃ = w_b)
    translation_accel_density_m_s2_rtHz: float = bounded(0.005, gt=0.0)  # w_v of x, y, z
    translation_disturbance_density_m_s3_rtHz: float = bounded(0.1, gt=0.0)  # w_d of x, y, z
    angle_accel_density_rad_s2_rtHz: float = bounded(0.005, gt=0.0)  # w_v of φ, θ, ψ
    angle_disturbance_density_rad_s3_rtHz: float = bounded(0.03, gt=0.0)  # w_d of φ, θ, ψ
    accel_bias_density_m_s3_rtHz: float = bounded(1e-3, ge=0.0)  # w_b: bias random walk
    accel_bias_initial_sigma_m_s2: float = bounded(0.05, ge=0.0)
    disturbance_initial_sigma: float = bounded(0.3, gt=0.0)  # d at a filter's start, m/s² | rad/s²
    # the commanded wrench through the nominal model as the filters' process model (a_m);
    # off: a_m = 0 (a kinematic filter)
    command_model: bool = True
    # w_v of the angle filters without the model (no model, or the model off) or without
    # fresh gyros: what the model does not predict must then be followed from the gyros or
    # the angles alone (x, y, z keep theirs: the accelerometer measures their acceleration)
    kinematic_angle_accel_density_rad_s2_rtHz: float = bounded(0.5, gt=0.0)
    initial_rate_sigma: float = bounded(0.5, gt=0.0)  # m/s | rad/s, at (re)start of a filter
    # a pressure-depth this far (m) from the filter's prediction restarts the depth filter
    # from the measurement instead of being fused (a jump no vehicle makes between samples;
    # fusing it would load the accelerometer-bias state and leave a long transient)
    depth_reset_innovation_m: float = bounded(1.0, gt=0.0)
    # a noisy sensor never repeats itself exactly: a stream whose value stays identical for
    # this long (and at least 3 samples) is frozen: invalid at once, its samples rejected
    # until the value moves (0: never)
    frozen_after_s: float = bounded(0.5, ge=0.0, le=600.0)

    def __post_init__(self) -> None:
        if self.pressure_min_Pa >= self.pressure_max_Pa:
            raise ConfigValueError("pressure_min_Pa", "must be < pressure_max_Pa")
        if not self.pressure_min_Pa <= self.surface_pressure_Pa <= self.pressure_max_Pa:
            raise ConfigValueError(
                "surface_pressure_Pa", "must lie within [pressure_min_Pa, pressure_max_Pa]"
            )
        if self.temperature_min_C >= self.temperature_max_C:
            raise ConfigValueError("temperature_min_C", "must be < temperature_max_C")
