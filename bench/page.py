"""The live view's cost (``python -m bench loop --page browser|client``): each row runs the
loop once with the view served (``host.web``), and a page connects to it and leaves it in
turn; the loop's rate is counted in windows with the page connected (A) and without it (B),
in ABBA order, and the row gives the median ratio A/B with its spread, the snapshots the
page received and the CPU its processes took.

The page runs in a process of its own (``python -m bench.page --page-process KIND URL
PRIORITY``) on the box's CPU, at a lower CPU priority it cannot raise again
(``bench.placement``): headless Chromium through Playwright (``browser``, as in the browser
tests) or a websocket client reading every snapshot (``client``).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterable

from rich.table import Table

from bench.cases import CASES, box, connect, rows
from bench.placement import (
    PRIORITIES,
    Placement,
    host_placed,
    keep_tree_on_own_cpus,
    lower_priority,
    pin,
    tree_cpu_ticks,
)
from bench.timing import report_console
from host.testing import EmulatorProcess
from protocol.errors import HapticError
from runtime.aio import run as run_async

#: the page's Chromium: headless, offline, no GPU (the browser tests use the same)
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]


class PageProcess:
    """A page on the live view at ``url`` in a process of its own (``python -m bench.page
    --page-process KIND URL``), told over its stdin to connect (``on``), to leave the view
    (``off``: the websocket closed, a browser on about:blank) and to ``stop``; each command is
    answered once done."""

    def __init__(self, kind: str, url: str, cpu: int | None, priority: str = "normal") -> None:
        self.kind = kind
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "bench.page", "--page-process", kind, url, priority],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        if cpu is not None:  # before the page starts its own processes: they inherit it
            pin(self.proc.pid, cpu)
        self._expect("connected")

    def _expect(self, word: str) -> str:
        assert self.proc.stdout is not None and self.proc.stderr is not None  # both PIPE
        line = self.proc.stdout.readline()
        if not line.startswith(word):
            self.proc.kill()
            why = (self.proc.stderr.read() or line).strip().splitlines()
            raise HapticError(f"the {self.kind} page: {why[-1] if why else 'no answer'}")
        return line

    def set(self, on: bool) -> None:
        assert self.proc.stdin is not None  # PIPE
        self.proc.stdin.write("on\n" if on else "off\n")
        self.proc.stdin.flush()
        self._expect("connected" if on else "off")

    def stop(self) -> tuple[int, float, float, float, float]:
        """End the page; the snapshots it received while connected, for how long (s,
        measured by the page) and the CPU time its processes took meanwhile (s); how long
        it was off (s, loading and leaving the page apart) and their CPU time then."""
        assert self.proc.stdin is not None  # PIPE
        try:
            self.proc.stdin.write("stop\n")
            self.proc.stdin.flush()
            line = self._expect("received")
        except (OSError, HapticError):
            return 0, 0.0, 0.0, 0.0, 0.0
        finally:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(30)
            if self.proc.poll() is None:
                self.proc.kill()
        words = line.split()
        # "received N T CPU T_OFF CPU_OFF": a count and four numbers
        return int(words[1]), *(float(w) for w in words[2:6])  # type: ignore[return-value]


def page_windows(
    emu: EmulatorProcess,
    transport: str,
    driver: str,
    rx: int,
    tx: int,
    window_s: float,
    pairs: int,
    *,
    device: str,
    scene: object,
    page: str,
    page_cpu: int | None,
    page_priority: str = "normal",
) -> dict:
    """One run of the loop with the live view served, the page connected and disconnected in
    turn: ``pairs`` pairs of windows of ``window_s`` seconds (with, without; then without,
    with: ABBA, so that a slow drift cancels), each after a settling pause, the loop's rate
    counted in each from its cycle counter."""

    async def go() -> dict:
        async with connect(emu, transport, driver, rx, tx, device=device, web=0) as dev:
            assert dev.web_url is not None  # web=0 serves the live view
            viewer = await asyncio.to_thread(
                PageProcess, page, dev.web_url, page_cpu, page_priority
            )
            run = asyncio.create_task(dev.run(scene, stability="warn"))
            on_rates, off_rates, ratios = [], [], []
            try:
                await asyncio.sleep(PAGE_SETTLE_S + 0.5)  # past the stability guard's cycles
                on = True
                for k in range(pairs):
                    rates = {}
                    for state in (True, False) if k % 2 == 0 else (False, True):
                        if state != on:
                            await asyncio.to_thread(viewer.set, state)
                            on = state
                        await asyncio.sleep(PAGE_SETTLE_S)
                        a = dev.snapshot()
                        await asyncio.sleep(window_s)
                        b = dev.snapshot()
                        rates[state] = (b.cycles - a.cycles) / (b.elapsed_s - a.elapsed_s)
                        if run.done():
                            break
                    if run.done():
                        break
                    on_rates.append(rates[True])
                    off_rates.append(rates[False])
                    ratios.append(rates[True] / rates[False] if rates[False] else 0.0)
            finally:
                dev.stop()
                result = await run
                received, connected_s, cpu_on_s, off_s, cpu_off_s = await asyncio.to_thread(
                    viewer.stop
                )
            if not result.ok or not ratios:
                raise HapticError(
                    f"{device} {transport} {driver}: the loop ended {result.outcome.value}: "
                    f"{result.error}"
                )
            return {
                "with_page_rates_hz": on_rates,
                "without_page_rates_hz": off_rates,
                "ratios": ratios,
                "received": received,
                "connected_s": connected_s,
                "cpu_on_s": cpu_on_s,
                "off_s": off_s,
                "cpu_off_s": cpu_off_s,
            }

    return run_async(go())


#: the pause after the page connects or leaves, before a window is counted (s)
PAGE_SETTLE_S = 0.3


def measure_page_row(
    device: str,
    transport: str,
    driver: str,
    rx: int,
    tx: int,
    window_s: float,
    pairs: int,
    placement: Placement | None,
    page: str,
    step: Callable[[str], None] | None = None,
    page_priority: str = "normal",
) -> dict:
    """The loop's rate with the page connected and without it, interleaved in one run."""
    case = CASES[device]
    if step is not None:
        step(f"{device} {transport} {driver}: {pairs} pairs of windows with/without the page")
    with box(device, transport, driver, placement) as emu:
        got = page_windows(
            emu, transport, driver, rx, tx, window_s, pairs, device=case.model, scene=case.scene,
            page=page, page_cpu=None if placement is None else placement.box,
            page_priority=page_priority,
        )  # fmt: skip
    ratios = got["ratios"]
    return {
        "device": device,
        "scene": case.label,
        "transport": transport,
        "driver": driver,
        "rx": rx,
        "tx": tx,
        "repeat": pairs,
        "duration_s": window_s,
        "page": page,
        "page_priority": page_priority,
        "cpus": None if placement is None else placement.as_dict(),
        "with_page_rate_hz": statistics.median(got["with_page_rates_hz"]),
        "with_page_rates_hz": got["with_page_rates_hz"],
        "without_page_rate_hz": statistics.median(got["without_page_rates_hz"]),
        "without_page_rates_hz": got["without_page_rates_hz"],
        # as the page counted them while connected
        "page_snapshots_per_s": got["received"] / got["connected_s"] if got["connected_s"] else 0.0,
        # the page's processes' CPU (cores) while connected, and while on about:blank
        "page_cpu_cores": got["cpu_on_s"] / got["connected_s"] if got["connected_s"] else 0.0,
        "page_idle_cpu_cores": got["cpu_off_s"] / got["off_s"] if got["off_s"] else 0.0,
        "ratio": statistics.median(ratios),
        "ratio_min": min(ratios),
        "ratio_max": max(ratios),
        "ratios": ratios,
        "goal": 0.95,
        "goal_met": statistics.median(ratios) >= 0.95,
    }


