"""The host's homing procedure (the HIPHAD paper, section 4) as a pure core, the device file it
writes, and the gravity compensation of the quasi-static analysis (eq. (12)-(15)) in the
control loop's core."""

from __future__ import annotations

import math
import tomllib

import pytest

from devices import load_device
from devices.base import DeviceError
from devices.registry import params_path
from host.controller import Controller, gravity_compensation_for
from host.cycle import Sample
from host.procedures.homing import (
    HomingFailedError,
    HomingRun,
    check_homable,
    with_offsets,
    write_device_file,
)
from protocol.errors import ConfigurationError
from tests.devices.test_hiphad import SimJoint

COUNTS_PER_RAD = 8000 / (2 * math.pi)


@pytest.fixture(scope="module")
def hiphad():
    return load_device("hiphad")


def run_core(core: HomingRun, joints, seconds=40.0, dt=0.001):
    now = 0.0
    while now < seconds and not core.finished and core.failure is None:
        torques = core.step([j.measured() for j in joints], now)
        for j, tau in zip(joints, torques, strict=True):
            j.advance(tau, dt)
        now += dt
    return now


def test_homing_finds_the_encoders_unknown_zero_and_holds_the_middle(hiphad):
    # each encoder reads 0 where its joint was at power-on: the offsets to find
    joints = [SimJoint(0.5), SimJoint(-1.0), SimJoint(0.9, gravity_nm=0.3)]
    core = HomingRun(hiphad, hold_s=0.3)
    run_core(core, joints)
    assert core.finished, core.failure
    report = core.report()
    for j, off, err in zip(joints, report.offset_counts, report.final_error_rad, strict=True):
        # the middle is at -power_on in the encoder's coordinates: offset = -power_on counts
        assert off == pytest.approx(-j.power_on * COUNTS_PER_RAD, abs=0.3 * COUNTS_PER_RAD / 57.3)
        assert math.degrees(err) < 0.25  # the state machine's 0.2 deg band, one count more
        assert abs(math.degrees(j.theta)) < 0.3
    assert [round(math.degrees(r)) for r in report.range_rad] == [136, 136, 136]
    assert report.offset_change_counts == report.offset_counts  # the shipped file has none
    phases = [p for _, i, p in report.events if i == 2]
    assert phases == ["seek_upper", "centre", "done"]
    # finished: zero torques from now on, and the rezeroed model reads 0 at the middle
    assert core.step([0.0, 0.0, 0.0], 100.0) == (0.0, 0.0, 0.0)
    zeroed = core.rezeroed_model()
    counts = hiphad.joints_to_counts(report.middle_rad)
    assert zeroed.counts_to_joints(counts) == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)
    d = report.as_dict()
    assert d["range_deg"][0] == pytest.approx(136.0, abs=0.5) and d["cycles"] == report.cycles


def test_an_obstructed_joint_fails_the_homing_with_zero_torques(hiphad):
    joints = [SimJoint(0.0), SimJoint(0.0, upper=math.radians(20.0)), SimJoint(0.0)]
    core = HomingRun(hiphad)
    run_core(core, joints)
    assert core.failure is not None and "joint 1: measured range 88." in core.failure
    assert core.step([0.0, 0.0, 0.0], 50.0) == (0.0, 0.0, 0.0)
    with pytest.raises(HomingFailedError, match="homing failed: joint 1"):
        core.report()


def test_a_device_without_a_homing_procedure_is_refused():
    with pytest.raises(ConfigurationError, match="'spbs' has no homing procedure"):
        check_homable(load_device("spbs"))
    with pytest.raises(ConfigurationError, match="no homing procedure"):
        HomingRun(load_device("pantograph"))


def test_the_written_device_file_has_the_offsets_and_everything_else(tmp_path, hiphad):
    src = params_path("hiphad")
    out = write_device_file(src, (300, -450, 1200), tmp_path / "homed.toml")
    text = out.read_text()
    parsed, original = tomllib.loads(text), tomllib.loads(src.read_text())
    assert [j["offset_counts"] for j in parsed["joints"]] == [300, -450, 1200]
    assert parsed.pop("name") == "hiphad"  # the box still knows it
    for j in parsed["joints"]:
        j.pop("offset_counts")
    assert parsed == original  # nothing else changed, the [plant] joints included
    assert "# Maxon EC 45 flat" in text  # comments kept
    homed = load_device(out)
    assert [e.offset_counts for e in homed.encoders] == [300, -450, 1200]
    # homing again replaces the key instead of adding a second one
    again = with_offsets(text, (1, 2, 3))
    assert [j["offset_counts"] for j in tomllib.loads(again)["joints"]] == [1, 2, 3]
    with pytest.raises(ConfigurationError, match="exists: give --force"):
        write_device_file(src, (0, 0, 0), out)
    with pytest.raises(ConfigurationError, match="3 \\[\\[joints\\]\\] tables, found 2 offsets"):
        with_offsets(text, (1, 2))


