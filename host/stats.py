"""Link-quality statistics (docs/design.md, "Safety", host side): cycle rate, round-trip and
period percentiles (p50 / p99 / p99.9 / max), and the loss, late, duplicate and reordered
counts. Appending is a float store into a preallocated array; percentiles are computed off
the hot path (a recent window for the dashboard, everything for the final report)."""

from __future__ import annotations

from array import array

import numpy as np

from host.telemetry import Percentiles

#: samples kept for the live (dashboard) percentiles
LIVE_WINDOW = 4096


def percentiles_us(values_s) -> Percentiles:
    """p50 / p99 / p99.9 / max of durations in seconds, reported in microseconds."""
    a = np.frombuffer(values_s, dtype=np.float64) if isinstance(values_s, array) else values_s
    a = np.asarray(a, dtype=np.float64)
    if a.size == 0:
        return Percentiles()
    p50, p99, p999 = np.percentile(a, [50.0, 99.0, 99.9]) * 1e6
    return Percentiles(float(p50), float(p99), float(p999), float(a.max() * 1e6))


class LinkStats:
    """Counters and timing samples of one run."""

    __slots__ = (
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
        recent = self._periods[-LIVE_WINDOW:]
        total = sum(recent)
        return len(recent) / total if total > 0 else 0.0

    def rtt(self, live: bool = False) -> Percentiles:
        return percentiles_us(self._rtts[-LIVE_WINDOW:] if live else self._rtts)

    def period(self, live: bool = False) -> Percentiles:
        return percentiles_us(self._periods[-LIVE_WINDOW:] if live else self._periods)
