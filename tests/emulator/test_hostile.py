"""Hostile input to the box: its packet handler with the real board (random bytes, every
wrong size, NaN and huge commands, interleaved with any management request, with and without
a secret: no output current above its limit, ever, and every packet counted once), and its
management server over real sockets (random bytes, frames split at every byte boundary,
oversized frames, hostile values, peers that stop mid-frame, do not read, or hold many idle
connections: the box keeps serving its owner and its counters say what happened)."""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import threading
import time

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from das_emulator.board import Board
from das_emulator.firmware import BoxFirmware, FirmwareConfig, Session
from das_emulator.servers import BoxEmulator, clock
from protocol.codes import ErrorCode
from protocol.framing import LENGTH_PREFIX, MAX_FRAME_BYTES, LengthPrefixedReassembler
from protocol.layouts import CONTROL_LAYOUTS, CONTROL_SIZES, MotorCommand
from protocol.management import (
    Claim,
    ClearFault,
    Configure,
    Configured,
    ErrorReply,
    GetStatus,
    Hello,
    MessageReader,
    ReadAdc,
    Release,
    ResetCounters,
    Response,
    Stop,
    claim_mac,
    decode_body,
    encode_message,
)

SECRET = b"hostile-test-secret"
HOST = ("127.0.0.1", 40000)
OTHER = ("10.0.0.66", 40001)
HOSTILE_FLOATS = st.one_of(
    st.floats(width=32),  # NaN, infinities, subnormals, the float32 extremes
    st.sampled_from([math.nan, math.inf, -math.inf, 3.4028234663852886e38, -1e30, 1e-40]),
)

# ---- the packet handler with the real board, interleaved with management -------------------

_data = st.tuples(
    st.just("data"),
    st.sampled_from([HOST, OTHER]),
    st.one_of(st.just("right"), st.integers(0, 70)),  # the size in force, or any size
    st.one_of(
        st.tuples(HOSTILE_FLOATS, HOSTILE_FLOATS, HOSTILE_FLOATS, HOSTILE_FLOATS),
        st.tuples(*[st.floats(-3.0, 3.0, width=32)] * 4),  # what a host sends
        st.just((0.0, 0.0, 0.0, 0.0)),  # what leaves a fault
    ),
    st.sampled_from(["last", "last", "old", "random"]),  # what the command echoes
)
_host_data = st.tuples(  # what the owner's host sends: mostly applied
    st.just("data"),
    st.just(HOST),
    st.just("right"),
    st.tuples(*[st.floats(-3.0, 3.0, width=32)] * 4) | st.just((0.0, 0.0, 0.0, 0.0)),
    st.just("last"),
)
_mgmt = st.tuples(
    st.just("mgmt"),
    st.sampled_from([0, 1]),  # which session
    st.one_of(
        st.tuples(st.just("claim"), st.sampled_from(["right", "wrong", None, "other-nonce"])),
        st.tuples(
            st.just("configure"),
            st.sampled_from([None, 8, 16, 24, 64]),
            st.sampled_from([None, 16, 18, 24, 64]),
            st.sampled_from([None, "lockstep"]),
            st.one_of(st.none(), st.tuples(*[st.floats(0.01, 12.5)] * 4)),
        ),
        st.sampled_from(
            [("hello",), ("release",), ("clear",), ("stop",), ("status",), ("reset",), ("adc",)]
        ),
        st.just(("clear",)),  # leaving a fault, the no-step way, is what a host does often
    ),
)


def _request(action, session: Session, fw: BoxFirmware, other: Session):
    kind = action[0]
    if kind == "claim":
        mac = {
            "right": claim_mac(SECRET, session.nonce) if session.nonce else None,
            "wrong": claim_mac(b"not the secret", session.nonce or "00" * 16),
            "other-nonce": claim_mac(SECRET, other.nonce) if other.nonce else "00",
            None: None,
        }[action[1]]
        port = HOST[1] if session.peer.startswith("127.") else OTHER[1]
        return Claim(data_port=port, mac=mac)
    if kind == "configure":
        _, rx, tx, mode, limits = action
        return Configure(rx_bytes=rx, tx_bytes=tx, mode=mode, current_limit_a=limits)
    return {
        "hello": Hello(),
        "release": Release(),
        "clear": ClearFault(),
        "stop": Stop(),
        "status": GetStatus(),
        "reset": ResetCounters(),
        "adc": ReadAdc(),
    }[kind]


