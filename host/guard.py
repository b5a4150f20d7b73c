"""The stability guard as a pure stage of the cycle: the loop runs with zero force for its
first ``warmup_cycles`` cycles, the guard then judges the scene at the rate the loop ran
(the set rate when the loop kept up with it, else the measured one: a slower loop is the
stricter case) and arms the controller, or refuses the scene (the Colgate-Schenkel bound,
``host.rendering.stability``). Its verdict leaves as a ``GuardVerdict`` event; the time is
the samples' own, so the guard judges after exactly ``warmup_cycles`` cycles.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from host.cycle import GuardVerdict, RateMeasured

#: cycles run with zero force before the stability guard judges the scene at the measured rate
STABILITY_CHECK_AFTER_CYCLES = 500
#: a fixed-rate run is judged at its set rate if its first cycles ran at this share of it
GUARD_KEEPS_UP = 0.95

#: judge(rate_hz, which) -> (refusal or None, warnings): the scene's findings at a rate
Judge = Callable[[float, str], tuple[str | None, list[str]]]


def guard_rate(measured_hz: float, rate_set_hz: float | None) -> tuple[float, str]:
    """The rate the guard judges the scene at, and how its messages name it."""
    if rate_set_hz is None:
        return measured_hz, f"the measured rate of {measured_hz:.0f} Hz"
    if measured_hz >= GUARD_KEEPS_UP * rate_set_hz:
        return rate_set_hz, f"the configured rate of {rate_set_hz:g} Hz"
    return measured_hz, (
        f"the measured rate of {measured_hz:.0f} Hz (the loop did not keep up with the "
        f"configured {rate_set_hz:g} Hz)"
    )


class StabilityGuard:
    """Counts cycles, measures their rate, and judges once (see the module docstring)."""

    __slots__ = ("_first_t", "_judge", "cycles", "lock", "rate_set_hz", "verdict", "warmup")

    def __init__(
        self,
        judge: Judge,
        *,
        rate_set_hz: float | None = None,
        warmup_cycles: int = STABILITY_CHECK_AFTER_CYCLES,
    ) -> None:
        self._judge = judge
        self.rate_set_hz = rate_set_hz
        self.warmup = warmup_cycles
        self.cycles = 0
        self._first_t = 0.0
        #: the verdict once given (None until then)
        self.verdict: GuardVerdict | None = None
        #: held while judging: a scene applied from another thread waits for the verdict
        self.lock = threading.Lock()

    def on_cycle(self, t: float) -> tuple[RateMeasured, GuardVerdict] | None:
        """One cycle at ``t`` (s); the rate and the verdict at the end of the warm-up."""
        n = self.cycles = self.cycles + 1
        if n == 1:
            self._first_t = t
        if n < self.warmup:
            return None
        span = t - self._first_t
        measured = (n - 1) / span if span > 0.0 else 0.0
        rate, which = guard_rate(measured, self.rate_set_hz)
        with self.lock:
            refusal, warnings = self._judge(rate, which)
            verdict = self.verdict = GuardVerdict(t, rate, which, refusal, tuple(warnings))
        return RateMeasured(t, measured, n), verdict

    @property
    def judged(self) -> tuple[float, str] | None:
        """The rate the scene was judged at and its name; None before the verdict."""
        v = self.verdict
        return None if v is None else (v.rate_hz, v.which)
