"""The box firmware in the mode the servers run it (``BoxEmulator`` sets ``defer_plant``): each
command is answered first, by ``handle_command``, and applied after the reply has left, by
``after_reply``, which also advances the plant and latches the next sample's inputs. Pure: a
manual clock, the fake board or the real one, no sockets."""

from __future__ import annotations

import math

import pytest

from das_emulator.board import Board
from das_emulator.firmware import BoxFirmware, FirmwareConfig, Session
from host.testing import FakeBoard, ManualClock
from protocol.codes import ErrorCode, FaultCode, SampleStatus
from protocol.layouts import CONTROL_LAYOUTS, SAMPLE_LAYOUTS, MotorCommand
from protocol.management import Ack, Claim, ClearFault, ErrorReply, GetStatus, Hello, Release, Stop

HOST = ("127.0.0.1", 40000)
OTHER = ("127.0.0.1", 40001)
ZERO = (0.0, 0.0, 0.0, 0.0)


class RecordingBoard(FakeBoard):
    """A fake board that also records how each command was applied: (volts, time, advance)."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[tuple[float, ...], float, bool]] = []

    def apply_volts(self, volts, now: float, *, advance: bool = True) -> None:
        self.calls.append((tuple(volts), now, advance))
        super().apply_volts(volts, now, advance=advance)


def cmd(volts=ZERO, size=16, echo=None) -> bytes:
    return CONTROL_LAYOUTS[size].encode(MotorCommand(tuple(volts), echo_seq=echo))


def production(board=None, **config):
    """The board and a firmware in the servers' mode, and a manual clock at 1 s."""
    board = RecordingBoard() if board is None else board
    fw = BoxFirmware(board, FirmwareConfig(**config), start_time=0.0)
    fw.defer_plant = True  # what BoxEmulator does
    return board, fw, ManualClock(1.0)


def cycle(fw, clock, data, sender=HOST, *, dt=1e-3, reply_s=50e-6):
    """One command as a server handles it: the reply at once, ``after_reply`` when the reply
    has left (``reply_s`` later; the servers call it whether or not there was a reply), then
    the host's share of the period."""
    reply = fw.handle_command(data, sender, "udp", clock.now)
    fw.after_reply(clock.advance(reply_s))
    clock.advance(dt - reply_s)
    return reply


def greeted(fw, peer="127.0.0.1:50000"):
    s = Session(peer)
    fw.handle_request(Hello(), s, 0.0)
    return s


def status_of(reply, size=16) -> int:
    return SAMPLE_LAYOUTS[size].decode(reply.data).status


# ---- the pending command ---------------------------------------------------------------


def test_a_command_is_answered_first_and_applied_after_the_reply_at_its_own_time():
    board, fw, clock = production()
    board.counts = (1, -2, 3, -4)
    reply = fw.handle_command(cmd((0.25, 0.0, 0.0, 0.0)), HOST, "udp", clock.now)
    assert SAMPLE_LAYOUTS[8].unpack(reply.data) == (1, -2, 3, -4)
    assert reply.send_at == clock.now and reply.peer == HOST
    assert board.calls == [] and board.advanced_to == 0.0  # nothing done before the reply
    arrived = clock.now
    fw.after_reply(clock.advance(50e-6))
    # applied as of the plant's last advance (the command's time, no advance of its own),
    # then the plant caught up to when the reply left
    assert board.calls == [((0.25, 0.0, 0.0, 0.0), arrived, False)]
    assert board.advanced_to == clock.now
    fw.after_reply(clock.advance(1e-3))  # nothing pending: nothing applied twice
    assert len(board.calls) == 1 and board.advanced_to == clock.now