def test_gravity_compensation_adds_the_quasi_static_torques_for_hiphad(hiphad):
    assert gravity_compensation_for(hiphad, None) is True  # HIPHAD carries its weight
    ctl = Controller(hiphad, None)
    q = (0.3, -0.4, 0.5)
    counts = (*hiphad.joints_to_counts(q), 0)
    assert ctl.sense(Sample(counts, 0.0))
    ctl.command_force((0.0, 0.0, 0.0))
    assert ctl.torques == pytest.approx(hiphad.gravity_torques(ctl.q), abs=1e-12)
    assert max(abs(t) for t in ctl.torques) > 0.1  # limb 3 carries the platform
    force = (1.0, -2.0, 0.5)
    ctl.command_force(force)
    expected = [
        a + b
        for a, b in zip(
            hiphad.joint_torques(ctl.q, force), hiphad.gravity_torques(ctl.q), strict=True
        )
    ]
    assert ctl.torques == pytest.approx(expected)
    # held while unarmed (the stability guard's first cycles), not after a box fault,
    # never added to joint torques given directly (homing)
    ctl.command_force(force, armed=False)
    assert ctl.force == (0.0, 0.0, 0.0)
    assert ctl.torques == pytest.approx(hiphad.gravity_torques(ctl.q))
    assert ctl.sense(Sample(counts, 0.001, box_faulted=True))
    assert ctl.command_force(force).volts == (0.0, 0.0, 0.0)
    assert ctl.sense(Sample(counts, 0.002))
    ctl.command_torques((0.01, 0.0, 0.0))
    assert ctl.torques == (0.01, 0.0, 0.0)
    off = Controller(hiphad, None, gravity_compensation=False)
    off.sense(Sample((*hiphad.joints_to_counts(q), 0), 0.0))
    off.command_force((0.0, 0.0, 0.0))
    assert off.torques == (0.0, 0.0, 0.0)


def test_gravity_compensation_is_off_for_devices_without_a_gravity_model():
    spbs = load_device("spbs")
    assert gravity_compensation_for(spbs, None) is False
    assert Controller(spbs, None).gravity_compensation is False
    with pytest.raises(DeviceError, match="no gravity model"):
        Controller(spbs, None, gravity_compensation=True)


class FakeHomingDevice:
    """``step(torques=...)`` on simulated joints (1 ms per step); the box latches a fault once,
    at ``fault_at_s``: the outputs are zero until ``clear_fault``."""

    def __init__(self, model, joints, fault_at_s=None):
        self.model, self.joints, self.t = model, joints, 0.0
        self.fault_at_s, self.faulted, self.cleared = fault_at_s, False, 0
        self.last = (0.0, 0.0, 0.0)

    def _state(self):
        from host.results import DeviceState

        q = tuple(j.measured() for j in self.joints)
        return DeviceState(t=self.t, counts=(0, 0, 0, 0), q=q, tip=q, velocity=(0.0,) * 3,
                           force=(0.0,) * 3, torques=self.last, clamped=False, rtt_us=0.0,
                           box_fault=self.faulted, fault=None)  # fmt: skip

    async def read(self):
        return await self.step(torques=(0.0, 0.0, 0.0))

    async def step(self, force=None, *, torques=None):
        if self.fault_at_s is not None and self.t >= self.fault_at_s:
            self.faulted, self.fault_at_s = True, None
        self.last = tuple(torques)
        for j, tau in zip(self.joints, torques, strict=True):
            j.advance(0.0 if self.faulted else tau, 0.001)
        self.t += 0.001
        return self._state()

    async def clear_fault(self):
        self.faulted, self.cleared = False, self.cleared + 1


def test_the_runner_starts_over_after_a_box_fault_and_ends_with_zero_torques(hiphad):
    import asyncio

    from host.procedures.homing import home

    joints = [SimJoint(0.5), SimJoint(-1.0), SimJoint(0.9, gravity_nm=0.3)]
    dev = FakeHomingDevice(hiphad, joints, fault_at_s=2.0)
    events = []
    report = asyncio.run(home(dev, hold_s=0.2, handle_signals=False,
                              on_event=lambda *e: events.append(e)))  # fmt: skip
    assert report.restarts == 1 and dev.cleared == 1
    assert any(j == -1 and "fault" in p for _, j, p in events)
    for j, off in zip(joints, report.offset_counts, strict=True):
        assert off == pytest.approx(-j.power_on * COUNTS_PER_RAD, abs=7)
    assert dev.last == (0.0, 0.0, 0.0)
