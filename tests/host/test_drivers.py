"""The driver registry and protocol, and the device's rule for an idle box's watchdog: pure,
no sockets."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

import host
from host import drivers
from host.busypoll import BusyPollLink
from host.device import HapticDevice
from host.transport import DataLink
from protocol.codes import FaultCode


def test_both_shipped_drivers_satisfy_the_protocol():
    for cls in (DataLink, BusyPollLink):
        assert isinstance(cls("udp", "127.0.0.1", 5005), host.Driver)
    assert drivers.DRIVERS == ("asyncio", "busy-poll")


class _EntryPoint:
    def __init__(self, name, target, value="pkg.mod:Driver"):
        self.name, self._target, self.value = name, target, value

    def load(self):
        if isinstance(self._target, Exception):
            raise self._target
        return self._target


def test_an_installed_package_adds_a_driver_by_entry_point(monkeypatch):
    class Plugged(DataLink):
        pass

    points = [_EntryPoint("plugged", Plugged), _EntryPoint("broken", ImportError("no module"))]
    monkeypatch.setattr(drivers.metadata, "entry_points", lambda group: points)
    monkeypatch.setattr(drivers, "_DRIVERS", dict(drivers._DRIVERS))
    assert {"plugged", "broken"} <= set(host.available_drivers())
    assert isinstance(drivers.make_driver("plugged", "udp", "127.0.0.1", 5005), Plugged)
    with pytest.raises(host.ConfigurationError, match=r"'broken'.*cannot be loaded"):
        drivers.make_driver("broken", "udp", "127.0.0.1", 5005)
    with pytest.raises(host.ConfigurationError, match="unknown driver 'warp'"):
        drivers.make_driver("warp", "udp", "127.0.0.1", 5005)


def test_registering_a_taken_name_needs_replace(monkeypatch):
    monkeypatch.setattr(drivers, "_DRIVERS", dict(drivers._DRIVERS))
    with pytest.raises(host.ConfigurationError, match="already registered"):
        host.register_driver("asyncio", BusyPollLink)
    host.register_driver("asyncio", BusyPollLink, replace=True)
    assert drivers.driver_factory("asyncio") is BusyPollLink


@dataclass
class _Fault:
    code: int
    at_s: float


@dataclass
class _Status:
    fault: _Fault | None
    uptime_s: float


def test_a_watchdog_after_the_last_command_is_the_box_idling(monkeypatch):
    dev = HapticDevice("127.0.0.1:5005")
    now = 1000.0
    monkeypatch.setattr("host.device.time.perf_counter", lambda: now)
    dev._last_command_s = now - 0.050  # our last command left 50 ms ago
    # tripped 30 ms ago (20 ms after our last command): idle
    assert dev._idle_watchdog(_Status(_Fault(FaultCode.WATCHDOG, 9.970), uptime_s=10.0))
    # tripped 80 ms ago, before our last command: it happened while we were commanding
    assert not dev._idle_watchdog(_Status(_Fault(FaultCode.WATCHDOG, 9.920), uptime_s=10.0))
    # another fault is never the box idling
    assert not dev._idle_watchdog(_Status(_Fault(FaultCode.INVALID_COMMAND, 9.99), 10.0))
    assert not dev._idle_watchdog(_Status(None, 10.0))
    dev._last_command_s = None  # we never commanded this box: nothing of it is ours
    assert not dev._idle_watchdog(_Status(_Fault(FaultCode.WATCHDOG, 9.99), 10.0))
