"""The whole closed loop: this process runs the host against an emulator subprocess, beside a
raw ping-pong of the same packet sizes between two plain Python processes, measured in the
same run, row by row.

Two drivers: the asyncio host beside a blocking-socket ping-pong (goal: at least 0.8 of its
rate), and the busy-poll host (against the emulator's ``--busy-poll`` UDP path; its TCP stays
on the event loop) beside a ping-pong whose two ends both spin (goal: at least 0.5).

Two devices: SPBS with the wall scene (the emulator's multibody plant, the operator's hand
pushing into the wall), and the null device (identity kinematics, ``devices/null.py``) with
the null scene (no effect: free space) against the emulator's simple plant without a hand,
whose row is the framework's own cost apart from the kinematics, the rendering and the
emulated physics: the goals are for it.

Like with like (docs/design.md, "Performance"): the host side (this process, and the
ping-pong's client) runs on one CPU and the box side (the emulator, and the ping-pong's echo
server) on another, ``--cpus HOST,BOX`` (default 0,1); each row runs the framework (A) and
its baseline (B) alternately, A B A B ..., ``--repeat`` times, each run ``--duration``
seconds, and reports the median of the pairs' ratios with their spread (min..max over the
pairs).

``--page browser|client``: instead, the cost of the live view (``host.web``): each row runs the
loop once with the view served, and a page connects to it and leaves it in turn; the loop's
rate is counted in windows of ``--duration`` seconds with the page connected (A) and without
it (B), ``--repeat`` pairs in ABBA order, and the report gives the median ratio A/B with its
spread. The page is headless Chromium (``browser``, through Playwright, as in the browser
tests) or a websocket client reading every snapshot (``client``), in a process of its own
on the box's CPU, every thread of it (software GL pins its worker threads to CPUs of its own
choosing: they are moved back once the page has loaded): the host's CPU runs the host alone,
loop and view server, as it would beside a browser on a desktop. The page runs at the lowest
CPU priority, ``--page-priority nice`` (nice 19; ``idle``: SCHED_IDLE; ``normal``: as the loop
and the box), set in the page's process before the browser starts so that all its processes
inherit it: the loop and the box are the real-time part, a viewer is not. The report also
gives the CPU the page's processes took while connected (and while on about:blank).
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

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

import host
from bench.pingpong import EchoServer, ping
from bench.pingpong import measure as ping_measure
from bench.timing import (
    Placement,
    add_cpus_argument,
    comma_choices,
    host_placed,
    paired_ratios,
    pin,
    positive_float,
    positive_int,
    report_console,
)
from host.testing import EmulatorProcess
from protocol.errors import ConfigurationError, HapticError
from protocol.layouts import CONTROL_LAYOUTS, SAMPLE_LAYOUTS
from runtime.aio import run as run_async
from runtime.options import add_packet_size_arguments

GOALS = {"asyncio": 0.8, "busy-poll": 0.5}
#: the scene of the null row: a list of no effects, free space (``host.as_scene``)
NULL_SCENE: list = []
#: device -> (the device the host and the emulator run, the scene, what the report calls it,
#: the emulator's physics): SPBS with its multibody plant and the operator's hand pushing into
#: the wall; the null device with the simple plant and no hand, since its row is the
#: framework's own cost, and the emulated physics is the box's work, not the framework's
#: (MuJoCo and the hand took the box's CPU to 0.96 at 10 kHz, and the loop from 12.9 to
#: 7.9-9.8 kHz, when the null row ran them)
CASES = {
    "spbs": ("spbs", "wall", "wall", ("--operator", "wall-push")),
    "null": ("null", NULL_SCENE, "null scene", ("--plant", "simple", "--operator", "idle")),
}
#: the row the goals are for: the framework's own cost
GOAL_CASE = "null"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=2.0,
        metavar="S",
        help="seconds per run, framework and baseline alike (default %(default)g)",
    )
    parser.add_argument(
        "--repeat",
        type=positive_int,
        default=3,
        metavar="N",
        help="framework/baseline pairs per row, run alternately (default %(default)s)",
    )
    parser.add_argument(
        "--transport",
        type=comma_choices("udp", "tcp"),
        default="udp,tcp",
        help="udp, tcp or udp,tcp (default)",
    )
    parser.add_argument(
        "--driver",
        type=comma_choices(*GOALS),
        default="asyncio,busy-poll",
        help="asyncio, busy-poll or asyncio,busy-poll (default)",
    )
    parser.add_argument(
        "--device",
        type=comma_choices(*CASES),
        default="spbs,null",
        help="spbs (with the wall), null (identity kinematics, no force) or spbs,null (default)",
    )
    parser.add_argument(
        "--split",
        action="store_true",
        help="also, in every pair of each asyncio row, three more baselines that tell where "
        "the gap to the raw ping-pong is: the ping-pong with both ends on the event loop "
        "(uvloop), the host alone (against the raw echo server, as a box without a "
        "management channel) and the box alone (the emulator against the raw blocking "
        "client); with the packet sizes without sequence numbers only (8/16, the default)",
    )
    add_cpus_argument(parser)
    add_packet_size_arguments(
        parser, rx_help="sample size the box sends", tx_help="command size the host sends"
    )
    parser.add_argument(
        "--page",
        choices=("none", "browser", "client"),
        default="none",
        help="measure the live view instead: each row with a page open and connected against "
        "the same loop without it, alternately (browser: headless Chromium; client: a "
        "websocket reader); default none",
    )
    parser.add_argument(
        "--page-priority",
        choices=tuple(PAGE_PRIORITIES),
        default="nice",
        help="the CPU priority of the page's processes (--page): nice (nice 19, default), idle "
        "(SCHED_IDLE) or normal (as the loop and the box); a viewer is not the real-time part",
    )
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")


def closed_loop(
    transport: str,
    driver: str,
    rx: int,
    tx: int,
    duration_s: float,
    device: str = "spbs",
    placement: Placement | None = None,
) -> host.RunResult:
    """One run of ``device`` (a key of ``CASES``) against a fresh emulator subprocess, the
    emulator on the box's CPU; the caller places this process."""
    model, scene, _, physics = CASES[device]
    args = ["--device", model, *physics, "--quiet"]
    if driver == "busy-poll" and transport == "udp":
        # both ends spin, like the raw busy-poll ping-pong (the emulator spins on UDP only:
        # a spinning thread would starve its event loop, which serves TCP)
        args.append("--busy-poll")
    with EmulatorProcess(args) as emu:
        if placement is not None:
            pin(emu.proc.pid, placement.box)
        return run_loop(emu, transport, driver, rx, tx, duration_s, device=model, scene=scene)


