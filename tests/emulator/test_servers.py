"""The emulator on real sockets at port 0: UDP and TCP lock-step, malformed and foreign
packets dropped and counted, NaN zeroing the outputs with its cause in the status."""

from __future__ import annotations

import asyncio
import errno
import math
import socket

import pytest

from das_emulator.board import Board
from das_emulator.firmware import BoxFirmware, FirmwareConfig
from das_emulator.servers import (
    DEFAULT_MAX_MGMT_CONNECTIONS,
    DEFAULT_MGMT_IDLE_TIMEOUT_S,
    AddressError,
    BindError,
    BoxEmulator,
    bind_error,
    check_mgmt_limits,
    clock,
)
from host.management_client import ManagementClient
from protocol.codes import ErrorCode, FaultCode
from protocol.errors import ConfigurationError, HapticError, RemoteError
from protocol.framing import LENGTH_PREFIX, frame_body
from protocol.layouts import CONTROL_LAYOUTS, SAMPLE_LAYOUTS, MotorCommand
from protocol.management import GetStatus, Hello, MessageReader, encode_message
from runtime.options import check_port

pytestmark = pytest.mark.integration


@pytest.fixture
async def box():
    board = Board("spbs", "idle", start_s=clock())
    firmware = BoxFirmware(board, FirmwareConfig(), start_time=clock())
    emulator = BoxEmulator(firmware)
    await emulator.start("127.0.0.1", 0, 0)
    yield emulator
    await emulator.close()


def command(volts=(0.0, 0.0, 0.0, 0.0), size=16):
    return CONTROL_LAYOUTS[size].encode(MotorCommand(tuple(volts)))


def udp_socket():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


async def udp_exchange(sock, data, addr, timeout=1.0):
    loop = asyncio.get_running_loop()
    await loop.sock_sendto(sock, data, addr)
    return await asyncio.wait_for(loop.sock_recv(sock, 2048), timeout)


async def test_udp_lockstep(box):
    ep = box.endpoints
    sock = udp_socket()
    try:
        for _ in range(20):
            reply = await udp_exchange(sock, command(), (ep.host, ep.data_port))
            assert len(reply) == 8
            SAMPLE_LAYOUTS[8].unpack(reply)
        assert box.firmware.counters.valid == 20
        assert box.firmware.counters.samples_sent == 20
    finally:
        sock.close()


async def test_tcp_lockstep_with_split_frames(box):
    ep = box.endpoints
    reader, writer = await asyncio.open_connection(ep.host, ep.data_port)
    try:
        for i in range(10):
            data = command((0.01 * i, 0, 0, 0))
            writer.write(data[:5])  # a frame split across segments
            await writer.drain()
            writer.write(data[5:])
            reply = await asyncio.wait_for(reader.readexactly(8), 1.0)
            SAMPLE_LAYOUTS[8].unpack(reply)
        assert box.firmware.counters.valid == 10
    finally:
        writer.close()


async def test_malformed_and_foreign_are_dropped_and_counted(box):
    ep = box.endpoints
    owner, other = udp_socket(), udp_socket()
    loop = asyncio.get_running_loop()
    try:
        await udp_exchange(owner, command(), (ep.host, ep.data_port))  # raw box: first owns
        for bad in (b"", b"\x01" * 7, b"\x01" * 17, b"garbage!" * 9):
            await loop.sock_sendto(owner, bad, (ep.host, ep.data_port))
        await loop.sock_sendto(other, command((1.0, 1.0, 1.0, 1.0)), (ep.host, ep.data_port))
        await asyncio.sleep(0.1)
        counters = box.firmware.counters
        assert counters.malformed == 4 and counters.foreign == 1
        assert box.firmware.board.output_current_a == (0.0,) * 4
        # the owner's loop goes on
        assert len(await udp_exchange(owner, command(), (ep.host, ep.data_port))) == 8
    finally:
        owner.close()
        other.close()