def test_the_replys_counters_and_samples_in_production_mode():
    board, fw, clock = production(tx_bytes=18, rx_bytes=10)
    echo = 0
    for i in range(20):
        board.counts = (i, -i, 2 * i, 0)
        reply = cycle(fw, clock, cmd((0.01 * i, 0, 0, 0), size=18, echo=echo))
        counts = SAMPLE_LAYOUTS[10].unpack(reply.data)
        assert counts[:4] == (i, -i, 2 * i, 0) and counts[4] == i  # and the sequence number
        echo = counts[4]
    status = fw.status(clock.now)
    assert status.counters["valid"] == 20 and status.counters["samples_sent"] == 20
    assert status.counters["duplicate"] == status.counters["late"] == 0
    assert [v[0] for v, _, _ in board.calls] == pytest.approx([0.01 * i for i in range(20)])


def test_frames_handled_before_after_reply_are_each_applied_once_in_order():
    """A TCP read can carry several frames: each is answered, the one pending applied when
    the next comes, the last by the one ``after_reply`` that follows."""
    board, fw, clock = production()
    first = clock.now
    fw.handle_command(cmd((0.0625, 0, 0, 0)), HOST, "tcp", first)
    second = clock.advance(1e-4)
    fw.handle_command(cmd((0.125, 0, 0, 0)), HOST, "tcp", second)
    assert board.calls == [((0.0625, 0, 0, 0), first, False)]
    fw.after_reply(clock.advance(1e-4))
    assert board.calls == [((0.0625, 0, 0, 0), first, False), ((0.125, 0, 0, 0), second, False)]


def test_a_command_whose_owner_released_the_box_before_after_reply_is_not_applied():
    board, fw, clock = production()
    s = greeted(fw)
    assert isinstance(fw.handle_request(Claim(data_port=HOST[1]), s, clock.now), Ack)
    cycle(fw, clock, cmd((0.125, 0, 0, 0)))
    assert len(board.calls) == 1
    fw.handle_command(cmd((0.375, 0, 0, 0)), HOST, "udp", clock.now)
    assert isinstance(fw.handle_request(Release(), s, clock.now), Ack)
    fw.after_reply(clock.advance(50e-6))
    assert len(board.calls) == 1 and board.output_current_a == (0.0,) * 4


def test_a_command_is_not_applied_when_a_fault_latched_before_after_reply():
    board, fw, clock = production()
    s = greeted(fw)
    fw.handle_request(Claim(data_port=HOST[1]), s, clock.now)
    fw.handle_command(cmd((0.375, 0, 0, 0)), HOST, "udp", clock.now)
    assert isinstance(fw.handle_request(Stop(), s, clock.now), Ack)
    fw.after_reply(clock.advance(50e-6))
    assert board.calls == [] and fw.fault.code == FaultCode.STOP_REQUESTED


# ---- the sample is the box as the command found it (the real board) ----------------------


def real_board(**config):
    board = Board("pantograph", "idle", start_s=0.0)
    return production(board, **config)


def test_each_sample_shows_the_plant_as_the_previous_after_reply_left_it():
    board, fw, clock = real_board(rx_bytes=24, tx_bytes=16)
    fw.after_reply(clock.now)  # the servers' first catch-up: the plant runs to now
    moving = cmd((1.0, -1.0, 0.0, 0.0))
    seen = []
    for _ in range(30):
        latched = board.read_counts(), board.read_adc()[:4]  # what after_reply latched
        reply = cycle(fw, clock, moving)
        sample = SAMPLE_LAYOUTS[24].decode(reply.data)
        # the plant has moved on by a whole period since, but the sample is the latch
        assert (sample.counts, sample.adc) == latched
        seen.append(sample.counts)
    assert len(set(seen)) > 20  # the mechanism moves under the torque: fresh counts each cycle
    assert board.time_s == pytest.approx(clock.now - (1e-3 - 50e-6))


def test_a_reset_of_the_counters_between_after_reply_and_the_sample_shows():
    board, fw, clock = real_board()
    s = greeted(fw)
    fw.handle_request(Claim(data_port=HOST[1]), s, clock.now)
    fw.after_reply(clock.now)
    assert cycle(fw, clock, cmd()).data != SAMPLE_LAYOUTS[8].pack(0, 0, 0, 0)
    board.reset_counters()
    reply = fw.handle_command(cmd(), HOST, "udp", clock.now)
    assert SAMPLE_LAYOUTS[8].unpack(reply.data) == (0, 0, 0, 0)