def run_loop(
    emu: EmulatorProcess | None,
    transport: str,
    driver: str,
    rx: int,
    tx: int,
    duration_s: float,
    *,
    device: str = "spbs",
    scene: object = "wall",
    das: str | None = None,
) -> host.RunResult:
    """One closed-loop run of ``device`` over ``scene``, through the public API: against the
    emulator ``emu``, or (``emu`` None) against the box without a management channel at
    ``das`` (``raw=True``)."""
    if emu is not None:
        where = {"das": emu.das, "mgmt_port": emu.mgmt_port}
    else:
        where = {"das": das, "raw": True, "check_device": False}

    async def go() -> host.RunResult:
        async with host.connect(
            **where,
            device=device,
            transport=transport,
            driver=driver,
            rx_bytes=rx,
            tx_bytes=tx,
            connect_timeout_s=2.0,
        ) as dev:
            return await dev.run(scene, duration_s=duration_s, stability="warn")

    return run_async(go())


def run_wall(
    emu: EmulatorProcess, transport: str, driver: str, rx: int, tx: int, duration_s: float
) -> host.RunResult:
    """One closed-loop run of SPBS against the wall, through the public API."""
    return run_loop(emu, transport, driver, rx, tx, duration_s)


def host_alone(
    transport: str,
    driver: str,
    rx: int,
    tx: int,
    duration_s: float,
    device: str,
    placement: Placement | None,
) -> float:
    """The host's loop rate against the raw echo server (a box that answers at once, as a box
    without a management channel, ``raw=True``), the server on the box's CPU: the host's
    share of the cycle without the emulator's."""
    model, scene, _, _ = CASES[device]
    box_cpu = None if placement is None else placement.box
    with EchoServer(transport, False, tx, rx, box_cpu) as server:
        result = run_loop(
            None, transport, driver, rx, tx, duration_s, device=model, scene=scene,
            das=f"127.0.0.1:{server.port}",
        )  # fmt: skip
    if not result.ok:
        raise HapticError(f"the host against the raw echo server: {result.error}")
    return result.rate_hz


