"""The pure control-loop core: counts -> joints -> tip -> scene -> torques -> volts."""

from __future__ import annotations

import math

import pytest

from devices.base import DeviceError
from host.controller import Controller, limit_torques
from host.cycle import Sample
from host.telemetry import RECORD_COLUMNS
from host.testing.fakes import ACT, CartesianDevice, WallScene
from protocol.counts import wrap_int16

COUNTS_PER_RAD = 1000 / (2 * math.pi)


def counts_for(x: float) -> int:
    return round(x * COUNTS_PER_RAD)


def test_free_space_commands_zero():
    ctl = Controller(CartesianDevice(), WallScene())
    assert ctl.cycle(Sample((0, 0, 0, 0), 0.0)).volts == (0.0, 0.0, 0.0)  # one per joint


def test_wall_force_maps_to_volts_through_one_boundary():
    dev, scene = CartesianDevice(), WallScene(x0=0.01, k=1.0)
    ctl = Controller(dev, scene, torque_limits=(10.0,) * 3)
    c = counts_for(0.5)
    volts = ctl.cycle(Sample((c, 0, 0, 0), 0.0)).volts
    x = c / COUNTS_PER_RAD
    force = -1.0 * (x - 0.01)
    assert ctl.force[0] == pytest.approx(force)
    expected = force / (ACT.torque_constant_nm_per_a * ACT.amplifier_gain_a_per_v)
    assert volts[0] == pytest.approx(expected)
    assert volts[1:] == (0.0, 0.0)  # the link core pads the wire's fourth channel


def test_transmission_divides_the_motor_torque():
    ctl1 = Controller(CartesianDevice(1.0), WallScene(k=1.0), torque_limits=(10.0,) * 3)
    ctl10 = Controller(CartesianDevice(10.0), WallScene(k=1.0), torque_limits=(10.0,) * 3)
    c = counts_for(0.3)
    v1 = ctl1.cycle(Sample((c, 0, 0, 0), 0.0)).volts[0]
    v10 = ctl10.cycle(Sample((c * 10, 0, 0, 0), 0.0)).volts[0]  # 10x the motor turns
    assert v10 == pytest.approx(v1 / 10, rel=1e-3)


def test_torque_limit_keeps_direction_and_never_exceeds():
    tau, scale = limit_torques((3.0, -1.5, 0.3), (1.0, 1.0, 1.0))
    assert scale == pytest.approx(1 / 3)
    assert tau == pytest.approx((1.0, -0.5, 0.1))
    tau, scale = limit_torques((0.2, 0.1, 0.0), (1.0, 1.0, 1.0))
    assert scale == 1.0 and tau == (0.2, 0.1, 0.0)
    ctl = Controller(CartesianDevice(), WallScene(k=1e6))
    ctl.cycle(Sample((counts_for(0.5), 0, 0, 0), 0.0))
    assert ctl.clamped
    assert max(abs(t) for t in ctl.torques) == pytest.approx(ACT.torque_limit_nm)


def test_non_finite_scene_output_commands_zero_with_a_reason():
    scene = WallScene()
    ctl = Controller(CartesianDevice(), scene)
    scene.nan = True
    cmd = ctl.cycle(Sample((counts_for(0.5), 0, 0, 0), 0.0))
    assert cmd.volts == (0.0, 0.0, 0.0) and "non-finite" in cmd.fault
    assert "non-finite" in ctl.last_fault


def test_no_forward_solution_commands_zero():
    dev = CartesianDevice()
    dev.fail_above = 0.2
    ctl = Controller(dev, WallScene())
    cmd = ctl.cycle(Sample((counts_for(0.5), 0, 0, 0), 0.0))
    assert cmd.volts == (0.0, 0.0, 0.0) and "forward kinematics" in cmd.fault
    assert "forward kinematics" in ctl.last_fault
    assert ctl.faulted_cycles == 1


def test_counts_are_unwrapped_across_the_16_bit_boundary():
    ctl = Controller(CartesianDevice(), WallScene(x0=100.0))
    total = 32760
    ctl.cycle(Sample((wrap_int16(total), 0, 0, 0), 0.0))
    for step in range(10):
        total += 5
        ctl.cycle(Sample((wrap_int16(total), 0, 0, 0), 0.001 * (step + 1)))
    assert ctl.q[0] == pytest.approx(total / COUNTS_PER_RAD)


def test_velocity_estimate_follows_constant_motion():
    ctl = Controller(CartesianDevice(), WallScene(x0=100.0), velocity_cutoff_hz=50.0)
    for k in range(400):
        t = k * 1e-3
        ctl.cycle(Sample((round(0.1 * t * 1e6), 0, 0, 0), t))  # 0.1*t*1e6 counts
    assert ctl.velocity[0] == pytest.approx(0.1e6 / COUNTS_PER_RAD, rel=0.02)


def test_records_one_row_per_cycle_in_the_documented_columns():
    rows = []
    ctl = Controller(CartesianDevice(), WallScene(), record=True)
    rows.append(ctl.cycle(Sample((1, 2, 3, 4), 0.5, 80.0)).row)
    assert len(rows) == 1 and len(rows[0]) == len(RECORD_COLUMNS)
    row = dict(zip(RECORD_COLUMNS, rows[0], strict=True))
    assert row["t"] == 0.5 and row["count3"] == 4 and row["rtt_us"] == 80.0
    assert math.isnan(row["q3"])  # a 3-joint device


def test_scene_dimension_must_match_the_device():
    scene = WallScene()
    scene.dim = 2
    with pytest.raises(DeviceError, match="2-D"):
        Controller(CartesianDevice(), scene)