def _packet(fw: BoxFirmware, size, volts, echo: str, rnd: int) -> bytes:
    size = fw.config.tx_bytes if size == "right" else size
    if size not in CONTROL_SIZES:
        return bytes((rnd + i) & 0xFF for i in range(size))
    last = max(fw._last_seq_sent, 0)
    seq = {"last": last, "old": (last - 1) & 0xFFFF, "random": rnd & 0xFFFF}[echo]
    return CONTROL_LAYOUTS[size].encode(MotorCommand(volts, echo_seq=seq))


def _check_currents(board) -> None:
    for current, limit in zip(board.output_current_a, board.current_limit_a, strict=True):
        assert math.isfinite(current) and abs(current) <= limit + 1e-12


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.booleans(),
    st.sampled_from(["none", "hello", "claimed"]),  # how far the first session got
    st.lists(st.one_of(_data, _host_data, _host_data, _mgmt), max_size=40),
    st.integers(0, 2**16),
)
def test_the_packet_handler_never_exceeds_a_limit_and_counts_every_packet(
    with_secret, start, actions, rnd
):
    board = Board("spbs", "idle", start_s=0.0)
    fw = BoxFirmware(
        board, FirmwareConfig(rx_bytes=24, tx_bytes=24), secret=SECRET if with_secret else None
    )
    sessions = [Session("127.0.0.1:1"), Session("10.0.0.66:2")]
    authorised = False  # has a claim carried the right MAC (with a secret)?
    applied = 0  # steps with a current flowing
    t = 0.0
    if start != "none":
        for session in sessions:
            fw.handle_request(Hello(), session, t)
    if start == "claimed":
        first = sessions[0]
        reply = fw.handle_request(_request(("claim", "right"), first, fw, first), first, t)
        assert reply.TYPE == "ack"
        authorised = True
    for action in actions:
        t += 1e-3
        if action[0] == "data":
            _, sender, size, volts, echo = action
            data = _packet(fw, size, volts, echo, rnd)
            before = fw.counters.as_dict()
            wrong_size = len(data) != fw.config.tx_bytes
            fw.handle_command(data, sender, "udp", t)  # never raises
            after = fw.counters.as_dict()
            deltas = {k: after[k] - before[k] for k in ("malformed", "foreign", "valid")}
            assert sorted(deltas.values()) == [0, 0, 1]  # counted exactly once
            assert deltas["malformed"] == int(wrong_size)
            if with_secret and not authorised:
                assert deltas["valid"] == 0  # nobody's data is obeyed on a locked box
        else:
            _, which, req = action
            session, other = sessions[which], sessions[1 - which]
            reply = fw.handle_request(_request(req, session, fw, other), session, t)
            assert isinstance(reply, Response)
            if with_secret and req[0] == "claim" and not isinstance(reply, ErrorReply):
                assert req[1] == "right"  # only the right MAC makes an owner
                authorised = True
            if isinstance(reply, ErrorReply):
                assert "\n" not in reply.message
        board.advance(t)
        fw.poll(t)
        _check_currents(board)
        applied += int(any(board.output_current_a))
        if with_secret and not authorised:
            assert board.output_current_a == (0.0,) * 4
    status = fw.status(t)
    assert status.management["not_authorized"] == fw.mgmt_counters.not_authorized
    event(f"secret={with_secret} authorised={authorised} current={applied > 0}")


# ---- the management server on real sockets, from a thread of its own -----------------------