def measure_pages(
    transports: Iterable[str],
    drivers: Iterable[str],
    rx: int,
    tx: int,
    window_s: float,
    *,
    devices: Iterable[str],
    pairs: int,
    placement: Placement | None,
    page: str,
    step: Callable[[str], None] | None = None,
    page_priority: str = "normal",
) -> list[dict]:
    """Every (device, transport, driver) row, this process on the host's CPU throughout."""
    measured = []
    with host_placed(placement):
        for device, transport, driver in rows(devices, transports, drivers):
            row = measure_page_row(
                device, transport, driver, rx, tx, window_s, pairs, placement, page, step,
                page_priority,
            )  # fmt: skip
            measured.append(row)
    return measured


def print_page_report(rows: list[dict], args: argparse.Namespace) -> None:
    where = "not pinned" if args.cpus is None else str(args.cpus)
    t = Table(
        title=f"closed loop with the live view and a {args.page} page connected "
        f"({PRIORITIES[args.page_priority]}), beside the same loop without it, one run: "
        f"median of {args.repeat} pairs of {args.duration:g} s windows, interleaved, {where}"
    )
    for col in ("device, scene", "transport", "driver", "with page Hz", "without Hz",
                "page snapshots/s", "page CPU", "ratio", "min..max", "goal"):  # fmt: skip
        t.add_column(col, justify="right")
    for r in rows:
        colour = "green" if r["goal_met"] else "red"
        t.add_row(
            f"{r['device']}, {r['scene']}",
            r["transport"],
            r["driver"],
            f"{r['with_page_rate_hz']:.0f}",
            f"{r['without_page_rate_hz']:.0f}",
            f"{r['page_snapshots_per_s']:.1f}",
            f"{r['page_cpu_cores']:.2f} ({r['page_idle_cpu_cores']:.2f})",
            f"[{colour}]{r['ratio']:.3f}[/]",
            f"{r['ratio_min']:.3f}..{r['ratio_max']:.3f}",
            f">= {r['goal']}",
        )
    console = report_console()
    console.print(t)
    console.print(
        "ratio: the median over the pairs of windows of the loop's rate with the page connected "
        "/ without it, in one run (ABBA order, a settling pause before each window); the page "
        "runs in a process of its own on the box's CPU, the view's server in a thread of the "
        "host's process, at the priority in the title; page snapshots/s: as the page counted "
        "them while connected; page CPU: the cores its processes took while connected (and "
        "while on about:blank)."
    )


