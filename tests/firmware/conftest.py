"""Fixtures for the firmware interface tests.

``virtual_channel`` gives each test its own python-can ``virtual`` channel name and fails the
test if any bus opened on it is still open at teardown (a leaked bus).
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterator

import pytest
from can.interfaces import virtual

_ids = itertools.count()


@pytest.fixture
def virtual_channel(request: pytest.FixtureRequest) -> Iterator[str]:
    name = f"fw-test-{os.getpid()}-{next(_ids)}-{request.node.name}"
    yield name
    with virtual.channels_lock:
        leaked = len(virtual.channels.get(name, []))
    assert leaked == 0, f"{leaked} virtual bus(es) on {name!r} not shut down"
