"""The pure mappings: modes, pilot axes, PWM, STATUSTEXT chunks, config and key file."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.config.gcs import (
    MavlinkConfig,
    SigningKeyError,
    load_signing_key,
    passphrase_to_key,
)
from controller.config.loader import ConfigError, parse_config
from controller.gcs.codec import (
    ARDUSUB_MODE,
    ARDUSUB_MODE_NAMES,
    ARDUSUB_REFUSED,
    heartbeat_fields,
    manual_control_to_pilot,
    mode_from_custom,
    speeds_to_pwm,
    statustext_chunks,
)
from controller.gcs.snapshot import Snapshot
from controller.service.pipeline import CycleStatus
from controller.supervision.modes import VehicleMode
from tests.mavlink.gcs import M


def test_mode_mapping_is_ardusub() -> None:
    assert ARDUSUB_MODE == {VehicleMode.MANUAL: 19, VehicleMode.DEPTH_HOLD: 2,
                            VehicleMode.TRACK: 4, VehicleMode.STABILIZE: 0,
                            VehicleMode.POSHOLD: 16, VehicleMode.SURFACE: 9}  # fmt: skip
    assert mode_from_custom(2) is VehicleMode.DEPTH_HOLD
    assert mode_from_custom(0) is VehicleMode.STABILIZE
    assert mode_from_custom(1) is None and mode_from_custom(21) is None  # ACRO, SURFTRAK
    # every ArduSub mode QGC offers is ours or refused with a reason
    assert set(ARDUSUB_MODE_NAMES) == set(ARDUSUB_MODE.values()) | set(ARDUSUB_REFUSED)


def test_manual_control_axes() -> None:
    assert manual_control_to_pilot(0, 0, 500, 0) == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert manual_control_to_pilot(1000, -1000, 1000, 500) == (1.0, -1.0, -1.0, 0.0, 0.0, 0.5)
    assert manual_control_to_pilot(0, 0, 0, 0)[2] == 1.0  # z = 0: full down (+z NED)
    assert manual_control_to_pilot(2000, 0, 500, -3000)[::5] == (1.0, -1.0)  # clipped
    assert manual_control_to_pilot(32767, 32767, 32767, 32767) == (0.0,) * 6  # invalid axes
    # extensions: s = pitch (bit 0), t = roll (bit 1)
    assert manual_control_to_pilot(0, 0, 500, 0, s=500, t=-250, extensions=3)[3:5] == (
        -0.25, 0.5)  # fmt: skip
    assert manual_control_to_pilot(0, 0, 500, 0, s=500, t=-250, extensions=0)[3:5] == (0, 0)


@given(st.integers(-32768, 32767), st.integers(-32768, 32767), st.integers(-32768, 32767),
       st.integers(-32768, 32767))  # fmt: skip
def test_any_manual_control_gives_inputs_the_service_accepts(
    x: int, y: int, z: int, r: int
) -> None:
    v = manual_control_to_pilot(x, y, z, r)
    assert len(v) == 6 and all(-1.0 <= a <= 1.0 for a in v)


def test_pwm_mapping() -> None:
    hi, lo = (50.0, 50.0, 50.0), (-40.0, -40.0, -40.0)
    assert speeds_to_pwm([0.0, 50.0, -40.0], hi, lo) == [1500, 1900, 1100]
    assert speeds_to_pwm([25.0, -20.0, 99.0], hi, lo) == [1700, 1300, 1900]
    assert speeds_to_pwm([float("nan"), -99.0, 0.0], hi, lo) == [1500, 1100, 1500]


def test_statustext_chunks() -> None:
    assert statustext_chunks("short", 7) == [(b"short", 0, 0)]
    long = "x" * 120
    chunks = statustext_chunks(long, 7)
    assert [(len(t), i, s) for t, i, s in chunks] == [(50, 7, 0), (50, 7, 1), (20, 7, 2)]
    exact = statustext_chunks("y" * 100, 3)
    assert [len(t) for t, _, _ in exact] == [50, 50, 0]  # an empty chunk ends the text
    huge = statustext_chunks("z" * 1000, 1)
    assert len(huge) == 4 and huge[-1][0].endswith(b"...")
    assert statustext_chunks("depth 2 m → 3 m, 12 °C", 1)[0][0] == b"depth 2 m -> 3 m, 12 degC"


def test_heartbeat_fields() -> None:
    snap = Snapshot(8)
    assert heartbeat_fields(None, False, VehicleMode.MANUAL) == (
        M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED, 19,
        M.MAV_STATE_BOOT)  # fmt: skip
    snap.set_header(0.0, 1.0, VehicleMode.TRACK, True, CycleStatus.OK)  # filled, armed
    base, custom, state = heartbeat_fields(snap, True, VehicleMode.MANUAL)
    assert custom == 4 and base & M.MAV_MODE_FLAG_SAFETY_ARMED and state == M.MAV_STATE_ACTIVE
    assert heartbeat_fields(snap, False, VehicleMode.MANUAL)[2] == M.MAV_STATE_EMERGENCY


# ------------------------------------------------------------------------------ config


def test_config_defaults_and_enum() -> None:
    cfg = parse_config(MavlinkConfig, {"gcs_timeout_s": 3.0}, "x.toml", "mavlink")
    assert cfg.gcs_timeout_s == 3.0
    assert cfg.address == "udpout:127.0.0.1:14550" and cfg.gcs_system_id == 255
    assert (cfg.source_system, cfg.source_component) == (1, 1)
    assert not cfg.signing and cfg.accepts_commands


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ({"signing_key_file": "/nonexistent/mavlink.key"}, "mavlink.signing_key_file"),
        ({"attitude_hz": 500.0}, "mavlink.attitude_hz"),
        ({"gcs_loss_action": "surface"}, "mavlink.gcs_loss_action"),  # now [failsafe.actions]
        ({"named_value_dofs": ["z", "heave"]}, "mavlink.named_value_dofs[1]"),
        ({"gcs_system_id": 1}, "mavlink.gcs_system_id"),
        ({"rate": 1.0}, "mavlink.rate"),
        ({"address": "nonsense"}, "mavlink.address"),
        ({"address": "udpout:127.0.0.1:99999"}, "mavlink.address"),
        ({"buttons": [0] * 15 + [200]}, "mavlink.buttons[15]"),
        ({"buttons": [0] * 15}, "mavlink.buttons"),
        ({"pilot_gain_min": 0.8, "pilot_gain_max": 0.5}, "mavlink.pilot_gain_min"),
        ({"peer_rate_per_s": 0.0}, "mavlink.peer_rate_per_s"),
        ({"process_nice": 30}, "mavlink.process_nice"),
    ],
)
def test_bad_config_names_the_key(table: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError) as exc:
        parse_config(MavlinkConfig, table, "ariana-i.toml", "mavlink")
    assert exc.value.key == key
    assert str(exc.value).startswith(f"ariana-i.toml: {key}: ")


def test_a_missing_key_file_says_so(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"cannot read .*missing\.key: No such file"):
        parse_config(MavlinkConfig, {"signing_key_file": str(tmp_path / "missing.key")},
                     "ariana-i.toml", "mavlink")  # fmt: skip


@pytest.mark.parametrize(
    ("content", "why"),
    [(b"", "empty"), (b"two words\n", "without spaces"), (b"a\nb\n", "without spaces"),
     ("pässword".encode(), "ASCII")],
)  # fmt: skip
def test_bad_key_files_are_refused(tmp_path: Path, content: bytes, why: str) -> None:
    p = tmp_path / "k"
    p.write_bytes(content)
    with pytest.raises(SigningKeyError, match=why):
        load_signing_key(p)


def test_the_key_is_mavproxys(tmp_path: Path) -> None:
    """SHA-256 of the passphrase, byte for byte what MAVProxy's ``signing setup`` derives."""
    from MAVProxy.modules.mavproxy_signing import SigningModule

    p = tmp_path / "k"
    p.write_text("  s3cret-Passphrase\n")
    key = load_signing_key(p)
    assert key == hashlib.sha256(b"s3cret-Passphrase").digest()
    assert key == SigningModule.passphrase_to_key(None, "s3cret-Passphrase")
    assert passphrase_to_key("x") == hashlib.sha256(b"x").digest()
