"""The cycle as typed stages and events, with a manual clock: the core turns bytes into a
``Sample``, the controller a ``Sample`` into a ``Command``, and what the session must act on
comes out of the core as events (fault latched and cleared, link lost, rate measured, the
guard's verdict), taken with ``next_event()``."""

from __future__ import annotations

import math

import pytest

from host.controller import Controller
from host.cycle import (
    Command,
    FaultCleared,
    FaultLatched,
    GuardVerdict,
    LinkLost,
    RateMeasured,
    Sample,
)
from host.guard import StabilityGuard, guard_rate
from host.link import LockStepCore
from host.testing import CartesianDevice, WallScene
from protocol.codes import SampleStatus
from protocol.errors import LinkLostError
from protocol.layouts import CONTROL_LAYOUTS, SAMPLE_LAYOUTS, EncoderSample

COUNTS_PER_RAD = 1000 / (2 * math.pi)
INSIDE = round(0.5 * COUNTS_PER_RAD)  # x = 0.5 m: deep in the fake wall at x0 = 0.01 m


def events(core: LockStepCore) -> list:
    out = []
    while (event := core.next_event()) is not None:
        out.append(event)
    return out


def sample(seq: int, status: int = 0, counts=(INSIDE, 0, 0, 0), rx: int = 16) -> bytes:
    return SAMPLE_LAYOUTS[rx].encode(EncoderSample(counts, seq=seq, box_time_us=0, status=status))


def test_the_controller_turns_a_sample_into_a_command_and_pads_nothing():
    ctl = Controller(CartesianDevice(), WallScene(), torque_limits=(10.0,) * 3)
    cmd = ctl.cycle(Sample((INSIDE, 0, 0, 0), 0.0, 80.0))
    assert isinstance(cmd, Command)
    assert len(cmd.volts) == len(cmd.torques) == 3  # one per joint, not four
    assert cmd.force[0] < 0.0 and cmd.fault is None and cmd.row is None  # not recording
    # the box's fault flag in the sample zeroes the force; the state is still sensed
    faulted = ctl.cycle(Sample((INSIDE, 0, 0, 0), 0.001, 80.0, box_faulted=True))
    assert faulted.volts == (0.0, 0.0, 0.0) and ctl.sensed
    # not armed (the guard has not judged yet): zero force as well
    assert ctl.cycle(Sample((INSIDE, 0, 0, 0), 0.002), armed=False).force == (0.0, 0.0, 0.0)


def test_a_latched_fault_is_an_event_after_its_zero_command_and_so_is_its_clearing():
    core = LockStepCore(Controller(CartesianDevice(), WallScene()), SAMPLE_LAYOUTS[16],
                        CONTROL_LAYOUTS[24])  # fmt: skip
    notified = []
    core.new_run(core.controller, on_event=lambda: notified.append(1))
    core.start(0.0)
    core.on_sample(sample(1), 0.001)
    assert events(core) == [] and not notified
    out = core.on_sample(sample(2, SampleStatus.FAULT), 0.002)
    assert CONTROL_LAYOUTS[24].decode(out).volts == (0.0, 0.0, 0.0, 0.0)  # zeros went first
    (latched,) = events(core)
    assert latched == FaultLatched(0.002, int(SampleStatus.FAULT)) and notified == [1]
    core.on_sample(sample(3, SampleStatus.FAULT), 0.003)  # still latched: no new event
    assert events(core) == [] and core.fault_zero_commands == 2
    out = core.on_sample(sample(4), 0.004)
    assert events(core) == [FaultCleared(0.004)]
    assert CONTROL_LAYOUTS[24].decode(out).volts[0] != 0.0  # rendering again


def test_the_link_lost_is_an_event_before_the_error():
    core = LockStepCore(Controller(CartesianDevice(), WallScene()), SAMPLE_LAYOUTS[10],
                        CONTROL_LAYOUTS[24], max_consecutive_losses=2,
                        adaptive_resend=False, resend_timeout_s=0.01)  # fmt: skip
    core.start(0.0)
    core.on_sample(SAMPLE_LAYOUTS[10].encode(EncoderSample((0, 0, 0, 0), seq=1)), 0.001)
    core.on_timeout(0.012)
    with pytest.raises(LinkLostError) as lost:
        core.on_timeout(0.023)
    (event,) = events(core)
    assert isinstance(event, LinkLost) and event.message == str(lost.value)


def test_the_guard_judges_after_exactly_its_warm_up_and_arms_the_controller():
    judged = []

    def judge(rate_hz, which):
        judged.append((rate_hz, which))
        return None, ["a note"]

    ctl = Controller(CartesianDevice(), WallScene())
    core = LockStepCore(ctl, SAMPLE_LAYOUTS[10], CONTROL_LAYOUTS[24])
    guard = StabilityGuard(judge, warmup_cycles=10)
    core.new_run(ctl, guard=guard)
    core.start(0.0)
    volts = []
    for k in range(1, 13):  # 1 kHz
        out = core.on_sample(SAMPLE_LAYOUTS[10].encode(EncoderSample((INSIDE, 0, 0, 0), seq=k)),
                             k * 0.001)  # fmt: skip
        volts.append(CONTROL_LAYOUTS[24].decode(out).volts[0])
    assert all(v == 0.0 for v in volts[:10]) and volts[10] != 0.0  # rendered from cycle 11
    rate, verdict = events(core)
    assert isinstance(rate, RateMeasured) and rate.cycles == 10
    assert rate.rate_hz == pytest.approx(1000.0)
    assert isinstance(verdict, GuardVerdict) and verdict.accepted
    assert verdict.warnings == ("a note",) and judged == [(rate.rate_hz, verdict.which)]
    assert guard.judged == (verdict.rate_hz, verdict.which)


def test_a_refusing_guard_keeps_the_force_at_zero():
    ctl = Controller(CartesianDevice(), WallScene())
    core = LockStepCore(ctl, SAMPLE_LAYOUTS[10], CONTROL_LAYOUTS[24])
    core.new_run(ctl, guard=StabilityGuard(lambda r, w: ("too stiff", []), warmup_cycles=3))
    core.start(0.0)
    for k in range(1, 8):
        out = core.on_sample(SAMPLE_LAYOUTS[10].encode(EncoderSample((INSIDE, 0, 0, 0), seq=k)),
                             k * 0.001)  # fmt: skip
        assert CONTROL_LAYOUTS[24].decode(out).volts == (0.0, 0.0, 0.0, 0.0)
    verdict = events(core)[-1]
    assert not verdict.accepted and verdict.refusal == "too stiff" and not core.armed


def test_the_guard_rate_is_the_set_rate_only_when_the_loop_kept_up():
    assert guard_rate(9876.4, None) == (9876.4, "the measured rate of 9876 Hz")
    assert guard_rate(998.0, 1000.0) == (1000.0, "the configured rate of 1000 Hz")
    assert guard_rate(700.0, 1000.0)[0] == 700.0
