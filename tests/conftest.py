"""Fixtures shared by test modules of several folders."""

from __future__ import annotations

import pytest

from devices.registry import load_device
from devices.twin_pantograph import TwinPantograph


@pytest.fixture(scope="module")
def twin() -> TwinPantograph:
    """The shipped twin pantograph model."""
    device = load_device("twin_pantograph")
    assert isinstance(device, TwinPantograph)
    return device
