"""Bad input never reaches a user as a traceback (docs/reliability.md §3): every file of
tests/data/bad_configs/ (each says what is wrong and the key expected in the message) is
rejected by ``load_system_config`` and by ``rov-controller check-config`` (exit 2, one line
naming the file and the key); bad command-line values of rov-controller and rov-hil too."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from controller.config import load_system_config
from controller.config.loader import ConfigError

BAD = sorted((Path(__file__).parents[1] / "data" / "bad_configs").glob("*.toml"))


def expected_key(p: Path) -> str:
    m = re.search(r"^# expect-key: *(\S*)", p.read_text(), re.M)
    assert m, f"{p} has no '# expect-key:' comment"
    return m.group(1)


def test_corpus_is_there() -> None:
    assert len(BAD) >= 10


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_config_is_rejected_by_load_system_config(path: Path) -> None:
    with pytest.raises(ConfigError) as ei:
        load_system_config(path)
    assert str(path) in str(ei.value)
    assert expected_key(path) in str(ei.value)


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", "import sys; from " + args[0] +
                           " import main; sys.exit(main(sys.argv[1:]))", *args[1:]],
                          capture_output=True, text=True, timeout=60)  # fmt: skip


def test_check_config_rejects_every_bad_file_in_one_process() -> None:
    from controller.cli import main

    for path in BAD:
        with pytest.raises(SystemExit) as ei:
            raise SystemExit(main(["check-config", "--config", str(path)]))
        assert ei.value.code == 2, path


@pytest.mark.parametrize("path", BAD[:3], ids=[p.stem for p in BAD[:3]])
def test_check_config_command_line_message(path: Path) -> None:
    r = run("controller.cli", "check-config", "--config", str(path))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr + r.stdout
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and str(path) in lines[0] and expected_key(path) in lines[0]


@pytest.mark.parametrize(
    ("module", "args", "code"),
    [
        ("controller.cli", ["run", "--rate", "abc"], 2),
        ("controller.cli", ["run", "--rate", "-5"], 2),
        ("controller.cli", ["run", "--rate", "1e9"], 2),
        ("controller.cli", ["run", "--can", "nonsense"], 2),
        ("controller.cli", ["run", "--can", "nosuchiface:x", "--serial", "/dev/null"], 1),
        ("controller.cli", ["run", "--serial", "/dev/does-not-exist", "--can", "virtual:x"], 1),
        ("controller.cli", ["check-config", "--config", "/nonexistent.toml"], 2),
        ("hil_sim.cli", ["demo", "no-such-scenario", "--lockstep"], 2),
        ("hil_sim.cli", ["demo", "--duration", "abc"], 2),
    ],
)
def test_bad_command_line_values_exit_cleanly(module: str, args: list[str], code: int) -> None:
    r = run(module, *args)
    assert "Traceback" not in r.stderr + r.stdout, r.stderr
    assert r.returncode == code, (r.returncode, r.stderr)
    assert r.stderr.strip(), "no message for the user"


def test_a_rate_that_contradicts_the_stall_timeout_is_refused_naming_both_keys() -> None:
    """issue #12: ``--rate 10`` with the default 0.1 s stall timeout gave false loop_stall
    events (disarmed frames among armed ones); now it is a configuration error."""
    r = run("controller.cli", "check-config", "--rate", "10")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "service.stall_timeout_s" in r.stderr and "service.rate_hz = 10 Hz" in r.stderr
