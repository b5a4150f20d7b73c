"""Real-time layouts: every size round-trips, every reader rejects every wrong size with the
documented error, and arbitrary bytes never raise anything else."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import (
    CONTROL_LAYOUTS,
    CONTROL_SIZES,
    SAMPLE_LAYOUTS,
    SAMPLE_SIZES,
    EncoderSample,
    LocalProtocolError,
    MotorCommand,
    PacketSizeError,
    RemoteProtocolError,
    control_layout,
    sample_layout,
)
from protocol.layouts import ADC_CHANNELS, CONTROL_BASE, SAMPLE_BASE, PacketLayout

ALL_LAYOUTS = [*SAMPLE_LAYOUTS.values(), *CONTROL_LAYOUTS.values()]


def test_sizes_cover_the_benchmark_and_more():
    assert SAMPLE_SIZES == tuple(range(8, 65, 2))
    assert CONTROL_SIZES == tuple(range(16, 65, 2))
    # Table 3 of the SPBS paper: every (rx, tx) pair exists
    for rx, tx in [(8, 16), (10, 16), (12, 16), (14, 16), (16, 16), (18, 18), (24, 24)]:
        assert sample_layout(rx).size == rx and control_layout(tx).size == tx


def test_base_packets_are_the_spbs_papers():
    assert SAMPLE_BASE.format == ">4h" and SAMPLE_BASE.size == 8
    assert CONTROL_BASE.format == ">4f" and CONTROL_BASE.size == 16
    raw = SAMPLE_BASE.pack(1, -2, 32767, -32768)
    assert SAMPLE_LAYOUTS[8].unpack(raw) == (1, -2, 32767, -32768)
    assert CONTROL_LAYOUTS[16].unpack(CONTROL_BASE.pack(0.5, -0.25, 0, 1)) == (0.5, -0.25, 0, 1)


def _sample_for(layout: PacketLayout) -> EncoderSample:
    n_adc = sum(f.name.startswith("adc") for f in layout.extra_fields)
    return EncoderSample(
        counts=(-32768, -1, 0, 32767),
        seq=65535 if layout.has("seq") else None,
        box_time_us=4_000_000_000 if layout.has("box_time_us") else None,
        status=0x0021 if layout.has("status") else None,
        adc=tuple(range(4095 - n_adc, 4095)),
    )


def _command_for(layout: PacketLayout) -> MotorCommand:
    return MotorCommand(
        volts=(0.5, -1.25, 2.0, -0.0),
        echo_seq=7 if layout.has("echo_seq") else None,
        host_time_us=123456789 if layout.has("host_time_us") else None,
        flags=2 if layout.has("flags") else None,
    )


@pytest.mark.parametrize("layout", ALL_LAYOUTS, ids=repr)
def test_every_size_round_trips(layout: PacketLayout):
    value = _sample_for(layout) if layout.kind == "sample" else _command_for(layout)
    raw = layout.encode(value)
    assert len(raw) == layout.size
    assert layout.decode(raw) == value
    flat = layout.unpack(raw)
    assert len(flat) == layout.n_values
    assert layout.pack(*flat) == raw
    # padding is zero
    assert raw[layout.size - layout.padding :] == bytes(layout.padding)


@pytest.mark.parametrize("layout", ALL_LAYOUTS, ids=repr)
def test_wrong_sizes_are_rejected(layout: PacketLayout):
    raw = bytes(layout.size)
    layout.unpack(raw)  # the whole buffer
    for bad in (b"", raw[:1], raw[:-1], raw + b"\x00", raw + raw):
        with pytest.raises(PacketSizeError) as info:
            layout.unpack(bad)
        assert isinstance(info.value, RemoteProtocolError)
        assert str(layout.size) in str(info.value) and str(len(bad)) in str(info.value)
        with pytest.raises(PacketSizeError):
            layout.decode(bad)


def test_one_byte_at_a_time_never_decodes_early():
    layout = SAMPLE_LAYOUTS[24]
    raw = layout.encode(_sample_for(layout))
    for n in range(len(raw)):
        with pytest.raises(PacketSizeError):
            layout.decode(raw[:n])
    assert layout.decode(memoryview(raw)) == _sample_for(layout)


def test_prefix_rule_of_extra_fields():
    assert [f.name for f in SAMPLE_LAYOUTS[10].extra_fields] == ["seq"]
    assert [f.name for f in SAMPLE_LAYOUTS[12].extra_fields] == ["seq"]  # u32 does not fit
    assert SAMPLE_LAYOUTS[12].padding == 2
    assert [f.name for f in SAMPLE_LAYOUTS[16].extra_fields] == ["seq", "box_time_us", "status"]
    assert SAMPLE_LAYOUTS[64].n_values == 4 + 3 + ADC_CHANNELS
    assert [f.name for f in CONTROL_LAYOUTS[18].extra_fields] == ["echo_seq"]
    assert [f.name for f in CONTROL_LAYOUTS[24].extra_fields] == [
        "echo_seq",
        "host_time_us",
        "flags",
    ]
    # a field's offset does not depend on the size
    for name in ("seq", "box_time_us", "status", "adc0"):
        offsets = {L.offset(name) for L in SAMPLE_LAYOUTS.values() if L.has(name)}
        assert len(offsets) == 1


def test_unknown_sizes_have_no_layout():
    for size in (0, 6, 9, 15, 66, 1500):
        with pytest.raises(PacketSizeError):
            sample_layout(size)
    for size in (8, 14, 17, 66):
        with pytest.raises(PacketSizeError):
            control_layout(size)


def test_encode_checks_values():
    with pytest.raises(LocalProtocolError):
        SAMPLE_LAYOUTS[8].encode(EncoderSample(counts=(40000, 0, 0, 0)))
    with pytest.raises(LocalProtocolError):
        SAMPLE_LAYOUTS[10].encode(EncoderSample(counts=(0, 0, 0, 0), seq=-1))
    with pytest.raises(LocalProtocolError):
        CONTROL_LAYOUTS[16].encode(EncoderSample(counts=(0, 0, 0, 0)))
    with pytest.raises(LocalProtocolError):
        EncoderSample(counts=(0, 0, 0))
    with pytest.raises(LocalProtocolError):
        MotorCommand(volts=(0.0, 0.0))


def test_nan_survives_the_wire_for_the_box_to_reject():
    raw = CONTROL_LAYOUTS[16].encode(MotorCommand((math.nan, math.inf, 0.0, 0.0)))
    cmd = CONTROL_LAYOUTS[16].decode(raw)
    assert math.isnan(cmd.volts[0]) and math.isinf(cmd.volts[1]) and not cmd.is_finite


@given(st.binary(max_size=80))
def test_arbitrary_bytes_give_a_value_or_the_documented_error(data: bytes):
    for layout in ALL_LAYOUTS:
        try:
            value = layout.decode(data)
        except PacketSizeError:
            assert len(data) != layout.size
        else:
            assert len(data) == layout.size
            used = layout.size - layout.padding  # padding is ignored on receipt
            again = layout.encode(value)[:used]
            assert again == data[:used] or (layout.kind == "control" and _has_nan(data))


def _has_nan(data: bytes) -> bool:
    return any(math.isnan(x) for x in struct.unpack(">4f", data[:16]))


@given(
    st.lists(st.integers(-32768, 32767), min_size=4, max_size=4),
    st.integers(0, 65535),
    st.sampled_from(SAMPLE_SIZES[1:]),
)
def test_sample_fields_round_trip(counts, seq, size):
    layout = SAMPLE_LAYOUTS[size]
    value = EncoderSample(counts=tuple(counts), seq=seq)
    got = layout.decode(layout.encode(value))
    assert got.counts == tuple(counts) and got.seq == seq


def test_a_command_beyond_float32_is_a_local_protocol_error():
    from protocol.errors import LocalProtocolError
    from protocol.layouts import MotorCommand

    with pytest.raises(LocalProtocolError, match="cannot encode"):
        control_layout(16).encode(MotorCommand((1e39, 0.0, 0.0, 0.0)))