def test_a_commands_own_clamping_shows_from_the_next_sample():
    board, fw, clock = real_board(rx_bytes=16)
    fw.after_reply(clock.now)
    too_much = cmd((2.5, 0.0, 0.0, 0.0))  # 1.25 A commanded: beyond the 1.2 A limit
    first = cycle(fw, clock, too_much)
    assert not status_of(first) & SampleStatus.CURRENT_CLAMPED  # not applied when it left
    assert board.clamped
    second = cycle(fw, clock, cmd())
    assert status_of(second) & SampleStatus.CURRENT_CLAMPED
    third = cycle(fw, clock, cmd())
    assert not status_of(third) & SampleStatus.CURRENT_CLAMPED
    assert board.output_current_a == (0.0,) * 4


# ---- the latched state ---------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_command_latches_at_once_and_zeroes_the_outputs(bad):
    board, fw, clock = production(rx_bytes=16)
    cycle(fw, clock, cmd((0.5, 0, 0, 0)))
    assert board.output_current_a[0] == pytest.approx(1.25)
    reply = fw.handle_command(cmd((0.5, 0, bad, 0)), HOST, "udp", clock.now)
    # the fault is in the very reply, and the outputs are zero before it leaves
    assert status_of(reply) & SampleStatus.FAULT
    assert not status_of(reply) & SampleStatus.WATCHDOG
    assert fw.fault.code == FaultCode.INVALID_COMMAND and "channel 2" in fw.fault.cause
    assert board.zeroed == 1 and board.output_current_a == (0.0,) * 4
    fw.after_reply(clock.advance(50e-6))
    clock.advance(1e-3)
    cycle(fw, clock, cmd((0.75, 0, 0, 0)))  # latched: answered, never applied
    assert [v for v, _, _ in board.calls] == [(0.5, 0, 0, 0)]
    # a raw box leaves the fault by an all-zero command, which changes nothing itself
    reply = cycle(fw, clock, cmd())
    assert status_of(reply) == 0 and fw.fault is None
    cycle(fw, clock, cmd((0.125, 0, 0, 0)))
    assert [v for v, _, _ in board.calls] == [(0.5, 0, 0, 0), (0.125, 0, 0, 0)]


def test_an_owned_box_leaves_an_invalid_command_fault_only_by_clear_fault_after_zeros():
    board, fw, clock = production()
    s = greeted(fw)
    fw.handle_request(Claim(data_port=HOST[1]), s, clock.now)
    cycle(fw, clock, cmd((0.25, 0, 0, 0)))
    cycle(fw, clock, cmd((math.nan, 0, 0, 0)))
    assert fw.fault.code == FaultCode.INVALID_COMMAND
    refused = fw.handle_request(ClearFault(), s, clock.now)
    assert isinstance(refused, ErrorReply) and refused.code == ErrorCode.CANNOT_CLEAR
    cycle(fw, clock, cmd())
    assert fw.fault is not None  # commands alone do not re-arm an owned box
    cycle(fw, clock, cmd((0.25, 0, 0, 0)))  # a non-zero command since: still refused
    assert fw.handle_request(ClearFault(), s, clock.now).code == ErrorCode.CANNOT_CLEAR
    cycle(fw, clock, cmd())
    assert isinstance(fw.handle_request(ClearFault(), s, clock.now), Ack)
    assert fw.fault is None and len(board.calls) == 1
    cycle(fw, clock, cmd((0.125, 0, 0, 0)))
    assert board.calls[-1][0] == (0.125, 0, 0, 0)


