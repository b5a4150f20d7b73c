"""The adaptive resend timeout (host/rto.py, RFC 6298 with its own variance factor K) with round
trips given by hand."""

from __future__ import annotations

import math

import pytest

from host.rto import RTO_MAX_S, RTO_MIN_S, K, ResendTimeout
from protocol.errors import ConfigurationError


def test_before_any_round_trip_the_timeout_is_the_upper_bound():
    rto = ResendTimeout()
    assert rto.timeout_s == RTO_MAX_S == 0.005 and rto.srtt_s is None


def test_the_first_and_later_round_trips_follow_rfc_6298():
    rto = ResendTimeout(max_s=1.0, min_s=1e-6)
    rto.on_reply(0.010)
    assert rto.srtt_s == pytest.approx(0.010) and rto.rttvar_s == pytest.approx(0.005)
    assert rto.timeout_s == pytest.approx(0.010 + K * 0.005)
    rto.on_reply(0.002)
    var = 0.75 * 0.005 + 0.25 * abs(0.010 - 0.002)
    srtt = 0.875 * 0.010 + 0.125 * 0.002
    assert rto.rttvar_s == pytest.approx(var) and rto.srtt_s == pytest.approx(srtt)
    assert rto.timeout_s == pytest.approx(srtt + K * var)


def test_the_timeout_is_bounded():
    rto = ResendTimeout()
    for _ in range(100):
        rto.on_reply(20e-6)
    assert rto.timeout_s == RTO_MIN_S
    for _ in range(100):
        rto.on_reply(0.050)
    assert rto.timeout_s == RTO_MAX_S


def test_karns_rule_a_resent_commands_reply_gives_no_round_trip():
    rto = ResendTimeout()
    rto.on_reply(100e-6)
    before = (rto.srtt_s, rto.rttvar_s, rto.timeout_s)
    rto.on_reply(0.004, resent=True)
    rto.on_reply(math.nan)
    assert (rto.srtt_s, rto.rttvar_s, rto.timeout_s) == before


def test_each_timeout_doubles_until_a_fresh_round_trip():
    rto = ResendTimeout()
    for _ in range(20):
        rto.on_reply(50e-6)
    seen = []
    for _ in range(8):
        seen.append(rto.timeout_s)
        rto.on_timeout()
    assert seen == pytest.approx([0.1e-3, 0.2e-3, 0.4e-3, 0.8e-3, 1.6e-3, 3.2e-3, 5e-3, 5e-3])
    assert rto.backoffs == 8
    rto.on_reply(0.003, resent=True)  # still backed off (Karn)
    assert rto.timeout_s == RTO_MAX_S
    rto.on_reply(50e-6)
    assert rto.timeout_s == RTO_MIN_S and rto.backoffs == 0


def test_reset_and_a_lower_bound_above_the_upper_one():
    rto = ResendTimeout()
    rto.on_reply(50e-6)
    rto.reset()
    assert rto.timeout_s == RTO_MAX_S and rto.srtt_s is None
    fixed = ResendTimeout(max_s=0.00005)  # below the usual lower bound: fixed
    fixed.on_reply(10e-6)
    assert fixed.timeout_s == 0.00005


@pytest.mark.parametrize("bad", [0, -1.0, math.nan, math.inf, "5 ms"])
def test_bad_bounds_are_configuration_errors(bad):
    with pytest.raises(ConfigurationError, match="resend timeout"):
        ResendTimeout(max_s=bad)


def test_the_variance_factor_is_that_of_a_dedicated_link():
    """K = 2 (RFC 6298: 4): the module's docstring gives the measured trade-off."""
    assert K == 2.0
    rto = ResendTimeout(max_s=1.0, min_s=1e-6)
    rto.on_reply(0.010)
    assert rto.timeout_s == pytest.approx(0.020)
