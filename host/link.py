"""The host's lock-step link as a pure state machine (sans-I/O, after aioquic): bytes and the
time go in, the next command's bytes come out. The asyncio UDP and TCP adapters
(``host.transport``) and the busy-poll driver (``host.busypoll``) all run this same core.

Rules (docs/design.md, "Safety", host side):

- one command in flight: a sample that arrives while none is outstanding answers a command
  already answered (the reply to a resend, or a stray) and is counted ``late``, not cycled;
- newest-sample rule, when samples carry ``seq``: equal to the last kept -> ``duplicates``,
  older -> ``reordered``; both dropped;
- a reply not received ``resend_timeout_s`` after its command: over UDP the last command is
  sent again (counted ``lost`` and ``resends``); over TCP, which retransmits by itself,
  nothing is resent; after ``max_consecutive_losses`` timeouts in a row the link is lost
  (``LinkLostError``);
- stopping sends all-zero commands flagged STOPPING.

When the controller's ``cycle`` returns None (a loop the user owns, ``HapticDevice.step``),
the core sends nothing after a sample; the next command goes out through ``command``.
"""

from __future__ import annotations

from collections.abc import Callable

from host.controller import ZERO_VOLTS, Controller
from host.stats import LinkStats
from protocol.codes import ControlFlags, SampleStatus
from protocol.errors import LinkLostError, LocalProtocolError
from protocol.layouts import PacketLayout
from protocol.sequence import seq_diff

#: a quarter of the box's default 20 ms watchdog: three commands in a row can be lost and
#: resent before the box zeroes its outputs
DEFAULT_RESEND_TIMEOUT_S = 0.005
#: 40 x 5 ms: the link is declared lost after 0.2 s without a reply
DEFAULT_MAX_CONSECUTIVE_LOSSES = 40


