"""Hostile input to every decoder of ``protocol``: the real-time layouts, the TCP framing and
the management messages. Random bytes, every wrong size, streams split at every byte
boundary, oversized frames, NaN, infinities and huge values: each decoder gives a value or
its documented error (a ``RemoteProtocolError`` with an ``ErrorCode``), never anything else."""

from __future__ import annotations

import math
import struct

import msgpack
import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import (
    CONTROL_LAYOUTS,
    SAMPLE_LAYOUTS,
    ErrorCode,
    FrameReassembler,
    FrameTooLargeError,
    LengthPrefixedReassembler,
    PacketSizeError,
    RemoteProtocolError,
)
from protocol.framing import LENGTH_PREFIX, MAX_FRAME_BYTES, frame_body
from protocol.management import (
    MESSAGE_TYPES,
    Configure,
    Envelope,
    MessageReader,
    decode_body,
    encode_message,
)
from tests.protocol.test_management import EXAMPLES

ALL_LAYOUTS = [*SAMPLE_LAYOUTS.values(), *CONTROL_LAYOUTS.values()]
RANGES = {"h": (-(2**15), 2**15 - 1), "H": (0, 2**16 - 1), "I": (0, 2**32 - 1)}

# ---- real-time layouts ---------------------------------------------------------------------


@pytest.mark.parametrize("layout", ALL_LAYOUTS, ids=repr)
def test_every_wrong_size_is_refused_with_the_documented_error(layout):
    for size in range(0, 2 * 64 + 3):
        if size == layout.size:
            continue
        for read in (layout.unpack, layout.decode):
            with pytest.raises(PacketSizeError) as info:
                read(bytes(size))
            assert info.value.code is ErrorCode.BAD_SIZE


@settings(max_examples=200)
@given(st.data())
def test_any_bytes_of_the_right_size_decode_to_values_in_range(data):
    layout = data.draw(st.sampled_from(ALL_LAYOUTS))
    raw = data.draw(st.binary(min_size=layout.size, max_size=layout.size))
    flat = layout.unpack(raw)
    assert len(flat) == layout.n_values
    for f, value in zip(layout.fields, flat, strict=True):
        code = f.code
        if code == "f":
            assert isinstance(value, float)  # NaN and infinities survive for the box to judge
        else:
            lo, hi = RANGES[code]
            assert lo <= value <= hi
    value = layout.decode(memoryview(raw))  # any buffer type
    if layout.kind == "control":
        assert value.is_finite == all(math.isfinite(v) for v in value.volts)


_F32_SPECIAL = st.sampled_from(
    [math.nan, math.inf, -math.inf, 3.4028234663852886e38, -3.4028234663852886e38, 2**-149, -0.0]
)


@given(st.lists(_F32_SPECIAL | st.floats(width=32), min_size=4, max_size=4))
def test_nan_infinite_and_huge_commands_decode_as_sent(volts):
    raw = struct.pack(">4f", *volts)
    cmd = CONTROL_LAYOUTS[16].decode(raw)
    for sent, got in zip(volts, cmd.volts, strict=True):
        assert (math.isnan(sent) and math.isnan(got)) or sent == got
    assert cmd.is_finite == all(math.isfinite(v) for v in volts)


# ---- framing -------------------------------------------------------------------------------


@settings(max_examples=100)
@given(st.binary(max_size=200), st.sampled_from([8, 10, 16, 24, 64]))
def test_fixed_frames_split_at_every_byte_boundary(stream, size):
    want = [stream[i : i + size] for i in range(0, len(stream) - size + 1, size)]
    for cut in range(len(stream) + 1):
        r = FrameReassembler(size)
        assert r.feed(stream[:cut]) + r.feed(stream[cut:]) == want
        assert r.pending == len(stream) % size


@settings(max_examples=100)
@given(st.lists(st.binary(max_size=40), max_size=6))
def test_length_prefixed_frames_split_at_every_byte_boundary(bodies):
    stream = b"".join(frame_body(b) for b in bodies)
    for cut in range(len(stream) + 1):
        r = LengthPrefixedReassembler()
        assert r.feed(stream[:cut]) + r.feed(stream[cut:]) == bodies
        assert r.pending == 0


@given(st.integers(MAX_FRAME_BYTES + 1, 2**32 - 1), st.lists(st.binary(max_size=20), max_size=3))
def test_an_oversized_frame_is_refused_as_soon_as_its_length_is_known(length, before):
    """Byte by byte: the bodies before it come out, then the fourth byte of its length
    raises FRAME_TOO_LARGE; nothing of the announced body is ever buffered."""
    stream = b"".join(frame_body(b) for b in before) + LENGTH_PREFIX.pack(length)
    r = LengthPrefixedReassembler()
    got = []
    for i in range(len(stream) - 1):
        got += r.feed(stream[i : i + 1])
    assert got == before
    with pytest.raises(FrameTooLargeError) as info:
        r.feed(stream[-1:])
    assert info.value.code is ErrorCode.FRAME_TOO_LARGE and r.pending == 4
    assert LengthPrefixedReassembler().feed(LENGTH_PREFIX.pack(MAX_FRAME_BYTES)) == []


