"""The test suite. Importing it first names numba's cache by the sources
(firmware_iface.jit_cache), before a test module that imports numba itself."""

from firmware_iface import jit_cache as _jit_cache

_jit_cache.configure()
