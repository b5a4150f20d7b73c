"""The kernel timer on the event loop (runtime/ktimer.py), on both loops the project runs
(the default asyncio loop and uvloop), and the asyncio driver's resends kept by it over a
real UDP socket (host/transport.py)."""

from __future__ import annotations

import asyncio
import math
import socket
import statistics
import threading
import time

import pytest

from host.controller import Controller
from host.link import LockStepCore
from host.testing import CartesianDevice, WallScene
from host.transport import TIMER_GRAIN_S, DataLink
from protocol.layouts import CONTROL_LAYOUTS, SAMPLE_LAYOUTS, EncoderSample
from runtime import ktimer
from runtime.aio import loop_factory
from runtime.ktimer import KernelTimer

clock = time.perf_counter

pytestmark = pytest.mark.skipif(
    ktimer._FUNCTIONS is None, reason="no timerfd here (Linux only): loop timers are used"
)

LOOPS = ["asyncio", "uvloop"]


def run_on(kind: str, main):
    """Run ``main()`` on a fresh loop of that kind."""
    with asyncio.Runner(loop_factory=loop_factory(use_uvloop=kind == "uvloop")) as runner:
        return runner.run(main())


@pytest.mark.parametrize("kind", LOOPS)
def test_it_fires_once_at_its_time_and_moves_when_armed_again(kind):
    async def main():
        loop = asyncio.get_running_loop()
        fired: list[float] = []
        timer = KernelTimer(loop, lambda: fired.append(clock()))
        try:
            timer.arm(clock() + 0.200)
            when = clock() + 0.002
            timer.arm(when)  # moved earlier: fires once, at the new time
            await asyncio.sleep(0.010)
            assert len(fired) == 1 and fired[0] >= when
            await asyncio.sleep(0.250)  # the first time is gone with the move
            assert len(fired) == 1
            timer.arm(clock() - 1.0)  # a time past fires at once
            timer_nan = clock()
            await asyncio.sleep(0.005)
            assert len(fired) == 2 and fired[1] >= timer_nan
            timer.arm(math.nan)  # NaN is "at once" too, not a disarm
            await asyncio.sleep(0.005)
            assert len(fired) == 3
        finally:
            timer.close()

    run_on(kind, main)


@pytest.mark.parametrize("kind", LOOPS)
def test_a_disarmed_or_closed_timer_never_fires(kind):
    async def main():
        loop = asyncio.get_running_loop()
        fired: list[float] = []
        timer = KernelTimer(loop, lambda: fired.append(clock()))
        timer.arm(clock() + 0.002)
        timer.disarm()
        await asyncio.sleep(0.020)
        timer.arm(clock() + 0.002)
        timer.close()
        await asyncio.sleep(0.020)
        timer.close()  # twice is harmless
        assert fired == []

    run_on(kind, main)


@pytest.mark.parametrize("kind", LOOPS)
def test_it_keeps_a_sub_millisecond_deadline_that_loop_timers_cannot(kind):
    """300 us ahead, 21 times: the median lateness stays well under the loop timers'
    millisecond grain (uvloop rounds such a delay to 0 ms or 1 ms)."""

    async def main():
        loop = asyncio.get_running_loop()
        late: list[float] = []
        for _ in range(21):
            done = loop.create_future()
            timer = KernelTimer(loop, lambda d=done: d.set_result(clock()))
            when = clock() + 300e-6
            timer.arm(when)
            fired = await done
            timer.close()
            assert fired >= when
            late.append(fired - when)
        return statistics.median(late)

    assert run_on(kind, main) < 0.5 * TIMER_GRAIN_S


def test_without_timerfd_create_gives_none(monkeypatch):
    monkeypatch.setattr(ktimer, "_FUNCTIONS", None)

    async def main():
        assert KernelTimer.create(asyncio.get_running_loop(), lambda: None) is None
        with pytest.raises(OSError, match="timerfd"):
            KernelTimer(asyncio.get_running_loop(), lambda: None)

    run_on("asyncio", main)


# ---- the asyncio driver's resends over a real socket ---------------------------------------


class DroppingBox(threading.Thread):
    """A UDP peer that answers each command with a sample carrying the next seq, except every
    ``drop_every``-th command, which it ignores (as a lost datagram); it records when each
    command arrived and whether it answered it."""

    def __init__(self, drop_every: int = 10) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.drop_every = drop_every
        self.arrivals: list[tuple[float, bool]] = []
        self.stopped = threading.Event()

    def run(self) -> None:
        seq, n = 0, 0
        layout = SAMPLE_LAYOUTS[10]
        while not self.stopped.is_set():
            try:
                _, peer = self.sock.recvfrom(64)
            except TimeoutError:
                continue
            n += 1
            answered = n % self.drop_every != 0
            self.arrivals.append((clock(), answered))
            if answered:
                seq += 1
                self.sock.sendto(layout.encode(EncoderSample((0, 0, 0, 0), seq=seq)), peer)

    def resend_delays(self) -> list[float]:
        """From each ignored command to the next command's arrival (the resend)."""
        a = self.arrivals
        return [a[i + 1][0] - a[i][0] for i in range(len(a) - 1) if not a[i][1]]


async def resend_delays(precise: bool) -> list[float]:
    box = DroppingBox()
    box.start()
    link = DataLink("udp", "127.0.0.1", box.port)
    link.precise_timer = precise
    try:
        await link.connect()
        core = LockStepCore(
            Controller(CartesianDevice(), WallScene()), SAMPLE_LAYOUTS[10], CONTROL_LAYOUTS[24]
        )
        await link.run(core, duration_s=0.3)
        assert core.stats.resends > 0 and core.rto is not None
    finally:
        await link.close()
        box.stopped.set()
        box.join(1.0)
        box.sock.close()
    return box.resend_delays()


@pytest.mark.integration
@pytest.mark.parametrize("kind", LOOPS)
def test_the_asyncio_driver_resends_on_the_learnt_timeout_not_the_loop_grain(kind):
    """Loopback round trips are tens of microseconds, so the learnt timeout is about 0.1 ms:
    with the kernel timer the median resend leaves well within a millisecond of the lost
    command; with loop timers (no timerfd) about ``TIMER_GRAIN_S`` after it (uvloop's clock
    counts whole milliseconds, so a single resend can come earlier: the medians are
    compared)."""
    precise = run_on(kind, lambda: resend_delays(True))
    coarse = run_on(kind, lambda: resend_delays(False))
    assert len(precise) >= 5 and len(coarse) >= 5
    assert statistics.median(precise) < 0.6 * TIMER_GRAIN_S, precise
    assert statistics.median(coarse) >= 0.9 * TIMER_GRAIN_S, coarse