class ThreadedBox:
    """A ``BoxEmulator`` (real board, a secret) on its own event loop in a thread, so that
    tests can use plain blocking sockets against it."""

    def __init__(self, **limits) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, name="box", daemon=True)
        self.thread.start()
        board = Board("spbs", "idle", start_s=clock())
        firmware = BoxFirmware(
            board, FirmwareConfig(watchdog_timeout_s=10.0), start_time=clock(), secret=SECRET
        )
        self.emulator = BoxEmulator(firmware, **limits)
        self.ep = self.call(self.emulator.start("127.0.0.1", 0, 0))

    def call(self, coro, timeout_s: float = 10.0):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout_s)

    def counters(self) -> dict[str, int]:
        async def read():
            return self.emulator.firmware.mgmt_counters.as_dict()

        return self.call(read())

    def wait_for(self, predicate, timeout_s: float = 5.0) -> dict[str, int]:
        deadline = time.monotonic() + timeout_s
        while True:
            c = self.counters()
            if predicate(c):
                return c
            assert time.monotonic() < deadline, f"counters never got there: {c}"
            time.sleep(0.005)

    def close(self) -> None:
        self.call(self.emulator.close())
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5.0)
        self.loop.close()


class Client:
    """A blocking management client."""

    def __init__(self, ep, timeout_s: float = 2.0) -> None:
        self.sock = socket.create_connection((ep.host, ep.mgmt_port), timeout=timeout_s)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.messages = MessageReader()
        self.pending: list = []
        self.ids = iter(range(1, 1 << 30))

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def next(self):
        while not self.pending:
            data = self.sock.recv(65536)
            if not data:
                raise EOFError("the box closed the connection")
            self.pending += self.messages.feed(data)
        return self.pending.pop(0)

    def request(self, message):
        msg_id = next(self.ids)
        self.send(encode_message(message, msg_id))
        env = self.next()
        assert env.id == msg_id, env
        return env.message

    def read_to_end(self) -> bytes:
        chunks = []
        with contextlib.suppress(ConnectionResetError):
            while data := self.sock.recv(65536):
                chunks.append(data)
        return b"".join(chunks)

    def close(self) -> None:
        self.sock.close()


def owner_of(box: ThreadedBox) -> tuple[Client, socket.socket]:
    """A client that owns the box (claimed with the secret) and its data socket."""
    data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    data.bind(("127.0.0.1", 0))
    data.settimeout(2.0)
    owner = Client(box.ep)
    nonce = owner.request(Hello()).nonce
    ack = owner.request(Claim(data_port=data.getsockname()[1], mac=claim_mac(SECRET, nonce)))
    assert ack.TYPE == "ack", ack
    return owner, data


def exchange(box: ThreadedBox, data: socket.socket, volts=(0.0, 0.0, 0.0, 0.0)) -> bytes:
    data.sendto(
        CONTROL_LAYOUTS[16].encode(MotorCommand(tuple(volts))), (box.ep.host, box.ep.data_port)
    )
    return data.recv(128)


@pytest.fixture(scope="module")
def served():
    """A box with a secret and its owner (connected throughout): what must keep working."""
    box = ThreadedBox(max_mgmt_connections=8)
    owner, data = owner_of(box)
    yield box, owner, data
    owner.close()
    data.close()
    box.close()


def _owner_still_served(box, owner, data) -> None:
    status = owner.request(GetStatus())
    assert status.owner is not None and status.fault is None
    assert len(exchange(box, data)) == 8
    for current, limit in zip(
        box.emulator.firmware.board.output_current_a,
        box.emulator.firmware.board.current_limit_a,
        strict=True,
    ):
        assert math.isfinite(current) and abs(current) <= limit


def _expected(stream: bytes) -> tuple[int, int, bool]:
    """What the box must count for ``stream`` (then closed): malformed bodies, whether a
    frame was too large, and whether the stream ends mid-frame."""
    frames = LengthPrefixedReassembler()
    malformed, too_large = 0, False
    for i in range(len(stream)):
        try:
            bodies = frames.feed(stream[i : i + 1])
        except Exception:
            too_large = True
            break
        for body in bodies:
            try:
                decode_body(body)
            except Exception:
                malformed += 1
    return malformed, too_large, (not too_large and frames.pending > 0)


