"""[plant_error]: the simulated vehicle differs from the controller's model as configured,
and impossible values are rejected naming the file, the key and the reason."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.config import ConfigError, RestoringConfig, load_system_config
from hil_sim.plant_error import PlantErrorConfig, true_plant
from hil_sim.scenario import HIL_CONFIG, SCENARIO_DIR, load_hil_config, load_scenario
from hil_sim.simulator import simulated_vehicle

VEHICLE = load_system_config().vehicle
RESTORING = RestoringConfig(enabled=True, weight_N=1275.3, buoyancy_N=1275.3)


def test_nominal_error_gives_the_nominal_model() -> None:
    tp = true_plant(VEHICLE, RestoringConfig(), PlantErrorConfig())
    np.testing.assert_allclose(tp.params.M, np.diag(VEHICLE.mass_diag), atol=1e-12)
    np.testing.assert_array_equal(tp.params.D_lin, VEHICLE.damping_linear)
    np.testing.assert_array_equal(tp.params.D_quad, VEHICLE.damping_quadratic)
    assert tp.thrusters == VEHICLE.thrusters


def test_scales_couplings_offsets_and_thrusters_are_applied() -> None:
    from controller.config.loader import parse_config

    pe = parse_config(PlantErrorConfig, {
        "rigid_body_scale": [1.4] * 6, "added_mass_scale": [0.5] * 6,
        "damping_linear_scale": [2.0] * 6, "damping_quadratic_scale": [0.5] * 6,
        "added_mass_couplings": [{"dofs": ["sway", "yaw"], "ratio": 0.2}],
        "cg_offset_m": [0.0, 0.0, 0.01], "net_buoyancy_N": -15.0,
        "thrust_coefficient_scale": [1.1] + [1.0] * 7,
        "weak_thrusters": [{"node": 6, "force_scale": 0.5}],
        "rotor_time_constant_s": 0.1,
    }, "x.toml", "plant_error")  # fmt: skip
    tp = true_plant(VEHICLE, RESTORING, pe)
    m_rb = np.array([130.0] * 3 + [15.4, 22.9, 29.1])
    m_a = np.array(VEHICLE.mass_diag) - m_rb
    np.testing.assert_allclose(np.diag(tp.params.M), 1.4 * m_rb + 0.5 * m_a)
    assert tp.M_A[1, 5] == pytest.approx(0.2 * np.sqrt(0.5 * m_a[1] * 0.5 * m_a[5]))
    # CG 1 cm down: the rigid body couples surge-pitch and sway-roll (Fossen eq. 3.44)
    assert tp.M_RB[0, 4] == pytest.approx(1.4 * 130.0 * 0.01)
    assert tp.M_RB[1, 3] == pytest.approx(-1.4 * 130.0 * 0.01)
    np.testing.assert_allclose(tp.params.D_lin, 2.0 * np.array(VEHICLE.damping_linear))
    assert pytest.approx(1275.3 - 15.0) == tp.params.B_N
    assert tp.params.r_g_m[2] == pytest.approx(0.01)
    assert tp.thrusters[0].ct_forward_N_per_rps2 == pytest.approx(1.1 * 0.0196)
    t6 = next(t for t in tp.thrusters if t.node_id == 6)
    assert (t6.force_min_N, t6.force_max_N) == (pytest.approx(-14.7), pytest.approx(24.5))
    assert all(t.time_constant_s == 0.1 for t in tp.thrusters)


BAD = [
    ("negative mass", "rigid_body_mass_kg = -5.0", "plant_error.rigid_body_mass_kg", "> 0"),
    ("zero scale", "added_mass_scale = [1.0, 1.0, 0.0, 1.0, 1.0, 1.0]",
     "plant_error.added_mass_scale[2]", "> 0"),
    ("negative scale", "damping_linear_scale = [1.0, -1.0, 1.0, 1.0, 1.0, 1.0]",
     "plant_error.damping_linear_scale[1]", "> 0"),
    ("NaN", "damping_quadratic_scale = [1.0, 1.0, 1.0, nan, 1.0, 1.0]",
     "plant_error.damping_quadratic_scale[3]", "finite"),
    ("NaN buoyancy", "net_buoyancy_N = nan", "plant_error.net_buoyancy_N", "finite"),
    ("rigid body heavier than M", "rigid_body_mass_kg = 150.0",
     "plant_error.rigid_body_mass_kg", "added mass would be negative"),
    ("coupling ratio", 'added_mass_couplings = [{ dofs = ["sway", "yaw"], ratio = 1.5 }]',
     "plant_error.added_mass_couplings[0].ratio", "< 1"),
    ("self coupling", 'added_mass_couplings = [{ dofs = ["yaw", "yaw"], ratio = 0.1 }]',
     "plant_error.added_mass_couplings[0].dofs", "two different"),
    ("not positive definite", 'added_mass_couplings = [{ dofs = ["surge", "sway"], ratio = 0.9 },'
     ' { dofs = ["sway", "heave"], ratio = 0.9 }, { dofs = ["surge", "heave"], ratio = -0.9 }]',
     "plant_error.added_mass_couplings", "positive definite"),
    ("thruster count", "thrust_coefficient_scale = [1.0, 1.0]",
     "plant_error.thrust_coefficient_scale", "expected 8 values"),
    ("unknown weak node", "weak_thrusters = [{ node = 9, force_scale = 0.5 }]",
     "plant_error.weak_thrusters[0].node", "<= 8"),
    ("weak scale zero", "weak_thrusters = [{ node = 3, force_scale = 0.0 }]",
     "plant_error.weak_thrusters[0].force_scale", "> 0"),
    ("offset too large", "cg_offset_m = [0.0, 0.0, 2.0]", "plant_error.cg_offset_m[2]", "<="),
    ("unknown key", "added_mass_scal = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]",
     "plant_error.added_mass_scal", "unknown key"),
]


@pytest.mark.parametrize(("what", "line", "key", "why"), BAD, ids=[b[0] for b in BAD])
def test_bad_plant_error_in_hil_config_names_file_key_and_reason(
    tmp_path: Path, what: str, line: str, key: str, why: str
) -> None:
    p = tmp_path / "hil.toml"
    p.write_text("[restoring]\nenabled = true\nweight_N = 1275.3\nbuoyancy_N = 1275.3\n"
                 f"[plant_error]\n{line}\n")  # fmt: skip
    with pytest.raises(ConfigError) as info:
        load_hil_config(p)
    msg = str(info.value)
    assert str(p) in msg and key in msg and why in msg, msg


def test_buoyancy_without_restoring_is_rejected(tmp_path: Path) -> None:
    p = tmp_path / "hil.toml"
    p.write_text("[plant_error]\nnet_buoyancy_N = -15.0\n")
    with pytest.raises(ConfigError, match=r"hil\.toml: plant_error\.net_buoyancy_N: .*restoring"):
        load_hil_config(p)


def test_shipped_hil_config_has_a_model_error() -> None:
    assert load_hil_config(HIL_CONFIG).plant_error != PlantErrorConfig()


HEAVY = """
[plant_error]
rigid_body_scale = [1.4, 1.4, 1.4, 1.4, 1.4, 1.4]
added_mass_scale = [1.4, 1.4, 1.4, 1.4, 1.4, 1.4]
damping_quadratic_scale = [1.4, 1.4, 1.4, 1.4, 1.4, 1.4]
"""


def _scenario_with(tmp_path: Path, table: str) -> Path:
    p = tmp_path / "heavy.toml"
    p.write_text((SCENARIO_DIR / "default.toml").read_text() + table)
    return p


def test_bad_plant_error_in_a_scenario_names_the_scenario_file(tmp_path: Path) -> None:
    bad = HEAVY.replace("rigid_body_scale = [1.4,", "rigid_body_scale = [0.0,")
    p = _scenario_with(tmp_path, bad)
    with pytest.raises(ConfigError) as info:
        load_scenario(p)
    msg = str(info.value)
    assert str(p) in msg and "plant_error.rigid_body_scale[0]" in msg and "> 0" in msg


def test_a_scenario_plant_error_replaces_the_hil_one(tmp_path: Path) -> None:
    hil = load_hil_config()
    system = load_system_config()
    default = simulated_vehicle(system, hil, load_scenario("default"))
    heavy = simulated_vehicle(system, hil, load_scenario(_scenario_with(tmp_path, HEAVY)))
    nominal = np.array(VEHICLE.mass_diag)
    # hil.toml's own error: not the nominal model, and not the heavy one
    assert not np.allclose(np.diag(default.params.M), nominal)
    assert np.diag(heavy.params.M) == pytest.approx(1.4 * nominal, rel=1e-9)
    assert heavy.params.D_quad == pytest.approx(1.4 * np.array(VEHICLE.damping_quadratic))
    assert heavy.params.D_lin == pytest.approx(np.array(VEHICLE.damping_linear))