def test_the_watchdog_trips_in_production_mode_and_a_cleared_fault_rearms_it():
    board, fw, clock = production(rx_bytes=16, watchdog_timeout_s=0.020)
    s = greeted(fw)
    fw.handle_request(Claim(data_port=HOST[1]), s, clock.now)
    assert fw.watchdog_deadline is None  # not armed before the loop starts
    for _ in range(5):
        cycle(fw, clock, cmd((0.25, 0, 0, 0)))
    last = clock.now - 1e-3
    deadline = fw.watchdog_deadline
    assert deadline == pytest.approx(last + 0.020 + 1e-4)
    assert fw.next_deadline(clock.now) == pytest.approx(clock.now + 0.005)
    clock.advance(last + 0.0199 - clock.now)
    fw.poll(clock.now)  # the host went quiet: the timer's ticks
    assert fw.fault is None
    clock.advance(deadline - clock.now)
    fw.poll(clock.now)
    assert fw.fault.code == FaultCode.WATCHDOG and fw.watchdog_trips == 1
    assert board.output_current_a == (0.0,) * 4 and fw.watchdog_deadline is None
    # the host comes back: answered with the latched fault, nothing applied
    reply = cycle(fw, clock, cmd((0.25, 0, 0, 0)))
    assert status_of(reply) & SampleStatus.FAULT and status_of(reply) & SampleStatus.WATCHDOG
    assert len(board.calls) == 5
    assert fw.handle_request(ClearFault(), s, clock.now).code == ErrorCode.CANNOT_CLEAR
    cycle(fw, clock, cmd())
    assert isinstance(fw.handle_request(ClearFault(), s, clock.now), Ack)
    # cleared: the watchdog runs again from the clear, and commands apply after the reply
    assert fw.watchdog_deadline == pytest.approx(clock.now + 0.020 + 1e-4)
    reply = cycle(fw, clock, cmd((0.0625, 0, 0, 0)))
    assert status_of(reply) == 0 and board.calls[-1][0] == (0.0625, 0, 0, 0)
    status = fw.handle_request(GetStatus(), s, clock.now)
    assert status.fault is None and status.watchdog_trips == 1


# ---- foreign and malformed packets ---------------------------------------------------------


def test_foreign_and_malformed_packets_change_nothing_in_production_mode():
    board, fw, clock = production()
    cycle(fw, clock, cmd((0.25, 0, 0, 0)))  # the first sender owns a raw box
    advanced = board.advanced_to
    for bad in (b"", b"\x00" * 15, b"\x00" * 17):
        assert cycle(fw, clock, bad) is None
    assert cycle(fw, clock, cmd((1.0, 1.0, 1.0, 1.0)), OTHER) is None
    assert [v for v, _, _ in board.calls] == [(0.25, 0, 0, 0)]
    assert board.advanced_to > advanced  # the plant still catches up after each
    counters = fw.status(clock.now).counters
    assert (counters["malformed"], counters["foreign"], counters["valid"]) == (3, 1, 1)
    assert counters["samples_sent"] == 1


def test_a_foreign_packet_before_after_reply_neither_loses_nor_repeats_the_owners_command():
    board, fw, clock = production()
    arrived = clock.now
    assert fw.handle_command(cmd((0.25, 0, 0, 0)), HOST, "udp", arrived) is not None
    assert fw.handle_command(cmd((1.0,) * 4), OTHER, "udp", clock.advance(1e-5)) is None
    assert fw.handle_command(b"\x00" * 3, HOST, "udp", clock.advance(1e-5)) is None
    fw.after_reply(clock.advance(1e-5))
    assert board.calls == [((0.25, 0, 0, 0), arrived, False)]
    assert fw.counters.foreign == 1 and fw.counters.malformed == 1


def test_a_resend_gets_the_same_sample_and_is_applied_once():
    board, fw, clock = production(tx_bytes=18, rx_bytes=10)
    first = cycle(fw, clock, cmd((0.125, 0, 0, 0), size=18, echo=5))
    again = cycle(fw, clock, cmd((0.125, 0, 0, 0), size=18, echo=5))
    assert again.data == first.data and fw.counters.duplicate == 1
    assert cycle(fw, clock, cmd((0.875, 0, 0, 0), size=18, echo=4)) is None  # late
    assert fw.counters.late == 1
    assert [v for v, _, _ in board.calls] == [(0.125, 0, 0, 0)]
