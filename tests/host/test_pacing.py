"""The fixed-rate schedule (host/pacing.py) with a manual clock: deadlines on the grid
t0 + k / rate, overruns skip to the next future deadline, signed period errors."""

from __future__ import annotations

import math

import pytest

from host.pacing import GAP_MARGIN_S, Pacer, check_rate, wait_for_gap_s
from protocol.errors import ConfigurationError


def test_deadlines_lie_on_the_grid():
    p = Pacer(500.0, spin_s=0.0002)
    p.start(100.0)
    assert p.due_s == 100.0 and p.period_s == 0.002
    assert p.on_reply(100.0003) == pytest.approx(100.002)
    assert p.wake_s == pytest.approx(100.0018)
    assert p.on_reply(100.0021) == pytest.approx(100.004)  # from the grid, not the reply
    assert p.overruns == 0


def test_an_overrun_skips_to_the_next_future_deadline_without_catching_up():
    p = Pacer(1000.0)
    p.start(0.0)
    assert p.on_reply(0.0001) == pytest.approx(0.001)
    assert p.on_reply(0.0047) == pytest.approx(0.005)  # due at 2 ms: 3 deadlines missed
    assert p.overruns == 1
    assert p.on_reply(0.0051) == pytest.approx(0.006)
    assert p.on_reply(0.006) == pytest.approx(0.007)  # exactly at the deadline: in time
    assert p.overruns == 1


def test_a_reply_exactly_on_a_later_deadline_goes_to_the_one_after():
    p = Pacer(1000.0)
    p.start(0.0)
    due = p.on_reply(0.003)
    assert due > 0.003 and due == pytest.approx(0.004) and p.overruns == 1


def test_period_errors_are_signed():
    p = Pacer(1000.0)
    p.start(0.0)
    assert p.on_send(0.00105) == pytest.approx(50e-6)  # late
    assert p.on_send(0.00200) == pytest.approx(-50e-6)  # early after a late one
    p2 = Pacer(1000.0)
    assert math.isnan(p2.on_send(1.0))  # no previous command


@pytest.mark.parametrize("bad", [0, -5, math.nan, math.inf, "fast", True])
def test_bad_rates_are_configuration_errors(bad):
    with pytest.raises(ConfigurationError, match="Hz"):
        check_rate(bad)
    with pytest.raises(ConfigurationError):
        Pacer(bad)


def test_a_rate_slower_than_the_watchdog_is_refused():
    with pytest.raises(ConfigurationError, match=r"at least 50 Hz.*watchdog"):
        check_rate(20.0, "--rate")
    assert check_rate(50) == 50.0


def test_no_rate_is_free_running():
    assert check_rate(None) is None and check_rate(1000) == 1000.0
    with pytest.raises(ConfigurationError):
        Pacer(None)


def test_work_off_the_loop_waits_for_the_gap_after_a_command():
    p = Pacer(1000.0)
    p.start(0.0)  # a command left at 0
    assert wait_for_gap_s(p, 0.0) == pytest.approx(GAP_MARGIN_S)
    assert wait_for_gap_s(p, 0.0001) == 0.0  # in the gap: go
    assert wait_for_gap_s(p, 0.0005) == pytest.approx(0.001 + GAP_MARGIN_S - 0.0005)
    p.on_reply(0.0002)  # the next command is held until 1 ms
    assert wait_for_gap_s(p, 0.0004) == pytest.approx(0.001 + GAP_MARGIN_S - 0.0004)
    assert wait_for_gap_s(p, 0.0026) == pytest.approx(0.003 + GAP_MARGIN_S - 0.0026)
    assert wait_for_gap_s(Pacer(1000.0), 5.0) == 0.0  # not started