async def test_nan_zeroes_outputs_and_status_says_why(box):
    ep = box.endpoints
    sock = udp_socket()
    try:
        await udp_exchange(sock, command((0.5, 0.5, 0, 0)), (ep.host, ep.data_port))
        assert max(abs(i) for i in box.firmware.board.output_current_a) > 0.5
        await udp_exchange(sock, command((0.5, math.nan, 0, 0)), (ep.host, ep.data_port))
        async with await ManagementClient.connect(ep.host, ep.mgmt_port) as mc:
            await mc.hello()
            status = await mc.status()
        assert status.fault is not None
        assert status.fault.code == FaultCode.INVALID_COMMAND
        assert "channel 1" in status.fault.cause
        assert status.output_current_a == (0.0, 0.0, 0.0, 0.0)
    finally:
        sock.close()


async def test_management_claim_configure_and_errors(box):
    ep = box.endpoints
    async with await ManagementClient.connect(ep.host, ep.mgmt_port) as a:
        await a.hello()
        async with await ManagementClient.connect(ep.host, ep.mgmt_port) as b:
            await b.hello()
            await a.claim(data_port=50000)
            with pytest.raises(RemoteError) as info:
                await b.claim()
            assert info.value.code == ErrorCode.ALREADY_OWNED
            configured = await a.configure(rx_bytes=24, tx_bytes=24)
            assert configured.rx_bytes == 24
            with pytest.raises(RemoteError) as info:
                await b.configure(rx_bytes=10)
            assert info.value.code == ErrorCode.NOT_OWNER
            adc = await a.read_adc()
            assert len(adc.codes) == 8
        await a.release()


async def test_oversized_management_frame_closes_the_connection(box):
    ep = box.endpoints
    reader, writer = await asyncio.open_connection(ep.host, ep.mgmt_port)
    writer.write(LENGTH_PREFIX.pack(10_000_000))
    await writer.drain()
    data = await asyncio.wait_for(reader.read(), 2.0)  # the error frame, then EOF
    assert b"exceeds" in data
    writer.close()
    [env] = MessageReader().feed(data)
    assert env.id == 0 and env.message.code == ErrorCode.FRAME_TOO_LARGE
    assert box.firmware.mgmt_counters.too_large == 1
    assert box.firmware.mgmt_counters.truncated == 0  # closed by the box, not cut short


async def test_busy_poll_udp_path_answers_and_counts():
    board = Board("spbs", "idle", start_s=clock())
    firmware = BoxFirmware(board, FirmwareConfig(), start_time=clock())
    emulator = BoxEmulator(firmware, busy_poll=True)
    ep = await emulator.start("127.0.0.1", 0, 0)
    sock = udp_socket()
    try:
        for _ in range(20):
            reply = await udp_exchange(sock, command(), (ep.host, ep.data_port))
            assert len(reply) == 8
        await asyncio.get_running_loop().sock_sendto(sock, b"bad", (ep.host, ep.data_port))
        async with await ManagementClient.connect(ep.host, ep.mgmt_port) as mc:
            await mc.hello()
            for _ in range(100):  # the spinning thread counts it when it gets the GIL
                status = await mc.status()
                if status.counters["malformed"]:
                    break
                await asyncio.sleep(0.01)
        assert status.counters["valid"] == 20 and status.counters["malformed"] == 1
    finally:
        sock.close()
        await emulator.close()


def test_busy_poll_path_survives_a_reply_the_kernel_refuses():
    """A firewall dropping the box's outgoing datagrams (iptables OUTPUT DROP) makes sendto
    fail with EPERM: that reply is lost, as on a wire, and the spinning path goes on serving
    (it used to end its thread, and the box fell silent for good)."""
    board = Board("spbs", "idle", start_s=clock())
    firmware = BoxFirmware(board, FirmwareConfig(), start_time=clock())
    emulator = BoxEmulator(firmware, busy_poll=True)
    peer = ("127.0.0.1", 40000)

    class RefusingOnce:
        def __init__(self):
            self.incoming, self.sent, self.refused = [command()] * 3, [], 0

        def recvfrom(self, _size):
            if self.incoming:
                return self.incoming.pop(0), peer
            emulator._spin_stop.set()
            raise BlockingIOError

        def sendto(self, data, addr):
            if not self.refused:
                self.refused += 1
                raise PermissionError(errno.EPERM, "Operation not permitted")
            self.sent.append((data, addr))

    sock = RefusingOnce()
    emulator._spin_udp(sock)  # returns once stopped, instead of raising
    assert sock.refused == 1 and len(sock.sent) == 2
    assert all(addr == peer and len(data) == 8 for data, addr in sock.sent)
    assert firmware.counters.valid == 3


