"""The host's lock-step core with a manual clock: one command in flight, newest-sample rule,
resends, link loss, and stopping with zeros."""

from __future__ import annotations

import pytest

from host.controller import Controller
from host.link import LockStepCore
from host.testing import CartesianDevice, WallScene
from protocol.codes import ControlFlags
from protocol.errors import LinkLostError
from protocol.layouts import CONTROL_LAYOUTS, SAMPLE_LAYOUTS, EncoderSample


def make(rx=10, tx=24, **kw):
    ctl = Controller(CartesianDevice(), WallScene())
    return LockStepCore(ctl, SAMPLE_LAYOUTS[rx], CONTROL_LAYOUTS[tx], **kw)


def sample(seq, rx=10, counts=(0, 0, 0, 0)):
    return SAMPLE_LAYOUTS[rx].encode(EncoderSample(counts, seq=seq))


def test_start_is_all_zero_and_each_fresh_sample_gives_one_command():
    core = make()
    start = CONTROL_LAYOUTS[24].decode(core.start(0.0))
    assert start.volts == (0.0, 0.0, 0.0, 0.0)
    out = core.on_sample(sample(7), 0.0001)
    cmd = CONTROL_LAYOUTS[24].decode(out)
    assert cmd.echo_seq == 7
    assert core.stats.cycles == 1
    assert core.stats.rtt().p50 == pytest.approx(100.0)


def test_duplicates_reordered_and_late_are_counted_and_dropped():
    core = make()
    core.start(0.0)
    assert core.on_sample(sample(10), 0.001) is not None
    assert core.on_sample(sample(10), 0.0011) is None  # same seq
    assert core.stats.duplicates == 1
    assert core.on_sample(sample(9), 0.0012) is None  # older
    assert core.stats.reordered == 1
    assert core.on_sample(sample(11), 0.002) is not None
    assert core.stats.cycles == 2
    core.stop_commands(0.003)
    assert core.on_sample(sample(12), 0.0031) is None  # nothing outstanding: a stray reply
    assert core.stats.late == 1
    assert core.stats.cycles == 2


def test_a_resend_answered_twice_is_consumed_once():
    core = make(resend_timeout_s=0.01)
    core.start(0.0)
    core.on_sample(sample(1), 0.001)
    core.on_timeout(0.012)  # the reply to our command was only delayed...
    assert core.on_sample(sample(2), 0.013) is not None  # ...it arrives: cycle
    assert core.on_sample(sample(2), 0.0131) is None  # the box's copy for the resend: dropped
    assert core.stats.duplicates == 1 and core.stats.cycles == 2


def test_resend_after_timeout_then_link_lost():
    core = make(resend_timeout_s=0.01, max_consecutive_losses=3)
    core.start(0.0)
    core.on_sample(sample(1), 0.001)
    assert core.on_timeout(0.005) is None  # not due yet
    resent = core.on_timeout(0.0111)
    assert CONTROL_LAYOUTS[24].decode(resent).flags & ControlFlags.RESEND
    assert core.stats.lost == 1 and core.stats.resends == 1
    # a reply to the resend resets the loss streak
    assert core.on_sample(sample(2), 0.012) is not None
    core.on_timeout(0.0221)
    core.on_timeout(0.0322)
    with pytest.raises(LinkLostError, match="3 consecutive"):
        core.on_timeout(0.0423)


def test_wrong_size_samples_are_dropped():
    core = make()
    core.start(0.0)
    assert core.on_sample(b"\x00" * 8, 0.001) is None
    assert core.malformed == 1


def test_without_seq_only_the_outstanding_rule_applies():
    core = make(rx=8, tx=16)
    core.start(0.0)
    assert core.on_sample(sample(None, rx=8), 0.001) is not None
    assert core.on_sample(sample(None, rx=8), 0.0011) is not None  # cannot tell: consumed
    core.stop_commands(0.002)
    assert core.on_sample(sample(None, rx=8), 0.0021) is None
    assert core.stats.late == 1


def test_stop_commands_are_zero_and_flagged():
    core = make()
    core.start(0.0)
    for raw in core.stop_commands(1.0):
        cmd = CONTROL_LAYOUTS[24].decode(raw)
        assert cmd.volts == (0.0, 0.0, 0.0, 0.0)
        assert cmd.flags & ControlFlags.STOPPING


def test_a_stream_transport_waits_instead_of_resending():
    core = make(resend_timeout_s=0.01, max_consecutive_losses=3, resend=False)
    core.start(0.0)
    core.on_sample(sample(1), 0.001)
    assert core.on_timeout(0.0111) is None  # nothing is resent over TCP
    assert core.stats.lost == 0 and core.stats.resends == 0
    assert core.on_sample(sample(2), 0.015) is not None  # the late reply is a normal cycle
    core.on_timeout(0.0251)
    core.on_timeout(0.0352)
    with pytest.raises(LinkLostError, match="timeouts in a row"):
        core.on_timeout(0.0453)


async def test_an_exception_in_the_cycle_ends_the_run_instead_of_stalling():
    """A scene that raises must not leave the last command to be resent for 200 ms: the
    run fails at once, and the session's shutdown then sends zeros."""
    import asyncio

    from host.transport import DataLink

    class Boom:
        name, dim = "boom", 3

        def force(self, x, v, dt):
            raise ZeroDivisionError("scene bug")

    core = LockStepCore(Controller(CartesianDevice(), Boom()), SAMPLE_LAYOUTS[8],
                        CONTROL_LAYOUTS[16])  # fmt: skip
    link = DataLink("udp", "127.0.0.1", 9)
    sent = []
    link._send = sent.append
    loop = asyncio.get_running_loop()
    loop.call_later(0.01, link._on_bytes, SAMPLE_LAYOUTS[8].encode(EncoderSample((0,) * 4)))
    with pytest.raises(ZeroDivisionError):
        await asyncio.wait_for(link.run(core, duration_s=5.0), 1.0)
    # only the all-zero start command (and its resends while waiting) ever went out
    assert sent and all(c == bytes(16) for c in sent)