def box_alone(
    transport: str, rx: int, tx: int, duration_s: float, device: str, placement: Placement | None
) -> float:
    """The raw blocking client's round trips a second against the emulator (as the row runs
    it, on the box's CPU): the box's share of the cycle without the host's."""
    model, _, _, physics = CASES[device]
    with EmulatorProcess(["--device", model, *physics, "--quiet"]) as emu:
        if placement is not None:
            pin(emu.proc.pid, placement.box)
        return ping(transport, emu.data_port, rx, tx, duration_s).rate_hz


#: the ``--split`` baselines: JSON key -> what the report calls it
SPLITS = {
    "event_loop": "both ends on the event loop",
    "host_alone": "host alone (raw echo)",
    "box_alone": "box alone (raw client)",
}


def check_split(rx: int, tx: int) -> None:
    """``--split`` needs packets without sequence numbers: the raw echo answers with zeros,
    and the raw client echoes none."""
    if SAMPLE_LAYOUTS[rx].has("seq") or CONTROL_LAYOUTS[tx].has("echo_seq"):
        raise ConfigurationError(
            f"--split needs packet sizes without sequence numbers (8/16), not {rx}/{tx}: the "
            "raw echo server and the raw client carry none"
        )


def measure_row(
    device: str,
    transport: str,
    driver: str,
    rx: int,
    tx: int,
    duration_s: float,
    repeat: int,
    placement: Placement | None,
    step=None,
    split: bool = False,
) -> dict:
    """``repeat`` framework (A) and baseline (B) runs, A B A B ...; ``step(what)`` is told
    what runs next. ``split`` (asyncio rows): each pair also runs the ``SPLITS`` baselines."""
    busy = driver == "busy-poll"
    split = split and not busy
    runs, raws = [], []
    splits: dict[str, list[float]] = {key: [] for key in SPLITS} if split else {}
    for k in range(repeat):
        if step is not None:
            step(f"{device} {transport} {driver}: loop {k + 1}/{repeat}")
        result = closed_loop(transport, driver, rx, tx, duration_s, device, placement)
        if not result.ok:
            raise HapticError(
                f"{device} {transport} {driver}: the loop ended {result.outcome.value}: "
                f"{result.error}"
            )
        runs.append(result)
        if step is not None:
            step(f"{device} {transport} {driver}: raw ping-pong {k + 1}/{repeat}")
        raws.append(ping_measure(transport, rx, tx, duration_s, busy, placement).rate_hz)
        if split:
            if step is not None:
                step(f"{device} {transport} {driver}: split baselines {k + 1}/{repeat}")
            splits["event_loop"].append(
                ping_measure(transport, rx, tx, duration_s, False, placement, True).rate_hz
            )
            splits["host_alone"].append(
                host_alone(transport, driver, rx, tx, duration_s, device, placement)
            )
            splits["box_alone"].append(box_alone(transport, rx, tx, duration_s, device, placement))
    rates = [r.rate_hz for r in runs]
    ratios = paired_ratios(list(zip(rates, raws, strict=True)))
    split_figures = {}
    for key, values in splits.items():
        per_raw = paired_ratios(list(zip(values, raws, strict=True)))
        split_figures[key] = {
            "rate_hz": statistics.median(values),
            "rates_hz": values,
            "per_raw": per_raw["ratio"],
            "per_raw_min": per_raw["ratio_min"],
            "per_raw_max": per_raw["ratio_max"],
        }
    goal = GOALS[driver] if device == GOAL_CASE else None
    return {
        "device": device,
        "scene": CASES[device][2],
        "transport": transport,
        "driver": driver,
        "rx": rx,
        "tx": tx,
        "repeat": repeat,
        "duration_s": duration_s,
        "cpus": None if placement is None else placement.as_dict(),
        "loop_rate_hz": statistics.median(rates),
        "loop_rates_hz": rates,
        "loop_rtt_p50_us": statistics.median([r.rtt_us["p50"] for r in runs]),
        "loop_rtt_p99_us": statistics.median([r.rtt_us["p99"] for r in runs]),
        "raw_rate_hz": statistics.median(raws),
        "raw_rates_hz": raws,
        **ratios,
        "goal": goal,
        "goal_met": None if goal is None else ratios["ratio"] >= goal,
        "lost": sum(r.lost for r in runs),
        "max_force_n": max(r.max_force_n for r in runs),
        "split": split_figures or None,
    }


