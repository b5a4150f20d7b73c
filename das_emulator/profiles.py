"""Timing profiles: how long the emulated box takes to answer, so that the closed loop runs
at the rate measured on the real NetBurner (SPBS paper, section 4.1, Tables 2 and 3).

The paper's mean sampling rates fit a straight line in the cycle period,
period = a + b x payload bytes (docs/design.md, "Hardware": within 1.6 % for each UDP column). The
``netburner-2010`` profile fits a and b by least squares to the Linux UDP column of Table 3
and, separately, to the TCP column of Table 2, and paces each reply so that the period seen
between consecutive commands follows the line. The ``none`` profile (the default) answers at
once.

Pacing is adaptive and needs no knowledge of the host: the box measures the time from each
reply to the next command (the host's share of the cycle, EWMA) and holds the reply back by
the rest of the target period.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.errors import ConfigurationError

#: SPBS paper, Table 3 (Linux UDP) and Table 2 (Windows XP TCP): (rx, tx) -> mean rate in Hz
TABLE3_UDP_LINUX_HZ: dict[tuple[int, int], float] = {
    (8, 16): 1181,
    (10, 16): 1161,
    (12, 16): 1134,
    (14, 16): 1108,
    (16, 16): 1084,
    (18, 18): 1063,
    (20, 20): 1039,
    (22, 22): 1019,
    (24, 24): 998,
}
TABLE3_UDP_WINXP_HZ: dict[tuple[int, int], float] = {
    (8, 16): 1105,
    (10, 16): 1083,
    (12, 16): 1063,
    (14, 16): 1042,
    (16, 16): 1020,
    (18, 18): 999,
    (20, 20): 980,
    (22, 22): 959,
    (24, 24): 941,
}
TABLE2_TCP_WINXP_HZ: dict[tuple[int, int], float] = {(8, 16): 768, (12, 16): 765, (16, 16): 765}

#: integral gain of the pacer (fraction of the period error corrected per cycle)
PACER_GAIN = 0.2
#: a gap counts against the hold for at most this many periods (a long pause is not made
#: up for by a burst of fast cycles)
PACER_GAP_PERIODS = 5.0


def fit_period_line(table: dict[tuple[int, int], float]) -> tuple[float, float]:
    """Least-squares (a, b) in seconds and seconds/byte of period = a + b x (rx + tx)."""
    xs = [float(rx + tx) for rx, tx in table]
    ys = [1.0 / hz for hz in table.values()]
    n = len(xs)
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    b = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx
    return my - b * mx, b


@dataclass(frozen=True, slots=True)
class PeriodModel:
    """period = a_s + b_s_per_byte x payload bytes."""

    a_s: float
    b_s_per_byte: float

    def period_s(self, payload_bytes: int) -> float:
        return self.a_s + self.b_s_per_byte * payload_bytes


@dataclass(frozen=True, slots=True)
class TimingProfile:
    """A named pacing rule per transport; ``None`` answers at once."""

    name: str
    udp: PeriodModel | None
    tcp: PeriodModel | None

    def model(self, transport: str) -> PeriodModel | None:
        return self.udp if transport == "udp" else self.tcp


PROFILES: dict[str, TimingProfile] = {
    "none": TimingProfile("none", None, None),
    "netburner-2010": TimingProfile(
        "netburner-2010",
        udp=PeriodModel(*fit_period_line(TABLE3_UDP_LINUX_HZ)),
        tcp=PeriodModel(*fit_period_line(TABLE2_TCP_WINXP_HZ)),
    ),
}


def get_profile(name: str) -> TimingProfile:
    """The profile called ``name``; ``ConfigurationError`` naming the known ones otherwise."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ConfigurationError(
            f"unknown timing profile {name!r}; profiles: {', '.join(PROFILES)}"
        ) from None


class ReplyPacer:
    """Decides when the reply to a command goes out, for one peer and one payload size.

    The reply is held back by ``hold_s``; an integral controller adjusts the hold so that the
    mean interval between consecutive commands converges to the target period, whatever the
    host's share of the cycle and the operating system's timer overshoot. Pure: time is
    passed in.
    """

    __slots__ = ("_last_command_s", "hold_s", "period_s")

    def __init__(self, model: PeriodModel | None, payload_bytes: int) -> None:
        self.period_s = model.period_s(payload_bytes) if model else 0.0
        self.hold_s = 0.8 * self.period_s
        self._last_command_s: float | None = None

    def on_command(self, now: float) -> float:
        """A command arrived at ``now``: when should its reply be sent?"""
        period = self.period_s
        if period <= 0.0:
            return now
        last = self._last_command_s
        self._last_command_s = now
        if last is not None:
            # a late command (a pause, a late timer) still counts, up to a few periods, so
            # that the mean period and not only the typical one follows the line
            error = max(period - (now - last), -PACER_GAP_PERIODS * period)
            self.hold_s = min(period, max(0.0, self.hold_s + PACER_GAIN * error))
        return now + self.hold_s
