"""16-bit quadrature counter arithmetic, the one place that knows the FPGA registers wrap.

The box's Spartan-IIE keeps one 16-bit two's-complement counter per axis (SPBS paper, section
3.2); the wire carries it as ``>h``. The emulator wraps with ``wrap_int16``, the host extends
the wrapped values with ``unwrap_int16``.
"""

from __future__ import annotations

from collections.abc import Sequence

INT16_MIN = -0x8000
INT16_MAX = 0x7FFF
INT16_SPAN = 0x10000


def wrap_int16(count: int) -> int:
    """An unbounded count as the 16-bit register holds it (two's complement)."""
    return ((count + 0x8000) & 0xFFFF) - 0x8000


def unwrap_int16(previous_raw: int, raw: int, previous_total: int) -> int:
    """Extend a wrapped reading: the shortest signed step from ``previous_raw`` to ``raw``
    added to ``previous_total``. Correct while the axis moves less than half a register span
    (32768 counts) between two readings."""
    return previous_total + wrap_int16(raw - previous_raw)


def unwrap_int16_all(
    previous_raw: Sequence[int], raw: Sequence[int], previous_totals: Sequence[int]
) -> tuple[int, ...]:
    """``unwrap_int16`` of every channel at once, the per-cycle form: the box's four
    channels written out (a third of a comprehension's cost), any other count channel by
    channel."""
    if len(raw) == 4:
        p0, p1, p2, p3 = previous_raw
        r0, r1, r2, r3 = raw
        t0, t1, t2, t3 = previous_totals
        return (
            t0 + ((r0 - p0 + 0x8000) & 0xFFFF) - 0x8000,
            t1 + ((r1 - p1 + 0x8000) & 0xFFFF) - 0x8000,
            t2 + ((r2 - p2 + 0x8000) & 0xFFFF) - 0x8000,
            t3 + ((r3 - p3 + 0x8000) & 0xFFFF) - 0x8000,
        )
    return tuple(
        [
            t + ((r - p + 0x8000) & 0xFFFF) - 0x8000
            for p, r, t in zip(previous_raw, raw, previous_totals, strict=True)
        ]
    )