class _PageClock:
    """What a page process counts: the time it was connected and off, and its processes'
    CPU time in each (``tree_cpu_ticks`` of this process: the browser and its children; a
    process that ended in a window loses its last part)."""

    def __init__(self) -> None:
        self.on_s = self.off_s = self.cpu_on_s = self.cpu_off_s = 0.0
        self.received = 0
        self._state: bool | None = None
        self._t = 0.0
        self._ticks: dict[int, int] = {}

    def mark(self, on: bool | None) -> None:
        """The page is now connected (True), off (False), or loading, leaving or ending
        (None: not counted)."""
        t, ticks = time.monotonic(), tree_cpu_ticks(os.getpid())
        cpu = sum(n - self._ticks.get(pid, 0) for pid, n in ticks.items()) / os.sysconf(
            "SC_CLK_TCK"
        )
        if self._state is True:
            self.on_s += t - self._t
            self.cpu_on_s += cpu
        elif self._state is False:
            self.off_s += t - self._t
            self.cpu_off_s += cpu
        self._state, self._t, self._ticks = on, t, ticks

    def report(self) -> None:
        self.mark(None)
        print(
            f"received {self.received} {self.on_s:.3f} {self.cpu_on_s:.3f} {self.off_s:.3f} "
            f"{self.cpu_off_s:.3f}",
            flush=True,
        )


async def _page_client(url: str) -> None:
    """A websocket reader: ``on`` connects (reads every snapshot), ``off`` disconnects."""
    import aiohttp

    loop = asyncio.get_running_loop()
    clock = _PageClock()
    async with aiohttp.ClientSession() as session:
        reader: asyncio.Task | None = None

        async def read(first: asyncio.Future) -> None:
            async with session.ws_connect(url + "ws") as ws:
                async for msg in ws:
                    if msg.type != aiohttp.WSMsgType.TEXT:
                        break
                    json.loads(msg.data)  # read it as the page does
                    clock.received += 1
                    if not first.done():
                        first.set_result(None)

        command = "on"
        while command != "stop":
            if command == "on" and reader is None:
                first = loop.create_future()
                reader = asyncio.create_task(read(first))
                await first
                clock.received -= 1  # the first came before the clock started
                clock.mark(True)
                print("connected", flush=True)
            elif command == "off" and reader is not None:
                clock.mark(False)
                reader.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await reader
                reader = None
                print("off", flush=True)
            command = (await loop.run_in_executor(None, sys.stdin.readline)).strip() or "stop"
        if reader is not None:
            clock.mark(False)
            reader.cancel()
    clock.report()


def _page_browser(url: str) -> None:
    """Headless Chromium: ``on`` loads the page (until its first snapshot), ``off`` goes to
    about:blank (the page's websocket closes)."""
    import tempfile

    from playwright.sync_api import sync_playwright

    chromium = os.environ.get("HAPTICNET_CHROMIUM") or shutil.which("chromium")
    if chromium is None:
        raise SystemExit("no chromium: apt-get install chromium (or set HAPTICNET_CHROMIUM)")
    clock = _PageClock()
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
        browser = pw.chromium.launch_persistent_context(
            profile, executable_path=chromium, args=CHROMIUM_ARGS, headless=True,
            viewport={"width": 1400, "height": 1200},
        )  # fmt: skip
        page = browser.new_page()
        command, loaded = "on", False
        while command != "stop":
            if command == "on" and not loaded:
                clock.mark(None)  # loading is counted in neither
                page.goto(url)
                page.wait_for_function("window.hapticView && window.hapticView.received > 0")
                keep_tree_on_own_cpus()
                loaded = True
                clock.received -= page.evaluate("window.hapticView.received")  # not counted
                clock.mark(True)
                print("connected", flush=True)
            elif command == "off" and loaded:
                clock.received += page.evaluate("window.hapticView.received")
                clock.mark(None)
                page.goto("about:blank")
                clock.mark(False)
                loaded = False
                print("off", flush=True)
            command = sys.stdin.readline().strip() or "stop"
        if loaded:
            clock.received += page.evaluate("window.hapticView.received")
            clock.mark(False)
        browser.close()
    clock.report()


def page_process(kind: str, url: str, priority: str = "normal") -> None:
    """The page of ``PageProcess``: ``kind`` (browser or client) on the view at ``url``, at
    ``priority`` (a key of ``bench.placement.PRIORITIES``), commanded over stdin."""
    lower_priority(priority)
    if kind == "client":
        asyncio.run(_page_client(url))
    else:
        _page_browser(url)


if __name__ == "__main__" and sys.argv[1:2] == ["--page-process"]:
    # python -m bench.page --page-process browser|client URL PRIORITY
    page_process(*sys.argv[2:5])
