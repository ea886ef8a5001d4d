"""ruff and mypy over the three packages, so the README's test command is the whole CI."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["firmware_iface", "controller", "hil_sim"]


def _run(args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_ruff_is_clean() -> None:
    ruff = shutil.which("ruff")
    assert ruff is not None, "ruff is not installed: pip install -e '.[test]'"
    r = _run([ruff, "check", *PACKAGES, "tests"])
    assert r.returncode == 0, r.stdout + r.stderr


def test_mypy_is_clean() -> None:
    r = _run([sys.executable, "-m", "mypy", *PACKAGES])
    assert r.returncode == 0, r.stdout + r.stderr


def test_import_contract_is_kept() -> None:
    """pyproject's [tool.importlinter] contracts: layers import downwards only."""
    lint = shutil.which("lint-imports")
    assert lint is not None, "import-linter is not installed: pip install -e '.[test]'"
    r = _run([lint, "--no-cache"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 broken" in r.stdout


def test_every_package_is_in_the_distribution() -> None:
    """A sub-package missing from pyproject's list would be missing from the wheel."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])  # fmt: skip
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for pkg in PACKAGES
        for p in (ROOT / pkg).rglob("__init__.py")
    } | {"rov_config"}
    assert listed == found