class LockStepCore:
    """One run of the lock-step loop over a given pair of layouts."""

    def __init__(
        self,
        controller: Controller,
        rx: PacketLayout,
        tx: PacketLayout,
        *,
        resend_timeout_s: float = DEFAULT_RESEND_TIMEOUT_S,
        max_consecutive_losses: int = DEFAULT_MAX_CONSECUTIVE_LOSSES,
        peer: str = "the box",
        clock: Callable[[], float] | None = None,
        resend: bool = True,
    ) -> None:
        if rx.kind != "sample" or tx.kind != "control":
            raise LocalProtocolError("rx must be a sample layout and tx a control layout")
        self.controller = controller
        self.rx = rx
        self.tx = tx
        self.stats = LinkStats()
        self.resend_timeout_s = resend_timeout_s
        self.max_consecutive_losses = max_consecutive_losses
        self.peer = peer
        #: resend on a timeout (datagrams); False over TCP, which retransmits by itself
        self.resend = resend
        #: reads the time a command leaves (for the round trip); None: the ``now`` passed in
        self._clock = clock
        self.malformed = 0
        self.box_fault_seen = False
        self.last_status = 0
        self._unpack = rx.unpack
        self._pack = tx.pack
        self._rx_size = rx.size
        self._has_seq = rx.has("seq")
        self._has_status = rx.has("status")
        self._n_tx = tx.n_values
        self._last_seq: int | None = None
        self._outstanding = False
        self._sent_at = 0.0
        self._last_command = b""
        self._last_volts = ZERO_VOLTS
        self._consecutive_losses = 0
        self._t0: float | None = None
        self.got_first_sample = False

    # ---- building commands --------------------------------------------------------------

    def _command(self, volts, now: float, flags: int = 0) -> bytes:
        n = self._n_tx
        if n == 4:
            return self._pack(*volts)
        echo = self._last_seq or 0
        if n == 5:
            return self._pack(*volts, echo)
        stamp = int((now - (self._t0 or now)) * 1e6) & 0xFFFFFFFF
        if n == 6:
            return self._pack(*volts, echo, stamp)
        return self._pack(*volts, echo, stamp, flags)

    def _send(self, data: bytes, now: float) -> bytes:
        self._outstanding = True
        self._sent_at = now if self._clock is None else self._clock()
        self._last_command = data
        return data

    # ---- the loop -----------------------------------------------------------------------

    def start(self, now: float) -> bytes:
        """The all-zero command that starts the loop."""
        if self._t0 is None:
            self._t0 = now
        return self._send(self._command(ZERO_VOLTS, now), now)

    def on_sample(self, data: bytes, now: float) -> bytes | None:
        """A datagram or frame from the box: the next command to send, or None."""
        if len(data) != self._rx_size:
            self.malformed += 1
            return None
        values = self._unpack(data)
        stats = self.stats
        if self._has_seq:
            seq = values[4]
            last = self._last_seq
            if last is not None:
                d = seq_diff(seq, last)
                if d == 0:
                    stats.duplicates += 1
                    return None
                if d < 0:
                    stats.reordered += 1
                    return None
            if not self._outstanding:
                stats.late += 1
                self._last_seq = seq
                return None
            self._last_seq = seq
        elif not self._outstanding:
            stats.late += 1
            return None
        if self._has_status:
            status = values[6]
            self.last_status = status
            if status & SampleStatus.FAULT:
                self.box_fault_seen = True
        self._outstanding = False
        self._consecutive_losses = 0
        self.got_first_sample = True
        rtt = now - self._sent_at
        stats.on_cycle(now, rtt)
        volts = self.controller.cycle(values[0:4], now, rtt * 1e6)
        if volts is None:  # the user's loop decides the next command
            return None
        self._last_volts = volts
        return self._send(self._command(volts, now), now)

    def command(self, volts, now: float) -> bytes:
        """The command carrying ``volts``, to send now (a loop the user owns); its reply is
        awaited like any other, resends and link-loss rules included."""
        self._last_volts = volts
        return self._send(self._command(volts, now), now)

    def new_run(self, controller: Controller) -> None:
        """Start counting a new run with ``controller`` on the same link: fresh statistics,
        while the sequence state carries on (the box tells a new command from a resend by
        the sample sequence number it echoes)."""
        self.controller = controller
        self.stats = LinkStats()
        self.malformed = 0
        self.box_fault_seen = False
        self.got_first_sample = False
        self._outstanding = False
        self._consecutive_losses = 0

    @property
    def outstanding(self) -> bool:
        """A command is waiting for its reply."""
        return self._outstanding

    @property
    def deadline(self) -> float:
        """When ``on_timeout`` is due if no sample arrives."""
        return self._sent_at + self.resend_timeout_s if self._outstanding else float("inf")

    def on_timeout(self, now: float) -> bytes | None:
        """Called at or after ``deadline``: the command to resend, or raises LinkLostError."""
        if not self._outstanding or now < self.deadline:
            return None
        self._consecutive_losses += 1
        if self._consecutive_losses >= self.max_consecutive_losses:
            waited = self._consecutive_losses * self.resend_timeout_s
            what = "consecutive commands" if self.resend else "timeouts in a row"
            raise LinkLostError(
                f"link lost: no reply from {self.peer} to {self._consecutive_losses} "
                f"{what} ({waited * 1e3:.0f} ms)"
            )
        if not self.resend:  # a stream transport retransmits by itself: just keep waiting
            self._sent_at = now
            return None
        self.stats.lost += 1
        self.stats.resends += 1
        data = self._last_command
        if self._n_tx >= 7:  # mark the resend in the flags field
            data = self._command(self._last_volts, now, ControlFlags.RESEND)
        return self._send(data, now)

    def stop_commands(self, now: float, count: int = 3) -> list[bytes]:
        """All-zero commands that end the run (flagged STOPPING where the size has flags)."""
        self._outstanding = False
        return [self._command(ZERO_VOLTS, now, ControlFlags.STOPPING) for _ in range(count)]