# ---- hello_reply's device; release and owner loss restore the start-up sizes ---------------


async def test_hello_reply_names_the_device(box):
    ep = box.endpoints
    async with await ManagementClient.connect(ep.host, ep.mgmt_port) as mc:
        assert (await mc.hello()).device == "spbs"


async def test_release_returns_the_box_to_its_startup_sizes(box):
    ep = box.endpoints
    addr = (ep.host, ep.data_port)
    sock = udp_socket()
    try:
        async with await ManagementClient.connect(ep.host, ep.mgmt_port) as mc:
            await mc.hello()
            await mc.claim(data_port=sock.getsockname()[1])
            await mc.configure(rx_bytes=64, tx_bytes=64, mode="lockstep")
            assert len(await udp_exchange(sock, command(size=64), addr)) == 64
            await mc.release()
            status = await mc.status()
            assert (status.rx_bytes, status.tx_bytes, status.mode) == (8, 16, "lockstep")
        # the next host, a raw one that knows only the base sizes, is answered
        assert len(await udp_exchange(sock, command(), addr)) == 8
    finally:
        sock.close()


async def test_owner_lost_returns_the_box_to_its_startup_sizes():
    board = Board("spbs", "idle", start_s=clock())
    firmware = BoxFirmware(board, FirmwareConfig(rx_bytes=12, tx_bytes=18), start_time=clock())
    emulator = BoxEmulator(firmware)
    ep = await emulator.start("127.0.0.1", 0, 0)
    try:
        owner = await ManagementClient.connect(ep.host, ep.mgmt_port)
        await owner.hello()
        await owner.claim()
        await owner.configure(rx_bytes=64, tx_bytes=64)
        await owner.close()  # the owner's connection drops
        async with await ManagementClient.connect(ep.host, ep.mgmt_port) as mc:
            await mc.hello()
            for _ in range(200):  # until the box has seen the connection close
                status = await mc.status()
                if status.owner is None:
                    break
                await asyncio.sleep(0.01)
            assert (status.rx_bytes, status.tx_bytes) == (12, 18)
        # over TCP too, a raw host at the start-up sizes is answered
        reader, writer = await asyncio.open_connection(ep.host, ep.data_port)
        try:
            writer.write(command(size=18))
            assert len(await asyncio.wait_for(reader.readexactly(12), 2.0)) == 12
        finally:
            writer.close()
    finally:
        await emulator.close()


# ---- ports and bind failures: one line naming the address ----------------------------------


def new_emulator(**kwargs) -> BoxEmulator:
    board = Board("spbs", "idle", start_s=clock())
    return BoxEmulator(BoxFirmware(board, FirmwareConfig(), start_time=clock()), **kwargs)


def test_check_port():
    """The servers' check (``runtime.options.check_port`` with 0 allowed: any free port)."""
    assert check_port(0, "data port", allow_zero=True) == 0
    assert check_port(65535, "data port", allow_zero=True) == 65535
    for bad in (-3, 65536, 70000, True, 5005.0, "5005"):
        with pytest.raises(ConfigurationError, match=r"is not a port number \(0\.\.65535"):
            check_port(bad, "data port", allow_zero=True)


@pytest.mark.parametrize(
    ("port", "mgmt_port", "words"),
    [
        (70000, None, "data port 70000 is not a port number"),
        (-3, 0, "data port -3 is not a port number"),
        (0, 70000, "management port 70000 is not a port number"),
        (0, -1, "management port -1 is not a port number"),
        (65535, None, "leaves no port \\+ 1 for management"),
        (5005, 5005, "must differ from the data port"),
    ],
)
async def test_ports_out_of_range_are_configuration_errors(port, mgmt_port, words):
    emulator = new_emulator()
    with pytest.raises(ConfigurationError, match=words):
        await emulator.start("127.0.0.1", port, mgmt_port)
    assert emulator.endpoints is None


