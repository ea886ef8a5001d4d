"""The MAVLink rig fixtures (tests/mavlink/conftest.py), reused here."""

from tests.mavlink.conftest import key_file, make_rig, rig, signed_rig

__all__ = ["key_file", "make_rig", "rig", "signed_rig"]
