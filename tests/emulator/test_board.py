"""The assembled box (``das_emulator.board.Board``): volts -> DAC -> amplifier -> motor ->
plant -> decoders, and the ADC. Pure, manual clock."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from das_emulator.board import Board, BoardConfig
from das_emulator.hardware.adc import AdcConfig
from das_emulator.hardware.amplifier import AMC_25A8
from devices.base import CountUnwrapper
from devices.registry import load_device
from protocol.errors import ConfigurationError
from tests.emulator.test_plant import FakeArm

LSB_V = 5.0 / 4096
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([1e308, -1e308])


def spbs_board(operator: str = "idle") -> Board:
    return Board("spbs", operator, start_s=0.0)


def test_volts_go_through_the_dac_quantisation_into_the_amplifier():
    board = spbs_board()
    board.apply_volts((1.0, -0.5, 0.0, 0.3), 0.001)
    gain = board.device.actuators[0].amplifier_gain_a_per_v  # 2.5 A/V
    codes = (2048 + 819, 2048 - 410, 2048, 2048 + 246)
    assert board.dac_codes == codes
    applied = tuple((c - 2048) * LSB_V for c in codes)
    assert board.applied_volts == applied
    assert board.commanded_current_a == pytest.approx(tuple(gain * v for v in applied))
    assert board.output_current_a == board.commanded_current_a
    assert not board.clamped
    assert board.motor_torque_nm[0] == pytest.approx(0.0194 * gain * applied[0])


def test_commands_beyond_the_limit_are_clamped_and_flagged():
    board = spbs_board()
    board.apply_volts((2.4, -2.4, 0.1, 0.0), 0.001)
    limit = board.device.actuators[0].current_limit_a
    assert board.current_limit_a == (limit,) * 4
    assert board.output_current_a[:2] == (limit, -limit)
    assert board.clamped is True
    assert board.clamped_channels == (True, True, False, False)
    assert board.folding_back is False


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(ANY_FLOAT, ANY_FLOAT, ANY_FLOAT, ANY_FLOAT), min_size=1, max_size=6))
def test_no_output_current_above_its_limit_whatever_arrives(commands):
    board = spbs_board()
    for k, volts in enumerate(commands, start=1):
        board.apply_volts(volts, k * 1e-3)
        for out, limit in zip(board.output_current_a, board.current_limit_a, strict=True):
            assert math.isfinite(out)
            assert abs(out) <= limit
        assert all(math.isfinite(x) for x in board.joint_positions)


def test_zero_outputs_gives_exactly_zero_current():
    board = spbs_board()
    board.apply_volts((1.0, 1.0, 1.0, 1.0), 0.001)
    board.zero_outputs(0.002)
    assert board.output_current_a == (0.0,) * 4
    assert board.dac_codes == (2048,) * 4
    board.apply_volts((0.0, 0.0, 0.0, 0.0), 0.003)
    assert board.output_current_a == (0.0,) * 4


def test_a_positive_current_turns_its_joint_positive():
    board = spbs_board()
    board.apply_volts((0.5, 0.0, 0.0, 0.0), 0.0)
    board.advance(0.02)  # before the joint reaches its stop and bounces
    assert board.joint_velocities[0] > 0.0
    assert board.joint_positions[0] > 0.0


def test_unused_channels_report_current_but_drive_nothing():
    board = Board("pantograph", "idle", start_s=0.0)
    q0 = board.joint_positions
    board.apply_volts((0.0, 0.0, 1.0, -1.0), 0.0)
    board.advance(0.5)
    gain = board.device.actuators[0].amplifier_gain_a_per_v
    assert board.output_current_a[2:] == pytest.approx((gain * 819 * LSB_V, -gain * 819 * LSB_V))
    assert board.joint_positions == pytest.approx(q0, abs=1e-12)  # the solver's rounding
    assert board.read_counts()[2:] == (0, 0)


def test_counts_read_back_through_the_host_device_model():
    board = spbs_board("wall-push")
    board.apply_volts((0.0, 0.0, 0.0, 0.0), 0.0)  # the loop starts: so does the operator
    device = load_device("spbs")
    unwrap = CountUnwrapper(channels=4)
    for k in range(1, 1501):
        board.advance(k * 1e-3)
        counts = board.read_counts()
        q = device.counts_to_joints(unwrap.update(counts))
        for qh, qb, enc in zip(q, board.joint_positions, device.encoders, strict=True):
            assert qh == pytest.approx(qb, abs=abs(enc.units_per_count))
    assert board.tip()[2] > 0.015  # on its way to the wall


def test_reset_counters_zeroes_the_present_position():
    board = Board("pantograph", "idle", start_s=0.0)
    counts = board.read_counts()
    assert counts[:2] != (0, 0)
    board.reset_counters()
    assert board.read_counts() == (0, 0, 0, 0)
    board.apply_volts((1.0, 0.0, 0.0, 0.0), 0.0)
    board.advance(0.05)
    assert board.read_counts()[0] > 0


def test_the_inputs_are_converted_once_per_instant():
    """What the firmware's ``BoardLike`` promises: reads at an instant the board has not moved
    from return what the first read latched (even with encoder noise), a reset in between
    shows, and the board's next move reads afresh."""
    board = Board("pantograph", "idle", start_s=0.0, encoder_noise_counts=5.0)
    board.apply_volts((1.0, -1.0, 0.0, 0.0), 0.0)
    board.advance(0.0005)  # half the current monitors' time constant
    counts, codes = board.read_counts(), board.read_adc()
    assert all(board.read_counts() == counts for _ in range(20))
    assert board.read_adc() == codes
    board.advance(0.0005)  # time standing still: not a move
    assert board.read_counts() == counts
    moved = []
    for k in range(2, 12):
        board.advance(0.01 * k)
        moved.append(board.read_counts())
    assert len(set(moved)) == len(moved)
    assert board.read_adc() != codes  # the current monitors have settled since
    board.reset_counters()  # zero at the position it latches
    assert board.read_counts() == (0, 0, 0, 0) == board.read_counts()


