"""The onboard control service of the Ariana-I ROV.

The data path, board → estimator → controller → allocation → drivers, is the package
layout: ``estimation`` (board samples to η, η̇), ``guidance`` (references, missions),
``control`` (RAFSMC and its baselines), ``allocation`` (wrench to thruster speeds),
``supervision`` (modes, failsafes, the drivers' reports), ``service`` (the fixed-rate
loop), ``gcs`` (MAVLink), ``config`` (the schema of every file). docs/architecture.md has
the layers and what may import what.
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _dist_version

# before any module here imports numba: firmware_iface's import names numba's cache by the
# sources (firmware_iface.jit_cache: a kernel's cache must follow the other files whose
# kernels and constants it compiled in)
import firmware_iface  # noqa: F401

__all__ = ["version"]


def version() -> str:
    """The installed distribution's version (``ariana-rov``), or ``0+unknown``."""
    try:
        return _dist_version("ariana-rov")
    except PackageNotFoundError:
        return "0+unknown"