def test_the_largest_frame_is_accepted():
    body = bytes(MAX_FRAME_BYTES)
    assert LengthPrefixedReassembler().feed(frame_body(body)) == [body]


# ---- management messages -------------------------------------------------------------------

STREAM = b"".join(encode_message(m, i + 1) for i, m in enumerate(EXAMPLES))
WANT = [Envelope(i + 1, m) for i, m in enumerate(EXAMPLES)]


def test_a_stream_of_every_message_split_at_every_byte_boundary():
    for cut in range(len(STREAM) + 1):
        r = MessageReader()
        assert r.feed(STREAM[:cut]) + r.feed(STREAM[cut:]) == WANT


@settings(max_examples=100)
@given(st.lists(st.integers(0, 64), max_size=40))
def test_a_stream_of_every_message_in_any_chunks(cuts):
    r, got, pos = MessageReader(), [], 0
    for c in cuts:
        got += r.feed(STREAM[pos : pos + c])
        pos += c
    got += r.feed(STREAM[pos:])
    assert got == WANT


def _decodes_or_documented_error(body: bytes):
    try:
        return decode_body(body)
    except RemoteProtocolError as exc:
        assert isinstance(exc.code, ErrorCode) and "\n" not in str(exc)
        assert isinstance(getattr(exc, "request_id", 0), int)
        return None


@settings(max_examples=300)
@given(st.binary(max_size=300))
def test_random_bodies_and_streams_give_messages_or_the_documented_error(data):
    _decodes_or_documented_error(data)
    try:
        MessageReader().feed(data)
    except RemoteProtocolError as exc:
        assert isinstance(exc.code, ErrorCode)


_HOSTILE = st.sampled_from(
    [
        math.nan,
        math.inf,
        -math.inf,
        1e308,
        -1e308,
        5e-324,
        2**64 - 1,
        -(2**63),
        0,
        -1,
        True,
        None,
        "",
        "x" * 10_000,
        "\u0000\uffff",
        b"\x00" * 8,
        [],
        [math.nan] * 4,
        [1e308] * 4,
        [2**64 - 1] * 4,
        list(range(1000)),
        {},
        {"code": 1, "cause": "x", "at_s": math.nan},
        {"": None},
        [[[[[[]]]]]],
    ]
)


@settings(max_examples=400)
@given(st.sampled_from(sorted(MESSAGE_TYPES)), st.data())
def test_hostile_values_in_every_field_of_every_message(msg_type, data):
    cls = MESSAGE_TYPES[msg_type]
    names = [f.name for f in msgspec.structs.fields(cls)]
    chosen = data.draw(st.lists(st.sampled_from(names), unique=True)) if names else []
    fields = {name: data.draw(_HOSTILE) for name in chosen}
    msg_id = data.draw(st.sampled_from([1, 0, -1, 2**64 - 1, -(2**63)]))
    body = msgpack.packb({"type": msg_type, "id": msg_id, **fields}, use_bin_type=True)
    env = _decodes_or_documented_error(body)
    if env is None:
        return
    assert env.id == msg_id and env.message.TYPE == msg_type
    if isinstance(env.message, Configure):  # whatever decodes is in range and finite
        m = env.message
        for x in (m.stream_rate_hz, m.watchdog_timeout_s, *(m.current_limit_a or ())):
            assert x is None or (math.isfinite(x) and x > 0)
    encode_message(env.message, 1)  # and encodes again


def test_a_bad_field_is_answered_with_the_requests_id_a_bad_map_with_id_0():
    with pytest.raises(RemoteProtocolError) as info:
        decode_body(msgpack.packb({"type": "configure", "id": 77, "rx_bytes": math.nan}))
    assert info.value.request_id == 77 and info.value.code is ErrorCode.BAD_VALUE
    with pytest.raises(RemoteProtocolError) as info:
        decode_body(msgpack.packb({"type": "teleport", "id": 78}))
    assert info.value.request_id == 78 and info.value.code is ErrorCode.UNKNOWN_MESSAGE
    for body in (b"\xc1", msgpack.packb([1, 2]), msgpack.packb({"type": "status"})):
        with pytest.raises(RemoteProtocolError) as info:
            decode_body(body)
        assert getattr(info.value, "request_id", 0) == 0
    deep = b"\x91" * 100_000 + b"\xc0"  # nesting deeper than any unpacker allows
    with pytest.raises(RemoteProtocolError, match=r"not valid msgpack: .+"):
        decode_body(deep)