@pytest.mark.integration
@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(st.lists(st.binary(min_size=1, max_size=120), min_size=1, max_size=5))
def test_random_bytes_on_the_management_port(served, chunks):
    box, owner, data = served
    before = box.wait_for(lambda c: c["open"] == 1)
    hostile = Client(box.ep)
    for chunk in chunks:
        with contextlib.suppress(OSError):  # the box may have closed it already
            hostile.send(chunk)
    hostile.close()
    after = box.wait_for(lambda c: c["open"] == 1 and c["accepted"] == before["accepted"] + 1)
    malformed, too_large, truncated = _expected(b"".join(chunks))
    delta = {k: after[k] - before[k] for k in after}
    assert delta["too_large"] == int(too_large)
    if too_large:  # bodies read with the oversized one are not answered: at most these
        assert delta["malformed"] <= malformed
    else:
        assert delta["malformed"] == malformed and delta["truncated"] == int(truncated)
    assert delta["not_authorized"] == 0 and delta["refused"] == 0
    _owner_still_served(box, owner, data)


_requests = st.lists(
    st.sampled_from(
        [
            GetStatus(),
            ReadAdc(),
            Hello(),
            Claim(mac="00" * 32),
            Configure(rx_bytes=24),
            Release(),
        ]
    ),
    min_size=1,
    max_size=8,
)


@pytest.mark.integration
@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(_requests, st.lists(st.integers(1, 40), max_size=20))
def test_requests_in_any_chunks_are_each_answered_once_in_order(served, requests, cuts):
    """Another client's requests, cut anywhere (each piece its own segment): one answer per
    request, same id, in order; its claims are refused, its owner-only requests too."""
    box, owner, data = served
    stream = [Hello(), *requests]
    raw = b"".join(encode_message(m, i + 1) for i, m in enumerate(stream))
    client = Client(box.ep)
    try:
        pos = 0
        for c in cuts:
            client.send(raw[pos : pos + c])
            pos += c
        client.send(raw[pos:])
        answers = [client.next() for _ in stream]
    finally:
        client.close()
    assert [a.id for a in answers] == list(range(1, len(stream) + 1))
    for request, answer in zip(stream, answers, strict=True):
        if isinstance(request, Claim):
            assert answer.message.code == ErrorCode.NOT_AUTHORIZED
        elif isinstance(request, Configure | Release):
            assert answer.message.code == ErrorCode.NOT_OWNER
    _owner_still_served(box, owner, data)


@pytest.mark.integration
def test_a_frame_split_at_every_byte_boundary_is_answered(served):
    box, owner, data = served
    frame = encode_message(GetStatus(), 5)
    client = Client(box.ep)
    try:
        client.request(Hello())
        for cut in range(1, len(frame)):
            client.send(frame[:cut])
            time.sleep(0.002)  # let the first piece arrive on its own
            client.send(frame[cut:])
            env = client.next()
            assert env.id == 5 and env.message.TYPE == "status_reply"
    finally:
        client.close()
    _owner_still_served(box, owner, data)


@pytest.mark.integration
@settings(
    max_examples=20,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(st.integers(MAX_FRAME_BYTES + 1, 2**32 - 1), st.binary(max_size=64))
def test_an_oversized_frame_is_refused_and_its_connection_closed(served, length, tail):
    box, owner, data = served
    before = box.wait_for(lambda c: c["open"] == 1)
    client = Client(box.ep)
    try:
        client.send(LENGTH_PREFIX.pack(length) + tail)
        [env] = MessageReader().feed(client.read_to_end())  # the reason, then EOF
    finally:
        client.close()
    assert env.id == 0 and env.message.code == ErrorCode.FRAME_TOO_LARGE
    after = box.wait_for(lambda c: c["open"] == 1)
    assert after["too_large"] == before["too_large"] + 1
    assert after["truncated"] == before["truncated"]
    _owner_still_served(box, owner, data)


_hostile_value = st.sampled_from(
    [math.nan, math.inf, -math.inf, 1e308, -1e308, 2**64 - 1, -(2**63), 0, -1, "", None, [], {}]
)


@pytest.mark.integration
@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    st.dictionaries(
        st.sampled_from(["rx_bytes", "tx_bytes", "mode", "stream_rate_hz", "watchdog_timeout_s"]),
        _hostile_value,
    ),
    st.one_of(_hostile_value, st.lists(HOSTILE_FLOATS, min_size=4, max_size=4)),
)
def test_nan_and_huge_values_from_the_owner_change_nothing_they_should_not(served, fields, limits):
    """The owner's own configure with hostile values: refused (with its id) or applied in
    range; the limits stay finite, positive and within the amplifier's rating."""
    import msgpack

    box, owner, data = served
    body = msgpack.packb(
        {"type": "configure", "id": 41, **fields, "current_limit_a": limits}, use_bin_type=True
    )
    owner.send(LENGTH_PREFIX.pack(len(body)) + body)
    env = owner.next()
    assert env.id == 41
    assert isinstance(env.message, Configured | ErrorReply)
    if isinstance(env.message, ErrorReply):
        assert env.message.code in (ErrorCode.BAD_VALUE, ErrorCode.BAD_MESSAGE)
    board = box.emulator.firmware.board
    assert all(math.isfinite(x) and 0 < x <= 12.5 for x in board.current_limit_a)
    owner.request(Configure(rx_bytes=8, tx_bytes=16))  # back to what exchange() speaks
    _owner_still_served(box, owner, data)


