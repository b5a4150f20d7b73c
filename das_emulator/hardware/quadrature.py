"""The FPGA's quadrature decoders: four 16-bit position counters (SPBS paper, section 3.2).

The Spartan-IIE XC2S200E decodes channels A and B of four HEDL 5540 encoders (500 lines per
turn; x4 decoding counts every edge, 2000 counts per motor turn) into one 16-bit
two's-complement register per axis, which the ColdFire reads over the 16-bit data bus. A push
button on the board clears all four registers; the emulated box also clears them on a
management request. The registers wrap silently (``protocol.counts.wrap_int16``); extending
them is the host's job.

Counts <-> shaft angle has one source of truth, ``devices.base.EncoderSpec`` (counts per
motor turn, transmission, direction): the decoder reads ``EncoderSpec.to_counts`` of the joint
coordinate, so the host's ``to_joint`` inverts it exactly. A channel without an encoder (a
device with fewer than four joints) reads zero.
"""

from __future__ import annotations

from collections.abc import Sequence

from devices.base import EncoderSpec
from protocol.counts import wrap_int16
from protocol.errors import ConfigurationError

#: HEDL 5540: lines (cycles of channel A) per shaft turn
HEDL_5540_LINES_PER_TURN = 500
#: x4 decoding: both edges of both channels
QUADRATURE_EDGES_PER_LINE = 4
#: counts per motor turn after decoding (2000)
HEDL_5540_COUNTS_PER_TURN = HEDL_5540_LINES_PER_TURN * QUADRATURE_EDGES_PER_LINE
#: decoder channels on the FPGA
DECODER_CHANNELS = 4


def hedl_5540(transmission: float = 1.0, direction: int = 1) -> EncoderSpec:
    """An HEDL 5540 on a motor geared ``transmission`` motor turns per joint turn."""
    return EncoderSpec(HEDL_5540_COUNTS_PER_TURN, transmission=transmission, direction=direction)


class QuadratureDecoders:
    """Four counters. ``sample(q)`` latches the shaft positions, ``read()`` gives the registers,
    ``reset()`` makes the latched position read zero from then on."""

    __slots__ = ("_counts", "_encoders", "_zero")

    def __init__(self, encoders: Sequence[EncoderSpec | None]) -> None:
        if len(encoders) > DECODER_CHANNELS:
            raise ConfigurationError(
                f"the box has {DECODER_CHANNELS} decoder channels, got {len(encoders)} encoders"
            )
        padded = list(encoders) + [None] * (DECODER_CHANNELS - len(encoders))
        self._encoders: tuple[EncoderSpec | None, ...] = tuple(padded)
        self._counts = [0] * DECODER_CHANNELS
        self._zero = [0] * DECODER_CHANNELS

    @property
    def encoders(self) -> tuple[EncoderSpec | None, ...]:
        return self._encoders

    def sample(self, joint_positions: Sequence[float]) -> None:
        """Latch the unbounded count of every wired channel at these joint coordinates
        (rad, or m for a linear axis; one per wired channel, in order)."""
        counts = self._counts
        for i, (enc, x) in enumerate(zip(self._encoders, joint_positions, strict=False)):
            if enc is not None:
                counts[i] = enc.to_counts(x)

    def read(self) -> tuple[int, int, int, int]:
        """The four 16-bit registers (two's complement, wrapped)."""
        c, z = self._counts, self._zero
        return (
            wrap_int16(c[0] - z[0]),
            wrap_int16(c[1] - z[1]),
            wrap_int16(c[2] - z[2]),
            wrap_int16(c[3] - z[3]),
        )

    def reset(self) -> None:
        """The push-button: every register reads zero at the latched position."""
        self._zero = list(self._counts)

    @property
    def unbounded_counts(self) -> tuple[int, ...]:
        """Counts since the last reset, not wrapped (for tests and the dashboard)."""
        return tuple(c - z for c, z in zip(self._counts, self._zero, strict=True))
