"""Config files are parsed once into frozen objects; bad ones are rejected by file and key."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from controller.config import DEFAULT_VEHICLE_CONFIG, ControllerKind, load_system_config
from controller.config.loader import ConfigError

GOOD = DEFAULT_VEHICLE_CONFIG.read_text()


def test_shipped_config_loads_and_is_frozen() -> None:
    c = load_system_config()
    assert c.vehicle.name == "Ariana-I"
    assert len(c.vehicle.thrusters) == 8
    assert c.controller.kind is ControllerKind.RAFSMC
    assert c.vehicle.mass_diag[2] == 159.39
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.vehicle.name = "other"  # type: ignore[misc]


def test_paper_case_files_load() -> None:
    from hil_sim.paper import load_paper_case

    for name in ("rafsmc", "afsmc2", "smc"):
        case = load_paper_case(name)
        assert case.controller.kind.value == name


# (what is wrong, text replacement (old, new), key named, reason fragment)
BAD: list[tuple[str, tuple[str, str], str, str]] = [
    ("negative mass", ("mass_diag = [141.78,", "mass_diag = [-141.78,"), "vehicle.mass_diag[0]",
     "must be > 0"),
    ("force limit min > max", ("force_min_N = -29.4\nforce_max_N = 49.0\nct_forward_N_per_rps2"
                               " = 0.0196\nct_reverse_N_per_rps2 = 0.01176\ntime_constant_s = 0.05"
                               "\n\n[[vehicle.thrusters]]\nname = \"T2",
                               "force_min_N = -29.4\nforce_max_N = -40.0\nct_forward_N_per_rps2"
                               " = 0.0196\nct_reverse_N_per_rps2 = 0.01176\ntime_constant_s = 0.05"
                               "\n\n[[vehicle.thrusters]]\nname = \"T2"),
     "vehicle.thrusters[0].force_max_N", "must be > 0"),
    ("unknown key", ('name = "Ariana-I"', 'name = "Ariana-I"\nmass_kg = 130'), "vehicle.mass_kg",
     "unknown key"),
    ("missing key", ("damping_linear = [5.8, 47.1, 33.5, 0.0, 0.0, 20.73]", ""),
     "vehicle.damping_linear", "missing key"),
    ("wrong type", ('kind = "rafsmc"', "kind = 3"), "controller.kind", "must be one of"),
    ("unknown controller", ('kind = "rafsmc"', 'kind = "lqr"'), "controller.kind",
     "must be one of"),
    ("string for a number", ("eps0 = 1.0e-7", 'eps0 = "small"'), "controller.rafsmc.eps0",
     "expected a number"),
    ("wrong length", ("g_model_error = [0.4, 0.4, 0.4, 0.4, 0.4, 0.4]",
                      "g_model_error = [0.4, 0.4]"),
     "controller.afsmc2.g_model_error", "expected 6 elements"),
    ("not a unit vector", ("direction = [1.0, 0.0, 0.0]", "direction = [2.0, 0.0, 0.0]"),
     "vehicle.thrusters[0].direction", "unit vector"),
    ("g_min above g_max", ("g_max = [0.014106,", "g_max = [1.0e-4,"),
     "controller.rafsmc.g_min[0]", "must be < g_max"),
    ("sigma_min zero", ("sigma_min = [1.0e-2,", "sigma_min = [0.0,"),
     "controller.rafsmc.sigma_min[0]", "must be > 0"),
    ("duplicate node", ("node_id = 2", "node_id = 1"), "vehicle.thrusters", "node_id"),
    ("bad priorities", ('priorities = ["heave_roll_pitch", "yaw", "surge_sway"]',
                        'priorities = ["yaw", "yaw", "surge_sway"]'),
     "allocation.priorities", "exactly once"),
    ("boolean for a number", ("mu0 = 0.005", "mu0 = true"), "controller.rafsmc.mu0",
     "expected a number"),
    ("inf", ("mu0 = 0.005", "mu0 = inf"), "controller.rafsmc.mu0", "finite"),
    ("kind without gains", ('kind = "rafsmc"', 'kind = "pid"'), "controller.pid", "needs a"),
]


@pytest.mark.parametrize(("what", "edit", "key", "why"), BAD, ids=[b[0] for b in BAD])
def test_bad_config_is_rejected_naming_file_and_key(
    tmp_path: Path, what: str, edit: tuple[str, str], key: str, why: str
) -> None:
    old, new = edit
    assert old in GOOD, f"test corpus out of date: {old!r}"
    text = GOOD.replace(old, new, 1)
    if what == "kind without gains":
        text = text.split("[controller.pid]")[0]
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_system_config(p)
    msg = str(info.value)
    assert str(p) in msg
    assert key in msg, msg
    assert why in msg, msg


def test_malformed_toml_names_the_file(tmp_path: Path) -> None:
    p = tmp_path / "broken.toml"
    p.write_text("[vehicle\nname = 1")
    with pytest.raises(ConfigError, match=r"broken\.toml: not valid TOML"):
        load_system_config(p)


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_system_config(tmp_path / "nope.toml")


def test_binary_file_is_a_config_error(tmp_path: Path) -> None:
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_system_config(p)


def test_scalar_where_a_table_belongs() -> None:
    from controller.config import SystemConfig
    from controller.config.loader import parse_config

    with pytest.raises(ConfigError, match=r"x\.toml: vehicle: expected a table, got integer"):
        parse_config(SystemConfig, {"vehicle": 5, "controller": {}}, "x.toml")
