"""Real-time packet layouts: the base 8-byte sample and 16-byte control packets of the SPBS paper
(section 3.3, Figs 10-11) and their extended sizes (docs/design.md, "Safety").

Byte order is big-endian (the box's ColdFire 5272 is big-endian). Every layout is declared
here once, as a ``struct.Struct`` compiled at import, with a named field table that
``docs/protocol.md`` reproduces (the test suite checks the two agree).

Extended layouts. A sample may be any even size from 8 to 64 bytes, a control packet any even
size from 16 to 64 bytes. After the base fields come the extra fields below, in this order,
each present only if it and every field before it fit entirely; the rest is zero padding:

- sample: ``seq`` (u16), ``box_time_us`` (u32), ``status`` (u16, ``SampleStatus``),
  ``adc0`` .. ``adc7`` (u16 each, MAX1203 12-bit codes);
- control: ``echo_seq`` (u16, the ``seq`` of the sample this command answers),
  ``host_time_us`` (u32), ``flags`` (u16, ``ControlFlags``).

Two paths:
- ``layout.pack(*values)`` / ``layout.unpack(buf)`` work on flat tuples in field order (the
  hot path; ``pack`` is the compiled struct's own, so values must be in range: use ``encode``
  to have them checked);
- ``layout.encode(obj)`` / ``layout.decode(buf)`` work on ``EncoderSample`` and
  ``MotorCommand`` values; absent fields are ``None`` / empty.

A buffer of another size raises ``PacketSizeError`` (a ``RemoteProtocolError``) in every
reader.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any, Literal

from protocol.errors import LocalProtocolError, PacketSizeError

#: channels of the box: four encoders in, four motor commands out
CHANNELS = 4
#: MAX1203 channels carried by an extended sample
ADC_CHANNELS = 8
#: MAX1203 full-scale code (12 bits)
ADC_MAX_CODE = 0x0FFF

SAMPLE_BASE_SIZE = 8
CONTROL_BASE_SIZE = 16
MAX_PACKET_SIZE = 64
#: every size a sample may have (even, 8..64 bytes)
SAMPLE_SIZES: tuple[int, ...] = tuple(range(SAMPLE_BASE_SIZE, MAX_PACKET_SIZE + 1, 2))
#: every size a control packet may have (even, 16..64 bytes)
CONTROL_SIZES: tuple[int, ...] = tuple(range(CONTROL_BASE_SIZE, MAX_PACKET_SIZE + 1, 2))

#: the SPBS paper's base packets, declared once
SAMPLE_BASE = struct.Struct(">4h")  # four signed 16-bit quadrature counts, channels 0..3
CONTROL_BASE = struct.Struct(">4f")  # four float32 amplifier input volts, channels 0..3

Kind = Literal["sample", "control"]


@dataclass(frozen=True, slots=True)
class Field:
    """One named field of a layout, as ``docs/protocol.md`` tabulates it."""

    name: str
    code: str  # struct format character, big-endian
    description: str

    @property
    def size(self) -> int:
        return struct.calcsize(">" + self.code)


SAMPLE_BASE_FIELDS: tuple[Field, ...] = tuple(
    Field(f"count{i}", "h", f"quadrature count of encoder channel {i}, int16, wraps")
    for i in range(CHANNELS)
)
SAMPLE_EXTRA_FIELDS: tuple[Field, ...] = (
    Field("seq", "H", "sample sequence number, +1 per sample, wraps at 2^16"),
    Field("box_time_us", "I", "box clock when the encoders were latched, us, wraps at 2^32"),
    Field("status", "H", "SampleStatus flags"),
    *(Field(f"adc{i}", "H", f"MAX1203 channel {i}, 12-bit code over 0-5 V") for i in range(8)),
)
CONTROL_BASE_FIELDS: tuple[Field, ...] = tuple(
    Field(f"volts{i}", "f", f"amplifier input of motor channel {i}, V, float32")
    for i in range(CHANNELS)
)
CONTROL_EXTRA_FIELDS: tuple[Field, ...] = (
    Field("echo_seq", "H", "seq of the sample this command answers"),
    Field("host_time_us", "I", "host clock when the command was sent, us, wraps at 2^32"),
    Field("flags", "H", "ControlFlags"),
)


@dataclass(frozen=True, slots=True)
class EncoderSample:
    """What the box sends each cycle: four raw 16-bit counts and, in extended samples, the
    sequence number, box time, status flags and ADC codes (``None`` / empty when absent)."""

    counts: tuple[int, int, int, int]
    seq: int | None = None
    box_time_us: int | None = None
    status: int | None = None
    adc: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if len(self.counts) != CHANNELS:
            raise LocalProtocolError(f"a sample has {CHANNELS} counts, got {len(self.counts)}")
        if len(self.adc) > ADC_CHANNELS:
            raise LocalProtocolError(f"at most {ADC_CHANNELS} ADC codes, got {len(self.adc)}")


@dataclass(frozen=True, slots=True)
class MotorCommand:
    """What the host sends each cycle: four amplifier input voltages (V) and, in extended
    commands, the echoed sample sequence number, host time and flags."""

    volts: tuple[float, float, float, float]
    echo_seq: int | None = None
    host_time_us: int | None = None
    flags: int | None = None

    def __post_init__(self) -> None:
        if len(self.volts) != CHANNELS:
            raise LocalProtocolError(f"a command has {CHANNELS} volts, got {len(self.volts)}")

    @property
    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in self.volts)

    @property
    def is_zero(self) -> bool:
        return all(v == 0.0 for v in self.volts)


ZERO_COMMAND = MotorCommand((0.0, 0.0, 0.0, 0.0))


class PacketLayout:
    """One packet size: its fields, its compiled struct, and its readers and writers."""

    __slots__ = (
        "_field_index",
        "_unpack",
        "extra_fields",
        "fields",
        "kind",
        "n_values",
        "pack",
        "pack_into",
        "padding",
        "size",
        "struct",
    )

    def __init__(self, kind: Kind, size: int) -> None:
        if kind == "sample":
            sizes, base, extras = SAMPLE_SIZES, SAMPLE_BASE_FIELDS, SAMPLE_EXTRA_FIELDS
        elif kind == "control":
            sizes, base, extras = CONTROL_SIZES, CONTROL_BASE_FIELDS, CONTROL_EXTRA_FIELDS
        else:
            raise LocalProtocolError(f"unknown packet kind {kind!r}")
        if size not in sizes:
            raise PacketSizeError(
                f"no {kind} layout of {size} bytes; sizes are even, {sizes[0]}..{sizes[-1]}"
            )
        used = sum(f.size for f in base)
        present = []
        for f in extras:
            if used + f.size > size:
                break
            present.append(f)
            used += f.size
        self.kind = kind
        self.size = size
        self.extra_fields = tuple(present)
        self.fields = (*base, *present)
        self.padding = size - used
        fmt = (
            ">"
            + "".join(f.code for f in self.fields)
            + (f"{self.padding}x" if self.padding else "")
        )
        self.struct = struct.Struct(fmt)
        assert self.struct.size == size
        self.n_values = len(self.fields)
        self.pack = self.struct.pack
        self.pack_into = self.struct.pack_into
        self._unpack = self.struct.unpack
        self._field_index = {f.name: i for i, f in enumerate(self.fields)}

    def __repr__(self) -> str:
        return f"PacketLayout({self.kind!r}, {self.size})"

    def has(self, name: str) -> bool:
        """Whether this size carries the named field."""
        return name in self._field_index

    def index(self, name: str) -> int:
        """Position of a field in the flat value tuple."""
        return self._field_index[name]

    def offset(self, name: str) -> int:
        """Byte offset of a field."""
        i = self._field_index[name]
        return sum(f.size for f in self.fields[:i])

    def unpack(self, buf: bytes | bytearray | memoryview) -> tuple[Any, ...]:
        """Flat field values of a buffer of exactly ``size`` bytes."""
        try:
            return self._unpack(buf)
        except struct.error:
            raise PacketSizeError(
                f"{self.kind} layout of {self.size} bytes got a buffer of {len(buf)} bytes"
            ) from None

    # ---- typed path ---------------------------------------------------------------------

    def encode(self, value: EncoderSample | MotorCommand) -> bytes:
        """Pack a typed value, checking every field; absent optional fields become 0."""
        flat: tuple[float | None, ...]
        if self.kind == "sample":
            if not isinstance(value, EncoderSample):
                raise LocalProtocolError(f"sample layout cannot encode {type(value).__name__}")
            extras = (value.seq, value.box_time_us, value.status, *value.adc)
            adc_pad = (0,) * (ADC_CHANNELS - len(value.adc))
            flat = (*value.counts, *extras, *adc_pad)
        else:
            if not isinstance(value, MotorCommand):
                raise LocalProtocolError(f"control layout cannot encode {type(value).__name__}")
            flat = (*value.volts, value.echo_seq, value.host_time_us, value.flags)
        values = tuple(0 if v is None else v for v in flat[: self.n_values])
        try:
            return self.struct.pack(*values)
        except (struct.error, TypeError, OverflowError) as exc:  # 1e39 V overflows float32
            raise LocalProtocolError(f"cannot encode {value!r} as {self!r}: {exc}") from None

    def decode(self, buf: bytes | bytearray | memoryview) -> EncoderSample | MotorCommand:
        """Unpack into a typed value."""
        v = self.unpack(buf)
        n = self.n_values
        if self.kind == "sample":
            return EncoderSample(
                counts=v[0:4],
                seq=v[4] if n > 4 else None,
                box_time_us=v[5] if n > 5 else None,
                status=v[6] if n > 6 else None,
                adc=v[7:],
            )
        return MotorCommand(
            volts=v[0:4],
            echo_seq=v[4] if n > 4 else None,
            host_time_us=v[5] if n > 5 else None,
            flags=v[6] if n > 6 else None,
        )


#: every layout, built once: ``SAMPLE_LAYOUTS[size]``, ``CONTROL_LAYOUTS[size]``
SAMPLE_LAYOUTS: dict[int, PacketLayout] = {n: PacketLayout("sample", n) for n in SAMPLE_SIZES}
CONTROL_LAYOUTS: dict[int, PacketLayout] = {n: PacketLayout("control", n) for n in CONTROL_SIZES}


def sample_layout(size: int) -> PacketLayout:
    """The sample layout of ``size`` bytes, or ``PacketSizeError``."""
    try:
        return SAMPLE_LAYOUTS[size]
    except KeyError:
        raise PacketSizeError(
            f"no sample layout of {size} bytes; sizes are even, "
            f"{SAMPLE_SIZES[0]}..{SAMPLE_SIZES[-1]}"
        ) from None


def control_layout(size: int) -> PacketLayout:
    """The control layout of ``size`` bytes, or ``PacketSizeError``."""
    try:
        return CONTROL_LAYOUTS[size]
    except KeyError:
        raise PacketSizeError(
            f"no control layout of {size} bytes; sizes are even, "
            f"{CONTROL_SIZES[0]}..{CONTROL_SIZES[-1]}"
        ) from None
