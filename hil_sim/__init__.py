"""The hardware-in-the-loop simulator of the Ariana-I ROV (docs/hil.md)."""

# before any module here imports numba (firmware_iface.jit_cache)
from firmware_iface import jit_cache as _jit_cache

_jit_cache.configure()
