"""Link-quality statistics (docs/design.md, "Safety", host side): cycle rate, round-trip and
period percentiles (p50 / p99 / p99.9 / max), the period error of a fixed-rate run (the
actual command period minus the set one, kept signed; its percentiles are of the absolute
value), and the loss, late, duplicate and reordered counts. Appending is a float store into a
preallocated array; percentiles are computed off the hot path (a recent window for the
dashboard, everything for the final report)."""

from __future__ import annotations

import sys
from array import array
from collections.abc import Sequence

import numpy as np

from host.telemetry import Percentiles

#: samples kept for the live (dashboard) percentiles
LIVE_WINDOW = 4096


_QUANTILES = (0.5, 0.99, 0.999)


def percentiles_us(
    values_s: array[float] | np.ndarray | Sequence[float], *, absolute: bool = False
) -> Percentiles:
    """p50 / p99 / p99.9 / max of durations in seconds (of their absolute values with
    ``absolute``), reported in microseconds. The percentiles interpolate linearly between
    ranks (numpy's default method) from one ``np.partition``, a quarter of the cost of
    ``np.percentile``: the dashboard's thread computes three of them per frame."""
    a = np.frombuffer(values_s, dtype=np.float64) if isinstance(values_s, array) else values_s
    a = np.asarray(a, dtype=np.float64)
    if absolute:
        a = np.abs(a)
    n = a.size
    if n == 0:
        return Percentiles()
    ranks = [q * (n - 1) for q in _QUANTILES]
    kth = sorted({int(r) for r in ranks} | {min(int(r) + 1, n - 1) for r in ranks} | {n - 1})
    part = np.partition(a, kth)
    out = []
    for r in ranks:
        lo = int(r)
        hi = min(lo + 1, n - 1)
        low = float(part[lo])
        out.append((low + (r - lo) * (float(part[hi]) - low)) * 1e6)
    return Percentiles(out[0], out[1], out[2], float(part[n - 1]) * 1e6)


class LinkStats:
    """Counters and timing samples of one run."""

    __slots__ = (
        "_errors",
        "_periods",
        "_rtts",
        "cycles",
        "duplicates",
        "first_s",
        "last_s",
        "late",
        "lost",
        "reordered",
        "resends",
    )

    def __init__(self) -> None:
        self._rtts = array("d")
        self._periods = array("d")
        self._errors = array("d")
        self.cycles = 0
        self.lost = 0
        self.late = 0
        self.duplicates = 0
        self.reordered = 0
        self.resends = 0
        self.first_s: float | None = None
        self.last_s: float | None = None

    def on_cycle(self, now: float, rtt_s: float) -> None:
        """A fresh sample was accepted at ``now`` after ``rtt_s`` since its command left."""
        last = self.last_s
        if last is None:
            self.first_s = now
        else:
            self._periods.append(now - last)
        self.last_s = now
        self._rtts.append(rtt_s)
        self.cycles += 1

    @property
    def held_bytes(self) -> int:
        """What the per-cycle arrays (round trips, periods, period errors) hold now, bytes."""
        return sum(sys.getsizeof(a) for a in (self._rtts, self._periods, self._errors))

    def on_period_error(self, error_s: float) -> None:
        """A command of a fixed-rate run left ``error_s`` later than its set period after the
        previous one (negative: earlier)."""
        self._errors.append(error_s)

    @property
    def elapsed_s(self) -> float:
        if self.first_s is None or self.last_s is None:
            return 0.0
        return self.last_s - self.first_s

    @property
    def rate_hz(self) -> float:
        """Closed-loop cycles per second (the SPBS paper's "sampling rate", section 4.1)."""
        n = len(self._periods)
        if n == 0 or self.elapsed_s <= 0:
            return 0.0
        return n / self.elapsed_s

    def live_rate_hz(self) -> float:
        recent = np.frombuffer(self._periods[-LIVE_WINDOW:], dtype=np.float64)
        total = float(recent.sum()) if recent.size else 0.0
        return recent.size / total if total > 0 else 0.0

    def rtt(self, live: bool = False) -> Percentiles:
        return percentiles_us(self._rtts[-LIVE_WINDOW:] if live else self._rtts)

    def period(self, live: bool = False) -> Percentiles:
        return percentiles_us(self._periods[-LIVE_WINDOW:] if live else self._periods)

    def period_error(self, live: bool = False) -> Percentiles:
        """Percentiles of the absolute period error (us); all NaN when free-running."""
        errors = self._errors[-LIVE_WINDOW:] if live else self._errors
        return percentiles_us(errors, absolute=True)
