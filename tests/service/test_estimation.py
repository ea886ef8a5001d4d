"""StateEstimator: depth, surface capture, unwrap, filters, validity, rejection."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from controller.config import EstimatorConfig
from controller.config.loader import ConfigValueError
from controller.estimation import (
    Counter,
    Source,
    SourceStatus,
    StateEstimator,
    SurfaceCaptureError,
)
from controller.kinematics import rzyx, tzyx, wrap_to_pi

G = 9.80665
RHO = 1025.0
P0 = 101325.0


def pressure_at(z_m: float, rho: float = RHO, p_surface: float = P0) -> float:
    return p_surface + rho * G * z_m


def level_attitude(e: StateEstimator, t: float, roll: float = 0.0, pitch: float = 0.0) -> None:
    e.on_attitude(t, roll, pitch)


# --------------------------------------------------------------------------- depth


def test_depth_from_pressure_seawater_numbers() -> None:
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.0))
    # 10 m of seawater: 1025 kg/m³ * 9.80665 m/s² * 10 m = 100518.16 Pa over 101325 Pa
    assert e.on_pressure(0.0, 201843.16, 12.0)
    out = e.estimate(0.0)
    assert out.valid[2]
    assert out.eta[2] == pytest.approx(100518.16 / (1025.0 * 9.80665), abs=1e-9)
    assert out.eta[2] == pytest.approx(10.0, abs=1e-6)
    assert out.raw[Source.PRESSURE, 3] == pytest.approx(10.0, abs=1e-6)


def test_depth_fresh_water_and_configured_surface() -> None:
    cfg = EstimatorConfig(water_density_kg_m3=997.0, surface_pressure_Pa=100000.0)
    e = StateEstimator(cfg)
    e.on_pressure(0.0, 100000.0 + 997.0 * G * 2.5, 20.0)
    assert e.estimate(0.0).eta[2] == pytest.approx(2.5, abs=1e-9)


def test_surface_capture_averages_the_window_and_shifts_depth() -> None:
    e = StateEstimator(EstimatorConfig(surface_capture_window_s=1.0))
    rng = np.random.default_rng(1)
    ps = 100600.0 + rng.normal(0.0, 20.0, 200)
    for k, p in enumerate(ps):
        e.on_pressure(k * 0.02, float(p), 15.0)
    t_end = 199 * 0.02
    got = e.capture_surface_pressure(t_end)
    expected = float(np.mean(ps[-51:]))  # samples in [t_end - 1 s, t_end] at 50 Hz
    assert got == pytest.approx(expected, abs=1e-9)
    assert e.surface_pressure_Pa == got
    assert e.estimate(t_end).eta[2] == pytest.approx(0.0, abs=5e-3)
    # after the capture a dive to 3 m reads 3 m against the captured surface
    for k in range(1, 100):
        e.on_pressure(t_end + 0.02 * k, got + RHO * G * 3.0, 15.0)
    assert e.estimate(t_end + 2.0).eta[2] == pytest.approx(3.0, abs=1e-3)


def test_surface_capture_refuses_too_few_or_moving() -> None:
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.0))
    for k in range(3):
        e.on_pressure(k * 0.02, 101000.0, 15.0)
    with pytest.raises(SurfaceCaptureError, match="need 10"):
        e.capture_surface_pressure(0.04)
    for k in range(3, 100):  # diving: pressure rising 30 kPa over 2 s
        e.on_pressure(k * 0.02, 101000.0 + 300.0 * k, 15.0)
    with pytest.raises(SurfaceCaptureError, match="spread"):
        e.capture_surface_pressure(99 * 0.02)
    assert e.surface_pressure_Pa == P0
    with pytest.raises(SurfaceCaptureError):
        e.set_surface_pressure(math.nan)


# --------------------------------------------------------------------------- heading


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_heading_unwrap_through_180_deg_is_continuous(direction: float) -> None:
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.0))
    t = 0.0
    yaws = []
    for k in range(41):  # 160° → 200° (or −160° → −200°), in 1° steps, wrapped
        t = 0.05 * k
        h = wrap_to_pi(direction * math.radians(160.0 + k))
        assert -math.pi < h <= math.pi
        assert e.on_heading(t, h)
        yaws.append(float(e.output.raw[Source.HEADING, 2]))
    steps = np.diff(yaws)
    assert np.all(np.abs(steps - direction * math.radians(1.0)) < 1e-9)
    assert yaws[-1] == pytest.approx(direction * math.radians(200.0), abs=1e-9)
    out = e.estimate(t)
    assert out.valid[5]
    assert out.eta[5] == pytest.approx(direction * math.radians(200.0), abs=0.01)
    assert out.eta_dot[5] == pytest.approx(direction * math.radians(20.0), rel=0.05)


def test_heading_outside_pi_is_rejected() -> None:
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.0))
    assert not e.on_heading(0.0, math.radians(270.0))  # degrees or [0, 2π) by mistake
    assert e.output.counters[Source.HEADING, Counter.OUT_OF_RANGE] == 1
    assert e.on_heading(0.1, math.pi)


# --------------------------------------------------------------------------- vertical KF


def simulate_dive(use_accel: bool, seed: int = 3, duration_s: float = 60.0) -> tuple[float, float]:
    """Sinusoidal dive z = 2 + 1 − cos(0.1π t), tilted vehicle; RMS velocity errors.

    Pressure at 50 Hz with 20 Pa σ; accelerometer at 100 Hz with 0.05 m/s² σ and a
    0.03 m/s² bias; estimates at the 100 Hz loop, sampled midway between samples.
    Returns (RMS of the estimator's ż error, RMS of the finite difference of depth).
    """
    rng = np.random.default_rng(seed)
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.0))
    w = 0.1 * math.pi
    roll, pitch, yaw = 0.08, -0.05, 0.4
    R = rzyx(roll, pitch, yaw)
    bias_body = np.array([0.0, 0.0, 0.03])
    err, fd_err = [], []
    z_prev = None
    dt = 0.01
    for k in range(int(duration_s / dt)):
        t = k * dt
        z = 3.0 - math.cos(w * t)
        zd = w * math.sin(w * t)
        zdd = w * w * math.cos(w * t)
        e.on_attitude(t, roll + rng.normal(0, 0.002), pitch + rng.normal(0, 0.002))
        e.on_heading(t, yaw)
        if use_accel:
            f = R.T @ (np.array([0.0, 0.0, zdd]) - np.array([0.0, 0.0, G]))
            f = f + bias_body + rng.normal(0.0, 0.05, 3)
            e.on_accel(t, float(f[0]), float(f[1]), float(f[2]))
        if k % 2 == 0:
            zm_p = pressure_at(z) + rng.normal(0.0, 20.0)
            e.on_pressure(t, zm_p, 15.0)
            zm = (zm_p - P0) / (RHO * G)
            if z_prev is not None and t > 10.0:
                fd_err.append((zm - z_prev) / (2 * dt) - zd)
            z_prev = zm
        tl = t + 0.5 * dt
        out = e.estimate(tl)
        assert out.valid[2]
        assert out.accel_fused == use_accel
        if tl > 10.0:  # after convergence
            err.append(out.eta_dot[2] - w * math.sin(w * tl))
    return float(np.sqrt(np.mean(np.square(err)))), float(np.sqrt(np.mean(np.square(fd_err))))


def test_vertical_velocity_kf_with_accel_beats_finite_difference() -> None:
    rms, rms_fd = simulate_dive(use_accel=True)
    assert rms_fd > 0.1  # ≈ √2 · 2 mm · 50 Hz = 0.14 m/s
    assert rms < 0.01  # m/s (stated bound: 1 cm/s on a 0.31 m/s peak)
    assert rms < rms_fd / 10.0


def test_vertical_velocity_kf_without_accel_still_beats_finite_difference() -> None:
    rms, rms_fd = simulate_dive(use_accel=False)
    assert rms < 0.03  # m/s
    assert rms < rms_fd / 4.0


def test_accel_sign_convention_at_rest_and_tilted() -> None:
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.0))
    roll, pitch, yaw = 0.3, -0.2, 2.0
    e.on_attitude(0.0, roll, pitch)
    e.on_heading(0.0, yaw)
    f = rzyx(roll, pitch, yaw).T @ np.array([0.0, 0.0, -G])
    e.on_accel(0.0, *map(float, f))
    np.testing.assert_allclose(e.output.accel_ned, 0.0, atol=1e-12)
    np.testing.assert_allclose(e.output.specific_force, f)
    # level, |f| is 0.5 m/s² less than g: the vehicle accelerates downwards (z̈ > 0, NED)
    e2 = StateEstimator(EstimatorConfig(frozen_after_s=0.0))
    e2.on_attitude(0.0, 0.0, 0.0)
    e2.on_accel(0.0, 0.0, 0.0, -G + 0.5)
    assert e2.output.accel_ned[2] == pytest.approx(0.5, abs=1e-12)
    assert np.isnan(e2.output.accel_ned[:2]).all()  # no heading: horizontal unknown


def test_accel_not_fused_without_attitude() -> None:
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.0))
    e.on_pressure(0.0, pressure_at(1.0), 15.0)
    e.on_accel(0.0, 0.0, 0.0, -G)
    out = e.estimate(0.01)
    assert not out.accel_fused
    assert np.isnan(out.accel_ned).all()


# --------------------------------------------------------------------------- rates


def _turning(t: float) -> tuple[float, float, float, np.ndarray]:
    """A vehicle turning at constant Euler rates: (φ, θ, ψ, [p, q, r])."""
    rates = np.array([0.05, -0.02, 0.3])  # φ̇, θ̇, ψ̇, rad/s
    phi, theta, psi = 0.1 + rates[0] * t, 0.2 + rates[1] * t, -1.0 + rates[2] * t
    pqr = np.linalg.solve(tzyx(phi, theta), rates)
    return phi, theta, psi, pqr


def test_board_rates_are_fused_when_fresh_and_the_filter_goes_on_without_them() -> None:
    """The board's rates T(φ, θ)[p, q, r] are a measurement of the angle filters' rate
    states (fused, not copied: docs/tuning.md, estimator); without them the angles alone
    carry the rates."""
    rng = np.random.default_rng(4)
    # a filter that trusts its process model as much as it does with the commanded wrench
    # (without the model its default follows the gyros: kinematic_angle_accel_density)
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.0,
                                       kinematic_angle_accel_density_rad_s2_rtHz=0.005))
    true_rates = np.array([0.05, -0.02, 0.3])
    fused, raw = [], []
    t = 0.0
    for k in range(300):
        t = k * 0.01
        phi, theta, psi = _turning(t)[:3]
        pqr = _turning(t)[3]
        e.on_attitude(t, phi + rng.normal(0, 0.0035), theta + rng.normal(0, 0.0035))
        e.on_heading(t, wrap_to_pi(psi + rng.normal(0, 0.0087)))
        noisy = pqr + rng.normal(0, 0.005, 3)
        e.on_angular_rate(t, *map(float, noisy))
        out = e.estimate(t + 0.005)
        assert out.rates_from_board
        if t > 1.0:
            fused.append(out.eta_dot[3:] - true_rates)
            raw.append(tzyx(phi, theta) @ noisy - true_rates)
    rms_fused = np.sqrt(np.mean(np.square(fused), axis=0))
    rms_raw = np.sqrt(np.mean(np.square(raw), axis=0))
    assert (rms_fused < 0.6 * rms_raw).all(), (rms_fused, rms_raw)  # quieter than the gyro
    # the rate stream stops; the attitude and heading go on
    for k in range(300, 700):
        t = k * 0.01
        phi, theta, psi = _turning(t)[:3]
        e.on_attitude(t, phi + rng.normal(0, 0.0035), theta + rng.normal(0, 0.0035))
        e.on_heading(t, wrap_to_pi(psi + rng.normal(0, 0.0087)))
        out = e.estimate(t)
        if t < 2.99 + 0.1:
            assert out.rates_from_board
    assert not out.rates_from_board
    assert out.status[Source.RATES] is SourceStatus.STALE
    np.testing.assert_allclose(out.eta_dot[3:], true_rates, atol=0.02)
    # rates resume: used again at once
    e.on_angular_rate(t, *map(float, _turning(t)[3]))
    assert e.estimate(t).rates_from_board


def test_commanded_wrench_drives_the_rate_before_the_sensors_see_it() -> None:
    """With the nominal model, a yaw moment changes ψ̇ at once; without the model the filter
    must wait for the heading to move."""
    from controller.config import load_system_config
    from controller.estimation import NominalModel

    vehicle = load_system_config().vehicle
    cfg = EstimatorConfig(frozen_after_s=0.0)
    est = {
        "model": StateEstimator(cfg, NominalModel.from_vehicle(vehicle)),
        "none": StateEstimator(cfg),
    }
    tau = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 20.0])  # N·m of yaw
    for e in est.values():
        for k in range(100):  # at rest, level
            t = 0.01 * k
            e.on_attitude(t, 0.0, 0.0)
            e.on_heading(t, 0.0)
            e.on_command(t, np.zeros(6))
        for k in range(100, 111):  # 0.1 s of commanded moment; the heading has not moved yet
            t = 0.01 * k
            e.on_command(t, tau)
    r_model = est["model"].estimate(1.1).eta_dot[5]
    r_none = est["none"].estimate(1.1).eta_dot[5]
    assert est["none"].commands == 0  # no model: commands are ignored
    # 20 N·m / 57.82 kg·m² through the 50 ms rotor lag: about 0.02 rad/s after 0.1 s
    assert 0.01 < r_model < 0.04
    assert r_none == 0.0


def test_board_rates_not_used_without_attitude() -> None:
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.0))
    e.on_heading(0.0, 0.0)
    e.on_angular_rate(0.0, 0.0, 0.0, 0.4)
    out = e.estimate(0.0)
    assert not out.rates_from_board
    assert out.valid[5] and not out.valid[3]


# --------------------------------------------------------------------------- validity


def test_staleness_invalidates_after_timeout_and_resumes() -> None:
    cfg = EstimatorConfig(frozen_after_s=0.0)
    e = StateEstimator(cfg)
    t = 0.0
    for k in range(66):  # to 1.3 s
        t = k * 0.02
        if t <= 1.0 + 1e-9:  # the pressure stream stops at 1.0 s, the attitude goes on
            e.on_pressure(t, pressure_at(2.0), 15.0)
        e.on_attitude(t, 0.0, 0.0)
    out = e.estimate(1.0 + cfg.pressure_timeout_s - 1e-6)
    assert out.valid[2] and out.status[Source.PRESSURE] is SourceStatus.OK
    out = e.estimate(1.0 + cfg.pressure_timeout_s + 1e-6)
    assert not out.valid[2]
    assert out.status[Source.PRESSURE] is SourceStatus.STALE
    assert out.valid[3]  # attitude is separate
    assert "z: pressure stale" in e.invalid_reason(1.3)
    assert "z" in e.invalid_dofs(1.3)
    # the stream resumes at 3 m: valid again at once, the filter restarts there
    e.on_pressure(2.0, pressure_at(3.0), 15.0)
    out = e.estimate(2.0)
    assert out.valid[2]
    assert out.eta[2] == pytest.approx(3.0, abs=1e-9)
    assert out.eta_dot[2] == 0.0


def test_never_seen_sources() -> None:
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.0))
    out = e.estimate(0.0)
    assert not out.valid.any()
    assert all(s is SourceStatus.NEVER_SEEN for s in out.status)
    assert np.isfinite(out.eta).all() and np.isfinite(out.eta_dot).all()
    assert e.invalid_dofs(0.0) == ("x", "y", "z", "roll", "pitch", "yaw")


def test_out_of_range_and_nan_rejected_and_counted() -> None:
    cfg = EstimatorConfig(frozen_after_s=0.0)
    e = StateEstimator(cfg)
    assert e.on_pressure(0.0, pressure_at(1.0), 15.0)
    z0 = e.estimate(0.0).eta[2]
    bad_pressure = [
        (50e3, 15.0),  # below pressure_min_Pa
        (3e6, 15.0),  # above pressure_max_Pa
        (pressure_at(1.0), 99.0),  # temperature out of range
        (math.nan, 15.0),
        (math.inf, 15.0),
        (pressure_at(5.0), math.nan),
    ]
    for k, (p, temp) in enumerate(bad_pressure):
        assert not e.on_pressure(0.01 * (k + 1), p, temp)
    c = e.output.counters[Source.PRESSURE]
    assert c[Counter.RECEIVED] == 7
    assert c[Counter.ACCEPTED] == 1
    assert c[Counter.OUT_OF_RANGE] == 3
    assert c[Counter.NON_FINITE] == 3
    assert e.estimate(0.1).eta[2] == z0  # nothing entered the filter
    out = e.estimate(0.5)  # only bad samples since 0.0: invalid after the 0.2 s timeout
    assert not out.valid[2]
    assert out.status[Source.PRESSURE] is SourceStatus.OUT_OF_RANGE
    # non-finite timestamp, out-of-order sample
    assert not e.on_pressure(math.nan, pressure_at(1.0), 15.0)
    assert not e.on_pressure(-1.0, pressure_at(1.0), 15.0)
    assert c[Counter.NON_FINITE] == 4
    assert c[Counter.OUT_OF_ORDER] == 1
    # attitude, accel, rates and position limits
    assert not e.on_attitude(0.0, cfg.roll_limit_rad + 0.01, 0.0)
    assert not e.on_attitude(0.0, 0.0, -cfg.pitch_limit_rad - 0.01)
    assert not e.on_attitude(0.0, math.nan, 0.0)
    assert not e.on_accel(0.0, 0.0, 0.0, -100.0)
    assert not e.on_angular_rate(0.0, 0.0, math.inf, 0.0)
    assert not e.on_position(0.0, 2e4, 0.0)
    cs = e.output.counters
    assert cs[Source.ATTITUDE, Counter.OUT_OF_RANGE] == 2
    assert cs[Source.ATTITUDE, Counter.NON_FINITE] == 1
    assert cs[Source.ACCEL, Counter.OUT_OF_RANGE] == 1
    assert cs[Source.RATES, Counter.NON_FINITE] == 1
    assert cs[Source.POSITION, Counter.OUT_OF_RANGE] == 1
    out = e.estimate(0.0)
    assert out.status[Source.ATTITUDE] is SourceStatus.OUT_OF_RANGE
    assert not out.valid[3] and not out.valid[4]


def test_xy_invalid_without_position_source_valid_with_one() -> None:
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.0))
    t = 0.0
    for k in range(100):
        t = 0.01 * k
        e.on_pressure(t, pressure_at(1.0), 15.0)
        e.on_attitude(t, 0.0, 0.0)
        e.on_heading(t, 0.0)
    out = e.estimate(t)
    assert list(out.valid) == [False, False, True, True, True, True]
    assert e.invalid_dofs(t) == ("x", "y")
    assert "position source" in e.invalid_reason(t)
    # a USBL fix at 2 Hz of a vehicle moving north at 0.2 m/s
    for k in range(60):
        t = 1.0 + 0.5 * k
        assert e.on_position(t, 5.0 + 0.2 * (t - 1.0), -3.0)
    out = e.estimate(t + 0.25)
    assert out.valid[0] and out.valid[1]
    assert out.eta[0] == pytest.approx(5.0 + 0.2 * (t + 0.25 - 1.0), abs=0.05)
    assert out.eta_dot[0] == pytest.approx(0.2, abs=0.02)
    assert out.eta_dot[1] == pytest.approx(0.0, abs=0.02)
    assert "x" not in e.invalid_dofs(t + 0.25)
    assert "position" not in e.invalid_reason(t + 0.25)
    assert not e.estimate(t + 1.1).valid[0]  # position timeout 1.0 s


def test_estimate_is_predicted_to_loop_time_and_idempotent() -> None:
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.0))
    for k in range(50):
        t = 0.02 * k
        e.on_attitude(t, 0.1 * t, 0.0)  # 0.1 rad/s roll ramp
    a = e.estimate(0.99).eta.copy()
    b = e.estimate(0.99).eta.copy()
    np.testing.assert_array_equal(a, b)
    assert a[3] == pytest.approx(0.099, abs=1e-3)  # 10 ms past the last sample (0.098)
    assert e.estimate(1.0) is e.output


def test_config_cross_field_rules() -> None:
    with pytest.raises(ConfigValueError, match="pressure_min_Pa"):
        EstimatorConfig(pressure_min_Pa=3e6)
    with pytest.raises(ConfigValueError, match="surface_pressure_Pa"):
        EstimatorConfig(pressure_min_Pa=105000.0)
    assert dataclasses.is_dataclass(EstimatorConfig)


@pytest.mark.parametrize("a", [0.0, 1.0, -1.0, math.pi, -math.pi, 7.0, -7.0, 100.0])
def test_wrap_to_pi(a: float) -> None:
    w = wrap_to_pi(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


# ------------------------------------------------------------------ frozen sensors


def test_a_frozen_stream_goes_frozen_after_n_identical_samples_and_recovers() -> None:
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.095))
    rng = np.random.default_rng(3)
    t = 0.0
    for _ in range(20):  # a live, noisy sensor
        assert e.on_attitude(t, 0.01 * rng.standard_normal(), 0.01 * rng.standard_normal())
        t += 0.01
    for k in range(40):  # stuck: the same value again and again
        accepted = e.on_attitude(t, 0.05, -0.02)
        assert accepted == (k < 10), k  # identical for 0.095 s: frozen from the 11th
        if k == 10:  # invalid at once, not after the staleness timeout
            assert e.status(Source.ATTITUDE, t) is SourceStatus.FROZEN
            assert not e.estimate(t).valid[3]
        t += 0.01
    assert e.output.counters[Source.ATTITUDE, Counter.FROZEN] == 30
    for _ in range(5):  # moving again
        assert e.on_attitude(t, 0.01 * rng.standard_normal(), 0.01 * rng.standard_normal())
        t += 0.01
    assert e.status(Source.ATTITUDE, t) is SourceStatus.OK


def test_freeze_detection_off_with_zero() -> None:
    e = StateEstimator(EstimatorConfig(frozen_after_s=0.0))
    for k in range(200):
        assert e.on_heading(k * 0.02, 0.3)