def measure(
    transports,
    drivers,
    rx: int,
    tx: int,
    duration_s: float,
    *,
    devices=("spbs", "null"),
    repeat: int = 3,
    placement: Placement | None = None,
    step=None,
    split: bool = False,
) -> list[dict]:
    """Every (device, transport, driver) row, this process on the host's CPU throughout."""
    if split:
        check_split(rx, tx)
    rows = []
    with host_placed(placement):
        for device in devices:
            for transport in transports:
                for driver in drivers:
                    rows.append(
                        measure_row(
                            device,
                            transport,
                            driver,
                            rx,
                            tx,
                            duration_s,
                            repeat,
                            placement,
                            step,
                            split,
                        )
                    )
    return rows


# ---- the live view's cost: with and without a page (--page) ------------------------------------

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


#: the page's CPU priority (--page-priority): what the report says, and how it is set
PAGE_PRIORITIES = {
    "idle": "SCHED_IDLE",
    "nice": "nice 19",
    "normal": "normal priority",
}


#: prctl(2) option and capability(7) number: drop a capability from the bounding set
_PR_CAPBSET_DROP = 24
_CAP_SYS_NICE = 23


def drop_priority_raising() -> bool:
    """Drop CAP_SYS_NICE from this process's bounding set, so that the programs it starts
    from now on (the browser) cannot raise their threads' priority above what they inherit.
    Chromium sets its compositor and I/O threads to nice -8 and others to nice 0 where it
    may, which a root process may: then a browser started at nice 19 competes with the box
    at the box's own priority and above. A user's browser on a desktop has no such
    capability. False where the bounding set cannot be changed (not root): there the
    browser could not raise its priority anyway."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    return libc.prctl(_PR_CAPBSET_DROP, _CAP_SYS_NICE, 0, 0, 0) == 0


def lower_priority(priority: str) -> None:
    """This process at ``priority`` (a key of ``PAGE_PRIORITIES``), before it starts the
    page's processes: they inherit it (a browser's children all run below the loop and the
    box, which keep the normal priority), and cannot raise it again
    (``drop_priority_raising``)."""
    if priority == "idle":
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    elif priority == "nice":
        os.nice(19)
    if priority != "normal":
        drop_priority_raising()


def _tree(root: int) -> dict[int, list[str]]:
    """Process ``root`` and every process below it: pid -> the fields of its stat after the
    name."""
    stats: dict[int, list[str]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stats[int(entry)] = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
    found, todo = {}, [root]
    while todo:
        pid = todo.pop()
        if pid in stats:
            found[pid] = stats[pid]
            todo.extend(child for child, fields in stats.items() if int(fields[1]) == pid)
    return found


def keep_tree_on_own_cpus() -> None:
    """Every thread of this process and of the processes below it back onto this process's
    CPUs: software GL (SwiftShader's worker threads in Chromium's GPU process) pins its
    workers to CPUs of its own choosing, the host's among them, whatever the affinity it
    inherited."""
    cpus = os.sched_getaffinity(0)
    for pid in _tree(os.getpid()):
        with contextlib.suppress(OSError):
            for tid in os.listdir(f"/proc/{pid}/task"):
                with contextlib.suppress(OSError):
                    if os.sched_getaffinity(int(tid)) != cpus:
                        os.sched_setaffinity(int(tid), cpus)


def tree_cpu_ticks(root: int) -> dict[int, int]:
    """The CPU time (user + system, clock ticks) of process ``root`` and of every process
    below it (a browser's renderer, GPU and utility processes), by pid."""
    # utime and stime: fields 14 and 15 of stat, 12 and 13 after the name
    return {pid: int(f[11]) + int(f[12]) for pid, f in _tree(root).items()}


class PageProcess:
    """A page on the live view at ``url`` in a process of its own (``python -m bench.loop
    --page-process KIND URL``), told over its stdin to connect (``on``), to leave the view
    (``off``: the websocket closed, a browser on about:blank) and to ``stop``; each command is
    answered once done."""

    def __init__(self, kind: str, url: str, cpu: int | None, priority: str = "normal") -> None:
        self.kind = kind
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "bench.loop", "--page-process", kind, url, priority],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        if cpu is not None:  # before the page starts its own processes: they inherit it
            pin(self.proc.pid, cpu)
        self._expect("connected")

    def _expect(self, word: str) -> str:
        line = self.proc.stdout.readline()
        if not line.startswith(word):
            self.proc.kill()
            why = (self.proc.stderr.read() or line).strip().splitlines()
            raise HapticError(f"the {self.kind} page: {why[-1] if why else 'no answer'}")
        return line

    def set(self, on: bool) -> None:
        self.proc.stdin.write("on\n" if on else "off\n")
        self.proc.stdin.flush()
        self._expect("connected" if on else "off")

    def stop(self) -> tuple[int, float, float, float, float]:
        """End the page; the snapshots it received while connected, for how long (s,
        measured by the page) and the CPU time its processes took meanwhile (s); how long
        it was off (s, loading and leaving the page apart) and their CPU time then."""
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
        return int(words[1]), *(float(w) for w in words[2:6])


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
        async with host.connect(
            emu.das,
            mgmt_port=emu.mgmt_port,
            device=device,
            transport=transport,
            driver=driver,
            rx_bytes=rx,
            tx_bytes=tx,
            connect_timeout_s=2.0,
            web=0,
        ) as dev:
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
    step=None,
    page_priority: str = "normal",
) -> dict:
    """The loop's rate with the page connected and without it, interleaved in one run."""
    model, scene, _, physics = CASES[device]
    args = ["--device", model, *physics, "--quiet"]
    if driver == "busy-poll" and transport == "udp":
        args.append("--busy-poll")
    if step is not None:
        step(f"{device} {transport} {driver}: {pairs} pairs of windows with/without the page")
    with EmulatorProcess(args) as emu:
        if placement is not None:
            pin(emu.proc.pid, placement.box)
        got = page_windows(
            emu, transport, driver, rx, tx, window_s, pairs, device=model, scene=scene,
            page=page, page_cpu=None if placement is None else placement.box,
            page_priority=page_priority,
        )  # fmt: skip
    ratios = got["ratios"]
    return {
        "device": device,
        "scene": CASES[device][2],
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


def print_page_report(rows: list[dict], args: argparse.Namespace) -> None:
    where = "not pinned" if args.cpus is None else str(args.cpus)
    t = Table(
        title=f"closed loop with the live view and a {args.page} page connected "
        f"({PAGE_PRIORITIES[args.page_priority]}), beside the same loop without it, one run: "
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


def _items(text: str) -> list[str]:
    return [item.strip() for item in text.split(",") if item.strip()]


def run(args: argparse.Namespace) -> int:
    transports, drivers, devices = _items(args.transport), _items(args.driver), _items(args.device)
    page = getattr(args, "page", "none")
    split = getattr(args, "split", False)
    if split:
        if page != "none":
            raise ConfigurationError(
                "--split measures the loop, not the live view: not with --page"
            )
        check_split(args.rx_bytes, args.tx_bytes)  # before anything is started
    per_row = args.repeat * (2 + (3 if split else 0))
    total = len(transports) * len(drivers) * len(devices) * (1 if page != "none" else per_row)
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    # on stderr, refreshed twice a second: it shares the host's CPU with what it measures
    console = Console(stderr=True)
    with Progress(*columns, console=console, transient=True, refresh_per_second=2) as progress:
        task = progress.add_task("loop", total=total)
        started = [False]

        def step(what: str) -> None:
            if started[0]:
                progress.advance(task)
            started[0] = True
            progress.update(task, description=what)

        if page != "none":
            rows = []
            with host_placed(args.cpus):
                for device in devices:
                    for transport in transports:
                        for driver in drivers:
                            rows.append(
                                measure_page_row(
                                    device, transport, driver, args.rx_bytes, args.tx_bytes,
                                    args.duration, args.repeat, args.cpus, page, step,
                                    args.page_priority,
                                )
                            )  # fmt: skip
        else:
            rows = measure(
                transports,
                drivers,
                args.rx_bytes,
                args.tx_bytes,
                args.duration,
                devices=devices,
                repeat=args.repeat,
                placement=args.cpus,
                step=step,
                split=split,
            )
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    (print_report if page == "none" else print_page_report)(rows, args)
    return 0


def print_report(rows: list[dict], args: argparse.Namespace) -> None:
    where = "not pinned" if args.cpus is None else str(args.cpus)
    t = Table(
        title=f"closed loop ({args.rx_bytes}/{args.tx_bytes} B) beside a raw ping-pong, same "
        f"run: median of {args.repeat} alternating pairs of {args.duration:g} s, {where}"
    )
    for col in ("device, scene", "transport", "driver", "loop Hz", "rtt p50 us", "rtt p99 us",
                "raw Hz", "ratio", "min..max", "goal"):  # fmt: skip
        t.add_column(col, justify="right")
    for r in rows:
        goal = r["goal"]
        ratio = f"{r['ratio']:.2f}"
        if goal is not None:
            ratio = f"[{'green' if r['goal_met'] else 'red'}]{ratio}[/]"
        t.add_row(
            f"{r['device']}, {r['scene']}",
            r["transport"],
            r["driver"],
            f"{r['loop_rate_hz']:.0f}",
            f"{r['loop_rtt_p50_us']:.0f}",
            f"{r['loop_rtt_p99_us']:.0f}",
            f"{r['raw_rate_hz']:.0f}",
            ratio,
            f"{r['ratio_min']:.2f}..{r['ratio_max']:.2f}",
            "-" if goal is None else f">= {goal}",
        )
    console = report_console()
    console.print(t)
    console.print(
        "ratio: the median over the pairs of loop Hz / raw Hz, each pair a framework run and "
        "then its raw ping-pong (blocking for asyncio, both ends spinning for busy-poll); "
        "min..max: the spread of the pairs' ratios. The goals are for the null row (the "
        "framework's own cost): asyncio >= 0.8, busy-poll >= 0.5."
    )
    split_rows = [r for r in rows if r.get("split")]
    if not split_rows:
        return
    t = Table(title="--split: where the gap is, each baseline / the blocking raw ping-pong")
    for col in ("device, scene", "transport", "loop / raw", *SPLITS.values()):
        t.add_column(col, justify="right")
    for r in split_rows:
        cells = [
            f"{r['split'][key]['per_raw']:.2f} ({r['split'][key]['per_raw_min']:.2f}.."
            f"{r['split'][key]['per_raw_max']:.2f})"
            for key in SPLITS
        ]
        t.add_row(f"{r['device']}, {r['scene']}", r["transport"], f"{r['ratio']:.2f}", *cells)
    console.print(t)
    console.print(
        "Each cell: the median over the pairs of that baseline's rate / the blocking raw "
        "ping-pong's rate in the same pair (min..max). Both ends on the event loop: the floor "
        "of any loop run by event loops on both sides; host alone: the framework's host "
        "against a box that answers at once; box alone: the emulator against a client that "
        "sends at once."
    )


if __name__ == "__main__" and sys.argv[1:2] == ["--page-process"]:
    # the page of ``--page``: python -m bench.loop --page-process browser|client URL PRIORITY
    kind, page_url = sys.argv[2], sys.argv[3]
    lower_priority(sys.argv[4] if len(sys.argv) > 4 else "normal")
    if kind == "client":
        asyncio.run(_page_client(page_url))
    else:
        _page_browser(page_url)
