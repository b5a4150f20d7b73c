"""The box firmware's rules, with a manual clock and a fake board (no sockets)."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from das_emulator.board import Board
from das_emulator.firmware import BoxFirmware, FirmwareConfig, Session
from das_emulator.profiles import PROFILES, TABLE3_UDP_LINUX_HZ
from host.testing import FakeBoard
from protocol.codes import ErrorCode, FaultCode, SampleStatus
from protocol.errors import ConfigurationError
from protocol.layouts import CONTROL_LAYOUTS, SAMPLE_LAYOUTS, MotorCommand
from protocol.management import (
    COUNTER_NAMES,
    MGMT_COUNTER_NAMES,
    PROTOCOL_VERSION,
    Ack,
    Claim,
    ClearFault,
    Configure,
    Configured,
    ErrorReply,
    GetStatus,
    Hello,
    HelloReply,
    ReadAdc,
    Release,
    ResetCounters,
    Status,
    Stop,
    claim_mac,
    format_version,
)

HOST = ("127.0.0.1", 40000)
OTHER = ("127.0.0.1", 40001)


def cmd(volts=(0.0, 0.0, 0.0, 0.0), size=16, echo=None):
    return CONTROL_LAYOUTS[size].encode(MotorCommand(tuple(volts), echo_seq=echo))


def make(**config):
    board = FakeBoard()
    return board, BoxFirmware(board, FirmwareConfig(**config))


def greeted(fw, peer="127.0.0.1:50000"):
    s = Session(peer)
    assert isinstance(fw.handle_request(Hello(), s, 0.0), HelloReply)
    return s


def test_lockstep_one_sample_per_valid_command():
    board, fw = make()
    board.counts = (1, -2, 3, -4)
    reply = fw.handle_command(cmd((0.1, 0.2, 0.0, 0.0)), HOST, "udp", 1.0)
    assert reply.peer == HOST and reply.send_at == 1.0
    assert SAMPLE_LAYOUTS[8].unpack(reply.data) == (1, -2, 3, -4)
    assert board.applied[-1] == pytest.approx((0.1, 0.2, 0.0, 0.0))
    assert fw.counters.valid == 1 and fw.counters.samples_sent == 1


def test_wrong_size_and_foreign_packets_are_dropped_and_counted():
    board, fw = make()
    fw.handle_command(cmd(), HOST, "udp", 0.0)  # first sender owns a raw box
    for bad in (b"", b"\x00" * 15, b"\x00" * 17, b"\x00" * 24):
        assert fw.handle_command(bad, HOST, "udp", 0.001) is None
    assert fw.handle_command(cmd((1.0, 0, 0, 0)), OTHER, "udp", 0.002) is None
    assert fw.counters.malformed == 4 and fw.counters.foreign == 1
    assert board.applied == [(0.0, 0.0, 0.0, 0.0)]  # nothing else reached the board


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_command_zeroes_outputs_with_cause(bad):
    board, fw = make(rx_bytes=16)
    fw.handle_command(cmd((0.5, 0, 0, 0)), HOST, "udp", 0.0)
    reply = fw.handle_command(cmd((0.5, 0, bad, 0)), HOST, "udp", 0.001)
    assert board.zeroed >= 1 and board.output_current_a == (0.0,) * 4
    assert fw.fault.code == FaultCode.INVALID_COMMAND and "channel 2" in fw.fault.cause
    status = SAMPLE_LAYOUTS[16].decode(reply.data).status
    assert status & SampleStatus.FAULT
    # commands are not applied while the fault is latched
    fw.handle_command(cmd((0.7, 0, 0, 0)), HOST, "udp", 0.002)
    assert board.applied[-1] == pytest.approx((0.5, 0.0, 0.0, 0.0))


def test_watchdog_trips_latches_and_rearms_only_without_a_step():
    board, fw = make(watchdog_timeout_s=0.020)
    fw.poll(1.0)
    assert fw.fault is None  # not armed before the loop starts
    fw.handle_command(cmd((0.3, 0, 0, 0)), HOST, "udp", 1.0)
    fw.poll(1.019)
    assert fw.fault is None
    fw.poll(1.0201)
    assert fw.fault.code == FaultCode.WATCHDOG and fw.watchdog_trips == 1
    assert board.output_current_a == (0.0,) * 4
    fw.poll(2.0)
    assert fw.watchdog_trips == 1  # latched, counted once
    # a non-zero command does not leave the fault (that would be a torque step)
    fw.handle_command(cmd((0.3, 0, 0, 0)), HOST, "udp", 2.0)
    assert fw.fault is not None and len(board.applied) == 1
    # all-zero commands re-arm a raw box; then commands apply again
    fw.handle_command(cmd(), HOST, "udp", 2.001)
    assert fw.fault is None
    fw.handle_command(cmd((0.2, 0, 0, 0)), HOST, "udp", 2.002)
    assert board.applied[-1] == pytest.approx((0.2, 0, 0, 0))


def test_watchdog_cannot_be_switched_off():
    with pytest.raises(ConfigurationError):
        FirmwareConfig(watchdog_timeout_s=0.0)
    with pytest.raises(ConfigurationError):
        FirmwareConfig(watchdog_timeout_s=math.inf)
    _, fw = make()
    s = greeted(fw)
    fw.handle_request(Claim(), s, 0.0)
    from protocol.errors import LocalProtocolError

    with pytest.raises(LocalProtocolError):
        Configure(watchdog_timeout_s=0.0)


def test_management_clear_fault_needs_zero_command_first():
    _board, fw = make()
    s = greeted(fw)
    assert isinstance(fw.handle_request(Claim(data_port=HOST[1]), s, 0.0), Ack)
    fw.handle_command(cmd((0.4, 0, 0, 0)), HOST, "udp", 0.0)
    fw.poll(0.5)
    assert fw.fault.code == FaultCode.WATCHDOG
    fw.handle_command(cmd((0.4, 0, 0, 0)), HOST, "udp", 0.6)
    assert fw.fault is not None  # an owned box is not re-armed by commands alone
    reply = fw.handle_request(ClearFault(), s, 0.6)
    assert isinstance(reply, ErrorReply) and reply.code == ErrorCode.CANNOT_CLEAR
    fw.handle_command(cmd(), HOST, "udp", 0.61)
    assert fw.fault is not None
    assert isinstance(fw.handle_request(ClearFault(), s, 0.62), Ack)
    assert fw.fault is None


def test_ownership_by_claim_and_data_port():
    _board, fw = make()
    a, b = greeted(fw, "127.0.0.1:1"), greeted(fw, "127.0.0.1:2")
    assert isinstance(fw.handle_request(Claim(data_port=HOST[1]), a, 0.0), Ack)
    reply = fw.handle_request(Claim(), b, 0.0)
    assert isinstance(reply, ErrorReply) and reply.code == ErrorCode.ALREADY_OWNED
    assert fw.handle_command(cmd(), OTHER, "udp", 0.0) is None  # wrong data port
    assert fw.counters.foreign == 1
    assert fw.handle_command(cmd(), HOST, "udp", 0.0) is not None
    reply = fw.handle_request(Configure(rx_bytes=24), b, 0.0)
    assert reply.code == ErrorCode.NOT_OWNER
    assert isinstance(fw.handle_request(Release(), a, 0.0), Ack)
    assert isinstance(fw.handle_request(Claim(), b, 0.0), Ack)


def test_owner_lost_when_its_session_closes_mid_run():
    board, fw = make()
    s = greeted(fw)
    fw.handle_request(Claim(), s, 0.0)
    fw.handle_command(cmd((0.5, 0, 0, 0)), HOST, "udp", 0.0)
    fw.session_closed(s, 0.01)
    assert fw.fault.code == FaultCode.OWNER_LOST
    assert board.output_current_a == (0.0,) * 4


def test_requests_before_hello_and_version_mismatch():
    _, fw = make()
    s = Session("x")
    assert fw.handle_request(GetStatus(), s, 0.0).code == ErrorCode.NOT_INITIALISED
    reply = fw.handle_request(Hello(version=(2, 0)), s, 0.0)
    assert reply.code == ErrorCode.VERSION_MISMATCH and "2.0" in reply.message
    assert format_version(PROTOCOL_VERSION) in reply.message


def test_every_management_message():
    board, fw = make()
    s = greeted(fw)
    assert isinstance(fw.handle_request(Claim(), s, 0.0), Ack)
    configured = fw.handle_request(
        Configure(rx_bytes=24, tx_bytes=24, watchdog_timeout_s=0.05, current_limit_a=(1,) * 4),
        s,
        0.0,
    )
    assert isinstance(configured, Configured)
    assert (configured.rx_bytes, configured.tx_bytes) == (24, 24)
    assert board.current_limit_a == (1.0,) * 4
    bad = fw.handle_request(Configure(current_limit_a=(50.0,) * 4), s, 0.0)
    assert bad.code == ErrorCode.BAD_VALUE and "12.5" in bad.message
    board.counts = (5, 5, 5, 5)
    assert isinstance(fw.handle_request(ResetCounters(), s, 0.0), Ack)
    assert board.resets == 1
    adc = fw.handle_request(ReadAdc(), s, 0.0)
    assert adc.codes[0] == 100 and adc.volts[0] == pytest.approx(board.adc_volts()[0])
    reply = fw.handle_command(cmd((0.1, 0, 0, 0), size=24, echo=0), HOST, "udp", 0.1)
    sample = SAMPLE_LAYOUTS[24].decode(reply.data)
    assert sample.seq == 0 and sample.adc == (100, 200, 300, 400)
    assert sample.box_time_us == 100_000
    status = fw.handle_request(GetStatus(), s, 0.2)
    assert isinstance(status, Status) and status.rx_bytes == 24
    assert status.counters["valid"] == 1 and status.owner == s.peer
    assert isinstance(fw.handle_request(Stop(), s, 0.3), Ack)
    assert fw.fault.code == FaultCode.STOP_REQUESTED
    assert board.output_current_a == (0.0,) * 4


def test_late_and_duplicate_commands_by_echo():
    _board, fw = make(tx_bytes=18, rx_bytes=10)
    first = fw.handle_command(cmd(size=18, echo=5), HOST, "udp", 0.0)
    again = fw.handle_command(cmd(size=18, echo=5), HOST, "udp", 0.001)  # a resend
    assert again.data == first.data  # the same sample, same seq: the host keeps one
    assert fw.counters.duplicate == 1
    assert fw.handle_command(cmd(size=18, echo=4), HOST, "udp", 0.002) is None
    assert fw.counters.late == 1
    assert fw.handle_command(cmd(size=18, echo=6), HOST, "udp", 0.003) is not None


def test_sequence_numbers_increase_and_wrap():
    _board, fw = make(rx_bytes=10)
    fw._seq = 65534
    seqs = [
        SAMPLE_LAYOUTS[10].unpack(fw.handle_command(cmd(), HOST, "udp", i * 1e-3).data)[4]
        for i in range(3)
    ]
    assert seqs == [65534, 65535, 0]


def test_stream_mode_sends_at_the_configured_rate():
    _board, fw = make()
    s = greeted(fw)
    fw.handle_request(Claim(), s, 0.0)
    fw.handle_request(Configure(mode="stream", stream_rate_hz=500.0), s, 0.0)
    assert fw.handle_command(cmd(), HOST, "udp", 0.0) is None  # no lock-step reply
    t, sent = 0.0, 0
    while t < 1.0:
        if fw.stream_sample(t) is not None:
            sent += 1
        t += 1e-4
    assert 495 <= sent <= 505


def test_netburner_profile_fits_table3_and_holds_each_reply_by_the_line():
    udp = PROFILES["netburner-2010"].udp
    assert udp.a_s == pytest.approx(704e-6, rel=0.01)
    assert udp.b_s_per_byte == pytest.approx(6.4e-6, rel=0.01)
    for (rx, tx), hz in TABLE3_UDP_LINUX_HZ.items():
        assert 1.0 / udp.period_s(rx + tx) == pytest.approx(hz, rel=0.016)
    tcp = PROFILES["netburner-2010"].tcp
    assert tcp.period_s(24) - udp.period_s(24) == pytest.approx(400e-6, abs=60e-6)
    # the box answers each command the line's value after it arrived, however the host runs
    # (tests/emulator/test_timing_model.py has the open-loop model itself)
    board = FakeBoard()
    fw = BoxFirmware(board, FirmwareConfig(), profile="netburner-2010")
    t = 0.0
    for share in (20e-6, 800e-6, 150e-6, 3e-3):
        reply = fw.handle_command(cmd(), HOST, "udp", t)
        assert reply.send_at - t == pytest.approx(udp.hold_s(8 + 16), abs=1e-12)
        t = reply.send_at + share


def test_a_loop_echoing_each_sample_has_no_duplicates():
    _board, fw = make(tx_bytes=18, rx_bytes=10)
    echo = 0  # a host's first command echoes nothing in particular
    for i in range(50):
        reply = fw.handle_command(cmd(size=18, echo=echo), HOST, "udp", i * 1e-3)
        echo = SAMPLE_LAYOUTS[10].unpack(reply.data)[4]
    assert fw.counters.duplicate == 0 and fw.counters.late == 0
    assert fw.counters.samples_sent == 50


# ---- the packet handler under arbitrary input, with the real board -------------------------

_REAL = {}


def _real_firmware(tx: int) -> BoxFirmware:
    if tx not in _REAL:
        board = Board("spbs", "idle", start_s=0.0)
        _REAL[tx] = BoxFirmware(board, FirmwareConfig(rx_bytes=24, tx_bytes=tx), start_time=0.0)
    return _REAL[tx]


_volts = st.floats(allow_nan=True, allow_infinity=True, width=32)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from([16, 24]),
    st.lists(
        st.one_of(
            st.binary(max_size=40),  # arbitrary bytes, mostly the wrong size
            st.tuples(_volts, _volts, _volts, _volts),  # arbitrary command values
        ),
        max_size=8,
    ),
)
def test_no_input_escapes_or_exceeds_the_current_limit(tx, packets):
    fw = _real_firmware(tx)
    board = fw.board
    t = board.time_s or 0.0
    for p in packets:
        t += 1e-3
        if isinstance(p, tuple):
            # echo the last sample, as a host does, so that the values are applied
            echo = max(fw._last_seq_sent, 0)
            data = CONTROL_LAYOUTS[tx].encode(MotorCommand(p, echo_seq=echo))
        else:
            data = p
        fw.handle_command(data, HOST, "udp", t)  # never raises
        board.advance(t)
        for current, limit in zip(board.output_current_a, board.current_limit_a, strict=True):
            assert math.isfinite(current) and abs(current) <= limit + 1e-12
        if fw.fault is not None:  # leave faults the no-step way, as a raw host would
            zero = MotorCommand((0.0,) * 4, echo_seq=max(fw._last_seq_sent, 0))
            fw.handle_command(CONTROL_LAYOUTS[tx].encode(zero), HOST, "udp", t)


# ---- hello_reply's device, and the start-up settings a released box returns to -------------


def test_hello_reply_names_the_device():
    s = Session("127.0.0.1:1")
    assert BoxFirmware(FakeBoard()).handle_request(Hello(), s, 0.0).device is None
    fw = BoxFirmware(FakeBoard(), device_name="twin_pantograph")
    assert fw.handle_request(Hello(), s, 0.0).device == "twin_pantograph"
    real = BoxFirmware(Board("planar3", "idle", start_s=0.0))
    assert real.handle_request(Hello(), Session("x"), 0.0).device == "planar3"


def _configure_everything(fw, s):
    reply = fw.handle_request(
        Configure(
            rx_bytes=64,
            tx_bytes=64,
            mode="stream",
            stream_rate_hz=250.0,
            watchdog_timeout_s=0.5,
            current_limit_a=(1.0,) * 4,
        ),
        s,
        0.0,
    )
    assert isinstance(reply, Configured) and (reply.rx_bytes, reply.tx_bytes) == (64, 64)


@pytest.mark.parametrize(("rx", "tx"), [(8, 16), (24, 18)])
def test_release_returns_to_the_startup_sizes_mode_and_limits(rx, tx):
    board, fw = make(rx_bytes=rx, tx_bytes=tx)
    startup = fw.config
    s = greeted(fw)
    assert isinstance(fw.handle_request(Claim(data_port=HOST[1]), s, 0.0), Ack)
    _configure_everything(fw, s)
    fw.handle_command(cmd((0.1, 0, 0, 0), size=64, echo=0), HOST, "udp", 0.01)
    assert isinstance(fw.handle_request(Release(), s, 0.02), Ack)
    assert fw.config == startup
    assert board.current_limit_a == (5.0,) * 4  # FakeBoard's start-up limits
    status = fw.handle_request(GetStatus(), s, 0.03)
    assert (status.rx_bytes, status.tx_bytes, status.mode) == (rx, tx, "lockstep")
    # the next host, even a raw one, finds the start-up sizes: a 64-byte command is malformed
    assert fw.handle_command(cmd(size=64), OTHER, "udp", 0.04) is None
    assert fw.counters.malformed == 1
    reply = fw.handle_command(cmd(size=tx), OTHER, "udp", 0.05)
    assert len(reply.data) == rx  # lock-step again: a reply per command


def test_owner_lost_returns_to_the_startup_sizes():
    board, fw = make()
    s = greeted(fw)
    fw.handle_request(Claim(), s, 0.0)
    _configure_everything(fw, s)
    fw.handle_command(cmd((0.2, 0, 0, 0), size=64, echo=0), HOST, "udp", 0.01)
    fw.session_closed(s, 0.02)
    assert fw.fault.code == FaultCode.OWNER_LOST
    assert fw.config == FirmwareConfig()
    assert board.current_limit_a == (5.0,) * 4
    reply = fw.handle_command(cmd(), OTHER, "udp", 0.03)
    assert len(reply.data) == 8


def test_release_restores_the_real_boards_current_limits():
    board = Board("spbs", "idle", start_s=0.0)
    fw = BoxFirmware(board, start_time=0.0)
    startup = board.current_limit_a
    s = greeted(fw)
    fw.handle_request(Claim(), s, 0.0)
    _configure_everything(fw, s)
    assert board.current_limit_a == (1.0,) * 4
    fw.handle_request(Release(), s, 0.01)
    assert board.current_limit_a == startup


def test_bad_start_up_settings_are_configuration_errors():
    with pytest.raises(ConfigurationError, match="rx_bytes 9"):
        FirmwareConfig(rx_bytes=9)
    with pytest.raises(ConfigurationError, match="stream rate"):
        FirmwareConfig(stream_rate_hz=math.nan)
    with pytest.raises(ConfigurationError, match="unknown timing profile 'fast'"):
        BoxFirmware(FakeBoard(), profile="fast")


# ---- authenticated ownership: a box with a secret ------------------------------------------

SECRET = b"lab-secret"


def make_locked(**config):
    board = FakeBoard()
    return board, BoxFirmware(board, FirmwareConfig(**config), secret=SECRET)


def hello(fw, peer="127.0.0.1:50000"):
    s = Session(peer)
    reply = fw.handle_request(Hello(), s, 0.0)
    assert isinstance(reply, HelloReply)
    return s, reply


def test_without_a_secret_hello_has_no_nonce_and_claims_need_no_mac():
    _, fw = make()
    s, reply = hello(fw)
    assert reply.nonce is None and s.nonce is None
    assert isinstance(fw.handle_request(Claim(), s, 0.0), Ack)
    assert isinstance(fw.handle_request(Claim(mac="anything"), s, 0.0), Ack)  # ignored


def test_with_a_secret_every_hello_carries_a_fresh_nonce():
    _, fw = make_locked()
    s, first = hello(fw)
    again = fw.handle_request(Hello(), s, 0.0)
    other, third = hello(fw, "127.0.0.1:50001")
    nonces = {first.nonce, again.nonce, third.nonce}
    assert len(nonces) == 3 and all(len(n) == 32 for n in nonces)
    assert s.nonce == again.nonce and other.nonce == third.nonce


def test_a_claim_with_the_right_mac_owns_the_box():
    board, fw = make_locked()
    s, reply = hello(fw)
    ack = fw.handle_request(Claim(data_port=HOST[1], mac=claim_mac(SECRET, reply.nonce)), s, 0.0)
    assert isinstance(ack, Ack)
    assert fw.handle_request(GetStatus(), s, 0.0).owner == s.peer
    assert fw.handle_command(cmd((0.3, 0, 0, 0)), HOST, "udp", 0.001) is not None
    assert board.applied[-1] == pytest.approx((0.3, 0, 0, 0))


@pytest.mark.parametrize(
    "mac",
    [None, "", "00" * 32, claim_mac(b"other", "00" * 16), "x" * 5000],
    ids=["none", "empty", "zeros", "other-secret", "long"],
)
def test_a_claim_without_a_valid_mac_is_not_authorized_and_changes_nothing(mac):
    board, fw = make_locked()
    owner, reply = hello(fw, "127.0.0.1:1")
    good = claim_mac(SECRET, reply.nonce)
    assert isinstance(fw.handle_request(Claim(data_port=HOST[1], mac=good), owner, 0.0), Ack)
    fw.handle_request(Configure(rx_bytes=24, tx_bytes=24, current_limit_a=(2.0,) * 4), owner, 0)
    fw.handle_command(cmd((0.4, 0, 0, 0), size=24, echo=0), HOST, "udp", 0.001)
    before = (fw.handle_request(GetStatus(), owner, 0.002), tuple(board.output_current_a))
    intruder, _ = hello(fw, "10.0.0.9:2")
    refused = fw.handle_request(Claim(data_port=OTHER[1], mac=mac), intruder, 0.003)
    assert isinstance(refused, ErrorReply) and refused.code == ErrorCode.NOT_AUTHORIZED
    assert "not authorized" in refused.message and "\n" not in refused.message
    after = fw.handle_request(GetStatus(), owner, 0.004)
    assert (after.owner, after.rx_bytes, after.tx_bytes, after.mode) == (
        before[0].owner,
        24,
        24,
        "lockstep",
    )
    assert tuple(board.output_current_a) == before[1] != (0.0,) * 4
    assert board.current_limit_a == (2.0,) * 4 and fw.fault is None
    assert after.management["not_authorized"] == 1
    # the intruder's data is foreign, its owner-only requests are refused
    assert fw.handle_command(cmd((1.0,) * 4, size=24, echo=0), OTHER, "udp", 0.005) is None
    assert fw.handle_request(Release(), intruder, 0.006).code == ErrorCode.NOT_OWNER
    assert board.applied[-1] == pytest.approx((0.4, 0, 0, 0))


def test_a_mac_of_an_older_nonce_is_refused():
    _, fw = make_locked()
    s, first = hello(fw)
    fw.handle_request(Hello(), s, 0.0)  # a new hello: a new nonce
    reply = fw.handle_request(Claim(mac=claim_mac(SECRET, first.nonce)), s, 0.0)
    assert reply.code == ErrorCode.NOT_AUTHORIZED
    other, _ = hello(fw, "127.0.0.1:2")  # nor may one session use another's
    assert fw.handle_request(Claim(mac=claim_mac(SECRET, s.nonce)), other, 0.0).code == (
        ErrorCode.NOT_AUTHORIZED
    )


def test_a_box_with_a_secret_obeys_no_data_sender_before_an_authorised_claim():
    board, fw = make_locked()
    for i, sender in enumerate((HOST, OTHER, HOST)):
        assert fw.handle_command(cmd((0.5, 0.5, 0, 0)), sender, "udp", i * 1e-3) is None
    assert fw.counters.foreign == 3 and fw.counters.valid == 0
    assert board.applied == [] and board.output_current_a == (0.0,) * 4
    s, reply = hello(fw)
    assert fw.handle_request(GetStatus(), s, 0.0).owner is None
    assert isinstance(fw.handle_request(Claim(mac=claim_mac(SECRET, reply.nonce)), s, 0.0), Ack)
    assert fw.handle_command(cmd((0.5, 0, 0, 0)), HOST, "udp", 0.01) is not None
    # released (or its connection lost), the box is locked again
    fw.handle_request(Release(), s, 0.02)
    assert fw.handle_request(GetStatus(), s, 0.03).owner is None
    assert fw.handle_command(cmd((0.5, 0, 0, 0)), HOST, "udp", 0.04) is None
    assert board.output_current_a == (0.0,) * 4
    s2, reply = hello(fw, "127.0.0.1:3")
    assert isinstance(fw.handle_request(Claim(mac=claim_mac(SECRET, reply.nonce)), s2, 0.05), Ack)
    fw.session_closed(s2, 0.06)
    assert fw.handle_command(cmd((0.5, 0, 0, 0)), HOST, "udp", 0.07) is None


def test_status_reports_the_management_counters():
    _, fw = make()
    status = fw.handle_request(GetStatus(), greeted(fw), 0.0)
    assert list(status.management) == list(MGMT_COUNTER_NAMES)
    assert set(status.management.values()) == {0}
    assert list(status.counters) == list(COUNTER_NAMES)


def test_a_secret_must_be_a_real_one():
    for bad in (b"", b"  \n", 5):
        with pytest.raises(ConfigurationError):
            BoxFirmware(FakeBoard(), secret=bad)  # type: ignore[arg-type]
    assert BoxFirmware(FakeBoard(), secret=" k\n").secret == b"k"