def _free_port_taken(kind: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    if kind == socket.SOCK_STREAM:
        s.listen()
    return s


@pytest.mark.parametrize("busy_poll", [False, True])
@pytest.mark.parametrize("kind", [socket.SOCK_DGRAM, socket.SOCK_STREAM])
async def test_a_data_port_in_use_is_a_bind_error_naming_it(kind, busy_poll):
    taken = _free_port_taken(kind)
    port = taken.getsockname()[1]
    try:
        with pytest.raises(BindError) as info:
            await new_emulator(busy_poll=busy_poll).start("127.0.0.1", port, 0)
        message = str(info.value)
        assert not isinstance(info.value, ConfigurationError)  # exit 1: the port is busy
        assert f"127.0.0.1:{port}" in message and "in use" in message
        assert "data port" in message and "\n" not in message
    finally:
        taken.close()
    # nothing was left bound by the failed start
    emulator = new_emulator(busy_poll=busy_poll)
    ep = await emulator.start("127.0.0.1", port, 0)
    assert ep.data_port == port
    await emulator.close()


async def test_a_management_port_in_use_is_a_bind_error_naming_it():
    taken = _free_port_taken(socket.SOCK_STREAM)
    port = taken.getsockname()[1]
    try:
        with pytest.raises(BindError, match=f"management port \\(tcp 127.0.0.1:{port}\\)"):
            await new_emulator().start("127.0.0.1", 0, port)
    finally:
        taken.close()


@pytest.mark.parametrize("busy_poll", [False, True])
@pytest.mark.parametrize(
    ("host", "words"),
    [("192.0.2.1", "not an address of this machine"), ("host.invalid", "unknown host")],
)
async def test_an_address_that_cannot_be_bound_is_a_configuration_error(host, words, busy_poll):
    with pytest.raises(AddressError, match=words) as info:
        await new_emulator(busy_poll=busy_poll).start(host, 0, 0)
    assert isinstance(info.value, ConfigurationError)  # exit 2: change the argument
    assert host in str(info.value) and "\n" not in str(info.value)


def test_bind_error_reads_the_errno_an_event_loop_wraps():
    wrapped = OSError("could not bind to local_addr ('127.0.0.1', 5005)")
    wrapped.__cause__ = OSError(errno.EADDRINUSE, "Address already in use")
    err = bind_error(wrapped, "data", "udp", "127.0.0.1", 5005)
    assert type(err) is BindError
    assert str(err).startswith("cannot bind the data port (udp 127.0.0.1:5005): address already")
    err = bind_error(OSError(errno.EADDRNOTAVAIL, "x"), "management", "tcp", "::2", 5006)
    assert isinstance(err, AddressError) and "(tcp [::2]:5006)" in str(err)
    err = bind_error(OSError(errno.EACCES, "x"), "data", "tcp", "127.0.0.1", 80)
    assert isinstance(err, ConfigurationError) and "permission denied" in str(err)


# ---- the management server's bounds: connection count, idle timeout, counters --------------


def test_management_limits_are_checked():
    assert check_mgmt_limits(DEFAULT_MAX_MGMT_CONNECTIONS, DEFAULT_MGMT_IDLE_TIMEOUT_S) == (8, 30.0)
    assert check_mgmt_limits(1, 0.05) == (1, 0.05)
    for n, t in [(0, 1.0), (-1, 1.0), (2.5, 1.0), (True, 1.0), (8, 0), (8, -1), (8, math.nan),
                 (8, math.inf), (8, "x"), (8, True)]:  # fmt: skip
        with pytest.raises(ConfigurationError, match="management"):
            check_mgmt_limits(n, t)
    with pytest.raises(ConfigurationError):
        new_emulator(max_mgmt_connections=0)


async def _wait_for(predicate, timeout_s=5.0):
    deadline = clock() + timeout_s
    while not predicate():
        assert clock() < deadline, "condition not reached"
        await asyncio.sleep(0.01)


async def test_connections_beyond_the_maximum_are_refused_at_once_and_counted():
    emulator = new_emulator(max_mgmt_connections=2)
    ep = await emulator.start("127.0.0.1", 0, 0)
    counters = emulator.firmware.mgmt_counters
    try:
        async with await ManagementClient.connect(ep.host, ep.mgmt_port) as a:
            await a.hello()
            b = await ManagementClient.connect(ep.host, ep.mgmt_port)
            await b.hello()
            reader, writer = await asyncio.open_connection(ep.host, ep.mgmt_port)
            data = await asyncio.wait_for(reader.read(), 2.0)  # the reason, then EOF at once
            writer.close()
            [env] = MessageReader().feed(data)
            assert env.id == 0 and env.message.code == ErrorCode.TOO_MANY_CONNECTIONS
            assert "maximum of 2" in env.message.message
            # a client that connects to a full box gets that one line as its error
            c = await ManagementClient.connect(ep.host, ep.mgmt_port)
            with pytest.raises(RemoteError, match="maximum of 2 management") as info:
                await c.hello()
            assert info.value.code == ErrorCode.TOO_MANY_CONNECTIONS
            await c.close()
            status = await a.status()
            assert status.management["refused"] == 2 and status.management["open"] == 2
            assert status.management["accepted"] == 2
            await b.close()
            await _wait_for(lambda: counters.open == 1)
            async with await ManagementClient.connect(ep.host, ep.mgmt_port) as d:
                await d.hello()  # a slot is free again
        await _wait_for(lambda: counters.open == 0)
    finally:
        await emulator.close()


async def test_idle_connections_are_closed_but_never_the_owners():
    emulator = new_emulator(mgmt_idle_timeout_s=0.2)
    ep = await emulator.start("127.0.0.1", 0, 0)
    counters = emulator.firmware.mgmt_counters
    try:
        owner = await ManagementClient.connect(ep.host, ep.mgmt_port)
        await owner.hello()
        await owner.claim()
        idle = await ManagementClient.connect(ep.host, ep.mgmt_port)
        await idle.hello()
        reader, writer = await asyncio.open_connection(ep.host, ep.mgmt_port)
        writer.write(encode_message(Hello(), 1)[:5])  # half a frame, then silence
        data = await asyncio.wait_for(reader.read(), 3.0)
        [env] = MessageReader().feed(data)
        assert env.id == 0 and env.message.code == ErrorCode.TIMEOUT
        assert "no complete request for 0.2 s" in env.message.message
        writer.close()
        with pytest.raises(HapticError, match=r"closed the connection|no complete request"):
            await idle.status()
        await idle.close()
        await asyncio.sleep(0.5)  # well past the timeout: the owner is still served
        status = await owner.status()
        assert status.owner is not None and status.management["idle_closed"] == 2
        assert counters.truncated == 0  # closed by the box, not cut short by the peer
        await owner.close()
    finally:
        await emulator.close()


async def test_a_peer_that_stops_mid_frame_is_counted_and_changes_nothing(box):
    ep = box.endpoints
    frame = encode_message(GetStatus(), 3)
    for cut in (1, 3, 4, len(frame) - 1):
        _reader, writer = await asyncio.open_connection(ep.host, ep.mgmt_port)
        writer.write(frame[:cut])
        await writer.drain()
        writer.close()
        await writer.wait_closed()
    counters = box.firmware.mgmt_counters
    await _wait_for(lambda: counters.truncated == 4 and counters.open == 0)
    async with await ManagementClient.connect(ep.host, ep.mgmt_port) as mc:
        await mc.hello()
        status = await mc.status()
    assert status.management["truncated"] == 4 and status.owner is None
    assert status.counters["malformed"] == 0


async def test_bad_management_frames_are_counted_apart_from_the_data_port(box):
    ep = box.endpoints
    reader, writer = await asyncio.open_connection(ep.host, ep.mgmt_port)
    try:
        writer.write(frame_body(b"\xc1") + frame_body(b"\x93\x01\x02\x03"))
        writer.write(encode_message(Hello(), 7) + encode_message(GetStatus(), 8))
        messages = MessageReader()
        got = []
        while len(got) < 4:
            got += messages.feed(await asyncio.wait_for(reader.read(65536), 2.0))
        assert [e.id for e in got] == [0, 0, 7, 8]
        assert got[0].message.code == ErrorCode.BAD_MESSAGE
        status = got[3].message
        assert status.management["malformed"] == 2 and status.counters["malformed"] == 0
    finally:
        writer.close()