@pytest.mark.integration
def test_a_client_that_stops_mid_frame_is_counted(served):
    box, owner, data = served
    frame = encode_message(GetStatus(), 9)
    for cut in range(1, len(frame)):
        before = box.wait_for(lambda c: c["open"] == 1)
        client = Client(box.ep)
        client.send(frame[:cut])
        client.close()
        box.wait_for(lambda c, b=before: c["open"] == 1 and c["truncated"] == b["truncated"] + 1)
    _owner_still_served(box, owner, data)


@pytest.mark.integration
def test_a_client_that_never_reads_does_not_stall_the_owner(served):
    box, owner, data = served
    flood = Client(box.ep)
    try:
        flood.request(Hello())
        flood.sock.setblocking(False)
        frame = encode_message(GetStatus(), 2)
        sent = 0
        with contextlib.suppress(BlockingIOError):
            for _ in range(20_000):  # until its own buffers are full: the box stops reading
                sent += flood.sock.send(frame)
        assert sent > 100 * len(frame)
        for _ in range(5):
            _owner_still_served(box, owner, data)
    finally:
        flood.close()
    box.wait_for(lambda c: c["open"] == 1)
    _owner_still_served(box, owner, data)


# ---- a flood of idle and half-open connections ---------------------------------------------


@pytest.mark.integration
def test_the_owner_is_served_through_a_flood_of_idle_and_half_open_connections():
    # short enough for a test, long enough that no slot frees up before the flood is in
    box = ThreadedBox(max_mgmt_connections=8, mgmt_idle_timeout_s=2.0)
    owner, data = owner_of(box)
    hostile: list[socket.socket] = []
    try:
        half = encode_message(Hello(), 1)[:6]
        for _ in range(5):  # half a frame each, then silence
            s = socket.create_connection((box.ep.host, box.ep.mgmt_port), timeout=2.0)
            s.sendall(half)
            hostile.append(s)
        for _ in range(50):  # connected, and nothing else
            hostile.append(socket.create_connection((box.ep.host, box.ep.mgmt_port), timeout=2.0))
        during = box.wait_for(lambda c: c["accepted"] + c["refused"] == 56)
        # the owner, at once, over management and data, while the flood holds its slots
        _owner_still_served(box, owner, data)
        assert during["accepted"] == 8 and during["refused"] == 48 and during["open"] == 8
        # a newcomer is refused with the reason while the slots are full
        newcomer = Client(box.ep)
        [env] = MessageReader().feed(newcomer.read_to_end())
        newcomer.close()
        assert env.id == 0 and env.message.code == ErrorCode.TOO_MANY_CONNECTIONS
        # after the idle timeout the seven are closed and counted; the owner is not
        after = box.wait_for(lambda c: c["idle_closed"] == 7 and c["open"] == 1, timeout_s=15.0)
        assert after["truncated"] == 0 and after["refused"] == 49
        _owner_still_served(box, owner, data)
        late = Client(box.ep)  # and the slots are free for anyone again
        assert late.request(Hello()).nonce is not None
        status = late.request(GetStatus())
        late.close()
        assert status.management["idle_closed"] == 7 and status.owner is not None
    finally:
        for s in hostile:
            s.close()
        owner.close()
        data.close()
        box.close()