def test_clamped_and_folding_back_are_any_channels():
    board = spbs_board()
    assert not board.clamped and not board.folding_back
    board.apply_volts((0.0, 0.0, 0.0, 2.5), 0.0)
    assert board.clamped_channels == (False, False, False, True) and board.clamped
    board.apply_volts((0.0,) * 4, 0.001)
    assert not board.clamped


def test_set_current_limits_checks_the_rating_and_changes_nothing_on_error():
    board = spbs_board()
    before = board.current_limit_a
    with pytest.raises(
        ConfigurationError, match=r"channel 2: current limit 30\.0 A is outside 0\.\.25"
    ):
        board.set_current_limits((1.0, 1.0, 30.0, 1.0))
    with pytest.raises(ConfigurationError, match="channel 0"):
        board.set_current_limits((math.nan, 1.0, 1.0, 1.0))
    with pytest.raises(ConfigurationError, match="need 4 current limits"):
        board.set_current_limits((1.0, 1.0))
    assert board.current_limit_a == before
    board.apply_volts((1.0, 1.0, 1.0, 1.0), 0.001)
    board.set_current_limits((1.0, 2.0, 25.0, 0.0))
    assert board.current_limit_a == (1.0, 2.0, 25.0, 0.0)
    assert board.output_current_a == pytest.approx((1.0, 2.0, 2.5 * 819 * LSB_V, 0.0))


def test_fold_back_and_recovery_through_the_board():
    # a device whose amplifiers reach the 25 A peak within the DAC's +/-2.5 V
    board = Board(FakeArm(gain_a_per_v=12.0, current_limit_a=25.0), "idle", start_s=0.0)
    board.set_current_limits((25.0,) * 4)
    board.apply_volts((2.5, 0.0, 0.0, 0.0), 0.0)
    assert board.output_current_a[0] == 25.0
    t = 0.0
    while not board.folding_back:
        t += 0.01
        board.advance(t)
        assert t < 3.0
    assert t == pytest.approx(2.0, abs=0.05)
    assert board.folding_back_channels == (True, False, False, False)
    assert board.output_current_a[0] == AMC_25A8.continuous_current_a
    board.zero_outputs(t)
    while board.folding_back:
        t += 0.01
        board.advance(t)
        assert t < 8.0
    board.apply_volts((2.5, 0.0, 0.0, 0.0), t)
    assert board.output_current_a[0] == 25.0


