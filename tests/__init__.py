"""The test suite. Importing it first names numba's cache by the sources
(firmware_iface.jit_cache), before a test module that imports numba itself."""

import firmware_iface  # noqa: F401
