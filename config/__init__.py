"""The shipped configuration: the vehicle, the CAN database, the simulator, the scenarios and
the paper's cases. This folder is where they are edited; an installed wheel carries them as
the package data of ``rov_config`` and every reader finds them through
:func:`importlib.resources`, never through a path relative to the source tree."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

__all__ = ["shipped"]


def shipped(*parts: str) -> Path:
    """The path of a shipped file or folder, e.g. ``shipped("scenarios", "default.toml")``.

    The distribution installs as plain files (not a zip), so the resource is a real path.
    """
    return Path(str(files(__name__).joinpath(*parts)))
