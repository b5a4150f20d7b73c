"""The schedule of a fixed-rate servo loop, as a pure state machine: the time goes in, when
the next command is due comes out. ``host.link.LockStepCore`` holds one when a run has a
rate (``HapticDevice.run(rate_hz=...)``, ``--rate HZ``); the drivers only wait for the time it
gives (sleep until ``spin_s`` before it, then spin to it).

The rule, for a rate f and the first command at t0:

- command k is due at its deadline ``t0 + k / f``; a reply is computed into the next command
  at once, and that command is held until its deadline;
- a cycle whose reply arrives after the deadline of the next command is an overrun
  (``overruns``): the next command goes at the first deadline still in the future, so the
  deadlines stay on the grid t0 + k / f and are never moved earlier to catch up (no burst
  of commands after a stall), and the periods around an overrun come out a whole number
  of periods long;
- the period error of a command is its actual period (the time since the previous command
  left) minus the set period 1 / f, signed (late is positive). ``on_send`` returns it.

Without a rate the loop is free-running: each command leaves as soon as the previous reply
has been computed.
"""

from __future__ import annotations

import math

from protocol.errors import ConfigurationError

#: how long before a deadline the drivers stop sleeping and spin (s): the OS overshoots a
#: sleep by about 60-80 us at p99 on the project's machines, and the loop's thread may have to
#: win the GIL back from another thread (a dashboard frame: see ``wait_for_gap_s``)
DEFAULT_SPIN_S = 0.0003


#: the lowest rate (Hz): a longer period than the box's 20 ms watchdog (its default) would let
#: it zero the outputs and latch a fault between two commands
MIN_RATE_HZ = 50.0


def check_rate(rate_hz: object, what: str = "rate_hz") -> float | None:
    """``rate_hz`` as a finite float of at least ``MIN_RATE_HZ`` (None stays None:
    free-running), or a ConfigurationError naming ``what``."""
    if rate_hz is None:
        return None
    if isinstance(rate_hz, bool):
        raise ConfigurationError(f"{what} must be a number of Hz, got {rate_hz!r}")
    try:
        x = float(rate_hz)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigurationError(f"{what} must be a number of Hz, got {rate_hz!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise ConfigurationError(f"{what} must be a positive number of Hz, got {rate_hz!r}")
    if x < MIN_RATE_HZ:
        raise ConfigurationError(
            f"{what} must be at least {MIN_RATE_HZ:g} Hz, got {x:g}: a longer period than the "
            "box's 20 ms watchdog lets it zero the outputs between two commands"
        )
    return x


class Pacer:
    """The deadlines of one fixed-rate run (see the module docstring). ``start(now)`` when the
    first command leaves; ``on_reply(now)`` when a reply has arrived, which gives the next
    deadline; ``on_send(now)`` when a command leaves, which gives its period error."""

    __slots__ = ("_k", "_last_send_s", "_t0", "due_s", "overruns", "period_s", "rate_hz", "spin_s")

    def __init__(self, rate_hz: float, *, spin_s: float = DEFAULT_SPIN_S) -> None:
        rate = check_rate(rate_hz)
        if rate is None:
            raise ConfigurationError("a Pacer needs a rate in Hz")
        if not (math.isfinite(spin_s) and spin_s >= 0):
            raise ConfigurationError(f"spin_s must be >= 0 seconds, got {spin_s!r}")
        self.rate_hz = rate
        self.period_s = 1.0 / rate
        self.spin_s = float(spin_s)
        self.overruns = 0
        #: the deadline of the next command (s, the clock of ``now``); inf before ``start``
        self.due_s = math.inf
        self._t0 = 0.0
        self._k = 0
        self._last_send_s: float | None = None

    def start(self, now: float) -> None:
        """The first command leaves at ``now``: deadline 0 of the grid."""
        self._t0 = now
        self._k = 0
        self.due_s = now
        self._last_send_s = now

    def on_reply(self, now: float) -> float:
        """The reply to the command of the current deadline arrived at ``now``: the deadline
        of the next command (an overrun when ``now`` is already past it: then the first
        deadline after ``now``)."""
        period, t0 = self.period_s, self._t0
        k = self._k + 1
        due = t0 + k * period
        if now > due:
            self.overruns += 1
            k = int((now - t0) / period) + 1
            due = t0 + k * period
            if due <= now:  # rounding at a deadline's edge
                k += 1
                due = t0 + k * period
        self._k = k
        self.due_s = due
        return due

    def on_send(self, now: float) -> float:
        """A command leaves at ``now``: its period error (s, signed, late positive)."""
        last = self._last_send_s
        self._last_send_s = now
        if last is None:
            return math.nan
        return now - last - self.period_s

    @property
    def wake_s(self) -> float:
        """When a driver waiting for the next deadline stops sleeping and spins."""
        return self.due_s - self.spin_s


#: work off the loop's thread starts this long after a command left (s)
GAP_MARGIN_S = 50e-6
#: ... and only within this share of the period after it (the rest is the loop's: the reply,
#: the sleep and the spin before the next deadline)
GAP_SHARE = 0.3


def wait_for_gap_s(pacer: Pacer, now: float) -> float:
    """How long a thread other than the loop's waits before work that holds the GIL for a
    fraction of a period (a dashboard snapshot and frame), so that the work falls in the
    loop's idle gap just after a command left instead of across a deadline: 0 when ``now`` is
    early enough in a gap, else the time to the next deadline plus ``GAP_MARGIN_S``."""
    due = pacer.due_s
    if not math.isfinite(due):
        return 0.0
    since = now - due
    if since >= 0.0:  # the command of ``due`` has left (its reply is not in yet)
        if GAP_MARGIN_S <= since <= GAP_SHARE * pacer.period_s:
            return 0.0
        if since > GAP_SHARE * pacer.period_s:  # too late in this gap: the next one
            due += pacer.period_s * (int(since / pacer.period_s) + 1)
    return due + GAP_MARGIN_S - now
