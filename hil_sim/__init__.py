"""The hardware-in-the-loop simulator of the Ariana-I ROV (docs/hil.md)."""

# before any module here imports numba: firmware_iface's import names numba's cache by the
# sources (firmware_iface.jit_cache)
import firmware_iface  # noqa: F401
