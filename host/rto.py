"""The resend timeout of the lock-step link over UDP, following the measured round trip as
TCP's retransmission timer does (RFC 6298), with the variance factor and the lower bound of a
dedicated local link. Pure: round trips and timeouts go in, the timeout comes out; the time is
never read here.

- The first round trip R sets ``srtt = R`` and ``rttvar = R / 2``; each later one
  ``rttvar = 3/4 rttvar + 1/4 |srtt - R|``, then ``srtt = 7/8 srtt + 1/8 R``;
  ``timeout = srtt + K rttvar``, bounded to [``min_s``, ``max_s``].
- Karn's rule: the reply to a command that was resent gives no round trip (it cannot be told
  which copy it answers), so ``on_reply(..., resent=True)`` leaves the estimate alone.
- Back-off: each timeout doubles the timeout, up to ``max_s``; it stays backed off until a
  reply to a command sent once gives a fresh round trip, which sets it from the estimate.
- Before any round trip the timeout is ``max_s``.

``K`` = 2, not RFC 6298's 4. On the Internet a spurious retransmission takes bandwidth that
others share, so TCP waits out nearly every delayed segment. Here a spurious resend costs one
small datagram each way on the box's own link, and no time: the box answers it with the
sample it already sent and the host counts the second copy ``late``, not ``lost``. What a
timeout costs is time: each lost datagram stalls the loop for the whole timeout. Measured
between two network namespaces at 5 % loss each way (``python -m bench loss``), the loop
(either driver) kept 0.74-0.84 of its lossless rate with K = 4 and 0.85-0.92 with K = 2, at the
price of about 2 % of the lossless cycles resent spuriously instead of about 1 %.

The bounds (``RTO_MIN_S``, ``RTO_MAX_S``):

- ``max_s`` = 5 ms, the fixed timeout the link used before, a quarter of the box's 20 ms
  watchdog: even fully backed off, the box sees a resend every 5 ms, so three resends in a row
  can be lost before its watchdog zeroes the outputs. ``host.connect(resend_timeout_s=...)``
  sets it.
- ``min_s`` = 0.1 ms: the loop's round trip on a local link is tens of microseconds (p50
  35-90 us between the project's network namespaces, p99 0.15-0.3 ms), so the estimate itself,
  not the bound, sets the timeout (0.1-0.3 ms there). The bound only keeps a run of
  unusually steady round trips from giving a timeout that an ordinary scheduling hiccup
  would beat. Both drivers keep a deadline this short: the busy-poll driver reads the clock
  while it spins, the asyncio driver arms a kernel timer (``runtime.ktimer``), since the
  event loop's own timers fire up to a millisecond late.
"""

from __future__ import annotations

import math

from protocol.errors import ConfigurationError

#: the lower bound of the timeout (s); see the module docstring
RTO_MIN_S = 0.0001
#: the upper bound (s), the link's fixed timeout before it adapted: a quarter of the watchdog
RTO_MAX_S = 0.005
#: RFC 6298's gains, and the variance factor of a dedicated link (RFC 6298: 4; see above)
ALPHA = 1.0 / 8.0
BETA = 1.0 / 4.0
K = 2.0


class ResendTimeout:
    """srtt / rttvar and the bounded, backed-off timeout of one link (see the module)."""

    __slots__ = ("backoffs", "max_s", "min_s", "rttvar_s", "srtt_s", "timeout_s")

    def __init__(self, max_s: float = RTO_MAX_S, min_s: float = RTO_MIN_S) -> None:
        for name, value in (("max_s", max_s), ("min_s", min_s)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigurationError(
                    f"resend timeout {name} must be a positive number of seconds, got {value!r}"
                )
        self.max_s = float(max_s)
        #: a lower bound above the upper one gives a fixed timeout of ``max_s``
        self.min_s = min(float(min_s), self.max_s)
        self.srtt_s: float | None = None
        self.rttvar_s = 0.0
        #: timeouts since the last fresh round trip (each doubled the timeout)
        self.backoffs = 0
        #: how long to wait for the reply to a command before resending it (s; read it,
        #: the methods below set it)
        self.timeout_s = self.max_s

    def on_reply(self, rtt_s: float, resent: bool = False) -> None:
        """A reply came ``rtt_s`` after its command left; ``resent``: the command had been
        resent, so the round trip is ambiguous and ignored (Karn's rule)."""
        if resent or not rtt_s >= 0.0:  # not >= also refuses NaN
            return
        srtt = self.srtt_s
        if srtt is None:
            srtt = rtt_s
            var = 0.5 * rtt_s
        else:  # the hot path: ALPHA, BETA and K written out
            d = srtt - rtt_s
            var = 0.75 * self.rttvar_s + 0.25 * (d if d >= 0.0 else -d)
            srtt = 0.875 * srtt + 0.125 * rtt_s
        self.srtt_s = srtt
        self.rttvar_s = var
        self.backoffs = 0
        rto = srtt + 2.0 * var  # K written out
        if rto < self.min_s:
            rto = self.min_s
        elif rto > self.max_s:
            rto = self.max_s
        self.timeout_s = rto

    def on_timeout(self) -> None:
        """No reply within the timeout: double it (at most ``max_s``)."""
        self.backoffs += 1
        rto = 2.0 * self.timeout_s
        self.timeout_s = rto if rto < self.max_s else self.max_s

    def reset(self) -> None:
        """Forget the estimate (a new peer): the timeout is ``max_s`` again."""
        self.srtt_s = None
        self.rttvar_s = 0.0
        self.backoffs = 0
        self.timeout_s = self.max_s
