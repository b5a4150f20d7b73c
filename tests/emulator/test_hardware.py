"""The emulated box's electronics (SPBS paper, section 3.2): decoders, DAC, amplifiers, motors,
ADC. Pure, manual clock."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from das_emulator.hardware.adc import AdcConfig, CurrentMonitorFilter, Max1203
from das_emulator.hardware.amplifier import AMC_25A8, AmplifierRating, CurrentAmplifier
from das_emulator.hardware.dac import DacConfig, Max525
from das_emulator.hardware.motor import MotorConfig
from das_emulator.hardware.quadrature import (
    HEDL_5540_COUNTS_PER_TURN,
    QuadratureDecoders,
    hedl_5540,
)
from devices.base import CountUnwrapper, EncoderSpec
from protocol.counts import INT16_MAX, INT16_MIN
from protocol.errors import ConfigurationError

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
RAD_PER_COUNT = 2 * math.pi / HEDL_5540_COUNTS_PER_TURN

# ---- quadrature decoders --------------------------------------------------------------------


def test_hedl_5540_is_500_lines_decoded_x4():
    assert HEDL_5540_COUNTS_PER_TURN == 2000
    assert hedl_5540().counts_per_turn == 2000


def test_counter_wraps_at_the_16_bit_boundary():
    dec = QuadratureDecoders([hedl_5540()])
    dec.sample([INT16_MAX * RAD_PER_COUNT])
    assert dec.read()[0] == INT16_MAX
    dec.sample([(INT16_MAX + 1) * RAD_PER_COUNT])
    assert dec.read()[0] == INT16_MIN
    dec.sample([(INT16_MAX + 11) * RAD_PER_COUNT])
    assert dec.read()[0] == INT16_MIN + 10
    dec.sample([(INT16_MIN - 1) * RAD_PER_COUNT])
    assert dec.read()[0] == INT16_MAX


def test_wrapped_counts_unwrap_on_the_host_to_the_shaft_angle():
    enc = hedl_5540(transmission=10.0)
    dec = QuadratureDecoders([enc])
    unwrap = CountUnwrapper(channels=4)
    for k in range(400):  # 4 joint turns = 80000 counts: the register wraps twice
        q = k * 0.01 * 2 * math.pi
        dec.sample([q])
        total = unwrap.update(dec.read())[0]
        assert enc.to_joint(total) == pytest.approx(q, abs=abs(enc.units_per_count))
    assert dec.unbounded_counts[0] == 79800


def test_reset_makes_the_present_position_read_zero_from_then_on():
    dec = QuadratureDecoders([hedl_5540(), hedl_5540()])
    dec.sample([500 * RAD_PER_COUNT, -7 * RAD_PER_COUNT])
    assert dec.read() == (500, -7, 0, 0)
    dec.reset()
    assert dec.read() == (0, 0, 0, 0)
    dec.sample([510 * RAD_PER_COUNT, -17 * RAD_PER_COUNT])
    assert dec.read() == (10, -10, 0, 0)


def test_direction_and_transmission_come_from_the_encoder_spec():
    forward = hedl_5540(transmission=10.0)
    backward = hedl_5540(transmission=10.0, direction=-1)
    dec = QuadratureDecoders([forward, backward, hedl_5540()])
    quarter_turn = math.pi / 2
    dec.sample([quarter_turn, quarter_turn, quarter_turn])
    # 10 motor turns per joint turn: a quarter joint turn is 2.5 motor turns = 5000 counts
    assert dec.read() == (5000, -5000, 500, 0)


def test_linear_axis_counts_use_metres_per_turn():
    enc = EncoderSpec(2000, metres_per_turn=0.01)
    dec = QuadratureDecoders([enc])
    dec.sample([0.001])  # a tenth of a turn
    assert dec.read()[0] == 200


def test_unwired_channels_read_zero_and_five_encoders_are_refused():
    dec = QuadratureDecoders([hedl_5540()])
    dec.sample([1.0, 2.0, 3.0, 4.0])
    assert dec.read()[1:] == (0, 0, 0)
    with pytest.raises(ConfigurationError, match="4 decoder channels"):
        QuadratureDecoders([hedl_5540()] * 5)


# ---- DAC ------------------------------------------------------------------------------------


def test_dac_mid_code_is_exactly_zero_volts():
    cfg = DacConfig()
    assert cfg.lsb_v == 5.0 / 4096
    assert cfg.zero_code == 2048
    assert cfg.code_to_differential_v(2048) == 0.0
    dac = Max525()
    assert dac.write((0.0, 0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0, 0.0)
    assert dac.codes == (2048,) * 4


def test_dac_applies_the_quantised_value_not_the_float():
    dac = Max525()
    applied = dac.write((0.1, -0.1, 1e-4, 1.0))
    lsb = 5.0 / 4096
    assert dac.codes == (2048 + 82, 2048 - 82, 2048, 2048 + 819)
    assert applied == (82 * lsb, -82 * lsb, 0.0, 819 * lsb)
    assert applied[0] != 0.1
    assert dac.differential_v == applied
    assert dac.output_v[0] == pytest.approx(2.5 + 82 * lsb)


def test_dac_saturates_at_the_reference_either_side():
    dac = Max525()
    applied = dac.write((10.0, -10.0, math.inf, -math.inf))
    assert dac.codes == (4095, 0, 4095, 0)
    top = 2.5 - 5.0 / 4096
    assert applied == (top, -2.5, top, -2.5)


def test_dac_writes_zero_for_nan_and_checks_the_channel_count():
    dac = Max525()
    assert dac.write((math.nan, 1.0, 1.0, 1.0))[0] == 0.0
    with pytest.raises(ConfigurationError, match="4 channels"):
        dac.write((1.0, 2.0))


@given(st.floats(min_value=-2.5, max_value=2.5 - 5.0 / 4096))
def test_dac_quantisation_error_is_at_most_half_a_step(v):
    cfg = DacConfig()
    applied = Max525(cfg).write((v, 0.0, 0.0, 0.0))[0]
    assert abs(applied - v) <= cfg.lsb_v / 2 + 1e-12


@given(ANY_FLOAT)
def test_dac_config_and_registers_agree_for_any_float(v):
    cfg = DacConfig()
    dac = Max525(cfg)
    dac.write((v, 0.0, 0.0, 0.0))
    assert dac.codes[0] == cfg.code_for(v)
    assert 0 <= dac.codes[0] <= 4095


# ---- amplifier ------------------------------------------------------------------------------

SPBS_GAIN_A_PER_V = 2.5
SPBS_LIMIT_A = 0.100 / 0.0194


def test_amplifier_turns_volts_into_amps_and_clamps_to_its_limit():
    amp = CurrentAmplifier(SPBS_GAIN_A_PER_V, SPBS_LIMIT_A)
    assert amp.drive(1.0) == 2.5
    assert (amp.commanded_current_a, amp.clamped) == (2.5, False)
    assert amp.drive(-2.4) == -SPBS_LIMIT_A
    assert amp.commanded_current_a == pytest.approx(-6.0)
    assert amp.clamped


@settings(max_examples=300)
@given(
    volts=st.lists(ANY_FLOAT | st.sampled_from([1e308, -1e308, 1e-320]), min_size=1, max_size=8),
    limit=st.floats(min_value=0.0, max_value=25.0),
    gain=st.floats(min_value=1e-3, max_value=1e3),
    dt=st.floats(min_value=0.0, max_value=5.0),
)
def test_amplifier_output_never_exceeds_its_limit_whatever_arrives(volts, limit, gain, dt):
    amp = CurrentAmplifier(gain, limit)
    for v in volts:
        amp.drive(v)
        amp.advance(dt)
        out = amp.output_current_a
        assert math.isfinite(out)
        assert abs(out) <= limit
        assert abs(out) <= AMC_25A8.peak_current_a
        if amp.folding_back:
            assert abs(out) <= AMC_25A8.continuous_current_a


def test_amplifier_nan_input_gives_zero_current_and_is_reported_clamped():
    amp = CurrentAmplifier(SPBS_GAIN_A_PER_V, SPBS_LIMIT_A)
    amp.drive(1.0)
    assert amp.drive(math.nan) == 0.0
    assert amp.commanded_current_a == 0.0
    assert amp.clamped


@pytest.mark.parametrize("bad", [25.01, -0.1, math.nan, math.inf])
def test_amplifier_refuses_a_limit_above_its_rating(bad):
    amp = CurrentAmplifier(SPBS_GAIN_A_PER_V, SPBS_LIMIT_A)
    with pytest.raises(ConfigurationError, match="peak rating"):
        amp.set_current_limit(bad)
    assert amp.current_limit_a == SPBS_LIMIT_A


def test_lowering_the_limit_takes_effect_at_once():
    amp = CurrentAmplifier(SPBS_GAIN_A_PER_V, SPBS_LIMIT_A)
    amp.drive(1.0)
    amp.set_current_limit(1.0)
    assert amp.output_current_a == 1.0
    assert amp.clamped


def test_i2t_folds_back_after_about_two_seconds_at_peak_and_recovers_when_cool():
    amp = CurrentAmplifier(gain_a_per_v=10.0, current_limit_a=25.0)
    dt = 0.01
    amp.drive(2.5)
    assert amp.output_current_a == 25.0
    t = 0.0
    while not amp.folding_back:
        amp.advance(dt)
        t += dt
        assert t < 3.0
    assert t == pytest.approx(AMC_25A8.peak_time_s, abs=dt * 1.01)
    assert amp.output_current_a == AMC_25A8.continuous_current_a
    assert not amp.clamped  # the command is within the configured limit: fold-back is thermal
    # holding the command at the continuous rating neither heats nor cools
    for _ in range(100):
        amp.advance(dt)
    assert amp.folding_back
    # with no current it cools: half the budget goes in budget / 2 / i_cont^2 = 3 s
    amp.drive(0.0)
    t = 0.0
    while amp.folding_back:
        amp.advance(dt)
        t += dt
        assert t < 5.0
    assert t == pytest.approx(3.0, abs=dt * 1.01)
    assert amp.drive(2.5) == 25.0


def test_the_continuous_rating_never_folds_back():
    amp = CurrentAmplifier(gain_a_per_v=10.0, current_limit_a=25.0)
    amp.drive(1.25)
    for _ in range(600):
        amp.advance(0.1)
    assert not amp.folding_back
    assert amp.output_current_a == 12.5
    assert amp.thermal_load == 0.0


def test_amplifier_rating_is_checked():
    with pytest.raises(ConfigurationError):
        AmplifierRating(peak_current_a=10.0, continuous_current_a=12.5)
    with pytest.raises(ConfigurationError):
        CurrentAmplifier(gain_a_per_v=0.0)
    assert AMC_25A8.i2t_budget_a2s == pytest.approx((25**2 - 12.5**2) * 2.0)


# ---- motor ----------------------------------------------------------------------------------


def test_motor_reproduces_the_spbs_papers_worked_example():
    motor = MotorConfig()
    assert motor.current_a(0.0232) == pytest.approx(1.2, abs=0.005)
    assert motor.terminal_voltage_v(1.2) == pytest.approx(0.4, abs=0.001)
    assert motor.torque_nm(0.100 / 0.0194) == pytest.approx(0.100)
    # back-EMF: Ke = Kt in SI
    assert motor.terminal_voltage_v(0.0, 100.0) == pytest.approx(1.94)
    assert motor.copper_loss_w(2.0) == pytest.approx(4 * 0.334)


# ---- ADC ------------------------------------------------------------------------------------


def test_adc_codes_saturate_and_round_down():
    adc = Max1203()
    lsb = 5.0 / 4096
    assert adc.convert((0.0, 2.5, 5.0, 6.0, -1.0, math.nan, 3 * lsb, 3.999 * lsb)) == (
        0,
        2048,
        4095,
        4095,
        0,
        0,
        3,
        3,
    )


def test_current_monitor_maps_the_peak_rating_to_the_adc_span():
    cfg = AdcConfig()
    assert cfg.monitor_volts(0.0) == 2.5
    assert cfg.monitor_volts(25.0) == pytest.approx(5.0)
    assert cfg.monitor_volts(-25.0) == pytest.approx(0.0)
    assert cfg.monitor_current_a(cfg.monitor_volts(3.3)) == pytest.approx(3.3)


def test_current_monitor_filter_is_first_order_and_rate_independent():
    tau = AdcConfig().current_monitor_filter_tau_s
    coarse = CurrentMonitorFilter(4, tau)
    fine = CurrentMonitorFilter(4, tau)
    coarse.advance(tau, [1.0, -2.0, 0.0, 0.0])
    for _ in range(100):
        fine.advance(tau / 100, [1.0, -2.0, 0.0, 0.0])
    assert coarse.filtered_a[0] == pytest.approx(1 - math.exp(-1))
    assert coarse.filtered_a[1] == pytest.approx(-2 * (1 - math.exp(-1)))
    assert fine.filtered_a == pytest.approx(coarse.filtered_a, rel=1e-9)


def test_adc_channel_map_is_checked():
    with pytest.raises(ConfigurationError, match="distinct"):
        AdcConfig(gripper_channel=0)
    with pytest.raises(ConfigurationError, match="distinct"):
        AdcConfig(gripper_channel=8)