def test_adc_reads_current_monitors_gripper_and_unconnected_channels():
    board = spbs_board()
    assert board.read_adc() == (2048, 2048, 2048, 2048, 2048, 0, 0, 0)
    board.apply_volts((0.4, -0.4, 0.0, 0.0), 0.0)  # 1 A each way
    current = board.output_current_a[0]
    board.advance(0.0005)  # half a filter time constant: still rising
    assert 2.5 < board.adc_volts()[0] < 2.5 + 0.1 * current * 0.5
    board.advance(0.05)
    volts = board.adc_volts()
    assert volts[0] == pytest.approx(2.5 + 0.1 * current)
    assert volts[1] == pytest.approx(2.5 - 0.1 * current)
    codes = board.read_adc()
    assert codes[0] == int(volts[0] / LSB_V)
    cfg = AdcConfig()
    measured_a = cfg.monitor_current_a(cfg.code_to_volts(codes[0]))
    assert measured_a == pytest.approx(current, abs=0.1 * LSB_V * 100)


def test_gripper_voltage_is_configurable_or_set_by_a_replayed_operator(tmp_path):
    board = Board("spbs", "idle", config=BoardConfig(gripper_v=1.0), start_s=0.0)
    assert board.read_adc()[4] == int(1.0 / LSB_V)
    path = tmp_path / "grip.csv"
    path.write_text("t,tip_x,tip_y,tip_z,gripper_v\n0,0.35,0,0,0.5\n1,0.35,0,0,4.5\n")
    board = Board("spbs", f"replay:{path}", start_s=0.0)
    board.apply_volts((0.0, 0.0, 0.0, 0.0), 0.0)
    board.advance(0.5)
    assert board.adc_volts()[4] == pytest.approx(2.5)


def test_terminal_voltage_is_r_i_plus_back_emf():
    board = spbs_board()
    board.apply_volts((0.48, 0.0, 0.0, 0.0), 0.0)  # about 1.2 A
    i = board.output_current_a[0]
    assert board.terminal_voltage_v[0] == pytest.approx(0.334 * i)  # stalled
    board.advance(0.1)
    w_motor = board.joint_velocities[0] * 10.0  # 10:1 transmission
    assert board.terminal_voltage_v[0] == pytest.approx(0.334 * i + 0.0194 * w_motor)


def test_time_that_stands_still_or_runs_back_changes_nothing():
    board = spbs_board("wall-push")
    board.advance(0.5)
    q = board.joint_positions
    board.advance(0.4)
    board.advance(math.nan)
    board.advance(math.inf)
    assert board.joint_positions == q
    assert board.time_s == 0.5


def test_board_errors_are_clear():
    with pytest.raises(ConfigurationError, match="unknown operator"):
        Board("spbs", "wave")
    with pytest.raises(ConfigurationError, match="unknown device 'nope'"):
        Board("nope")
    board = spbs_board()
    with pytest.raises(ConfigurationError, match="4 channels"):
        board.apply_volts((1.0, 2.0, 3.0), 0.0)


def test_the_operator_waits_for_the_haptic_loop():
    board = spbs_board("wall-push")
    board.advance(3.0)  # nobody drives the motors: the hand rests on the handle at home
    assert abs(board.tip()[2]) < 1e-3
    board.apply_volts((0.0, 0.0, 0.0, 0.0), 3.0)
    board.advance(4.5)
    assert board.tip()[2] > 0.015  # the push began with the loop


def test_device_name_is_the_parameter_tables_name(tmp_path):
    """What the box reports in hello_reply: a shipped device's name, a user's file's ``name``
    (or, without one, the file's stem)."""
    from devices.registry import params_path

    assert spbs_board().device_name == "spbs"
    assert Board("pantograph", "idle").device_name == "pantograph"
    text = params_path("pantograph").read_text()
    named = tmp_path / "bench_unit.toml"
    named.write_text('name = "lab-pantograph"\n' + text)
    assert Board(named, "idle").device_name == "lab-pantograph"
    unnamed = tmp_path / "my_pantograph.toml"
    unnamed.write_text(text)
    assert Board(unnamed, "idle").device_name == "my_pantograph"
