"""Soak: the full-rate loop (SPBS and the wall, against an emulator subprocess with the
wall-push operator) for a long time, watching memory and the counters.

Every ``--sample-every`` seconds (default 10) it samples this process' resident memory
(``VmRSS``, /proc/self/status; the peak from ``resource`` where there is no /proc), the
memory tracemalloc sees allocated and still alive since the start, the emulator's resident
memory, and the loop's cycles, rate and losses, with a live progress line on stderr. At the
end it prints the memory slopes (KiB per minute, least squares over the samples after the
warm-up) and checks that the counters agree: every sample the link accepted reached the
scene (samples rendered = cycles), lost <= resends <= lost + late, the box received at least
a command per cycle and no more than the host sent, sent at least every sample the host saw,
and dropped nothing as malformed or foreign. Faults (a watchdog trip: the loop stalled for
20 ms) are listed beside the checks.

The host keeps every cycle's round trip and period for its final percentiles, 16 bytes a
cycle by design; "beyond the record" is memory without them (traced, and resident), the
figure that must stay flat. tracemalloc slows every allocation, so the loop runs slower
than without it: this measures behaviour, not speed (``bench loop`` does that).

Exit status 0 when the run completed and every check holds, 1 otherwise (the failed checks
are named); 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import time
import tracemalloc
from pathlib import Path

from rich.table import Table

import host
from bench.options import (
    add_cpus_argument,
    add_driver_argument,
    add_duration_argument,
    add_json_argument,
    add_packet_sizes,
    add_transport_argument,
    positive_float,
)
from bench.placement import Placement, host_placed, pin
from bench.timing import report_console
from host.rendering.scene import Scene, load_scene
from host.testing import EmulatorProcess
from protocol.errors import ConfigurationError
from runtime.aio import run as run_async

#: bytes the host keeps per cycle by design (a round trip and a period, float64 each)
RECORD_BYTES_PER_CYCLE = 16
#: the longest default warm-up (s); shorter runs warm up for a third of their duration
DEFAULT_WARMUP_S = 60.0
KIB = 1024.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_duration_argument(parser, 600.0, "seconds of loop")
    parser.add_argument(
        "--sample-every",
        type=positive_float,
        default=10.0,
        metavar="S",
        help="seconds between memory samples (default %(default)g)",
    )
    parser.add_argument(
        "--warmup",
        type=positive_float,
        default=None,
        metavar="S",
        help=f"seconds left out of the slopes (default {DEFAULT_WARMUP_S:g}, or a third of "
        "a shorter duration)",
    )
    add_transport_argument(parser)
    add_driver_argument(
        parser, help="the host's driver (default asyncio; busy-poll spins the emulator's UDP too)"
    )
    add_cpus_argument(parser)
    add_packet_sizes(parser)
    add_json_argument(parser, "report")


# ---- memory -------------------------------------------------------------------------------


def rss_kib(pid: int | str = "self") -> float | None:
    """Resident memory of a process (KiB) from /proc; for this process without /proc, its
    peak from ``resource``; None if neither is there."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        text = ""
    for line in text.splitlines():
        if line.startswith("VmRSS:"):
            return float(line.split()[1])
    if pid == "self":
        try:
            import resource
        except ImportError:
            return None
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak / KIB if sys.platform == "darwin" else float(peak)  # bytes on macOS
    return None


def record_bytes(dev: host.HapticDevice) -> int:
    """What the host holds for its per-cycle record now: the allocations of its per-cycle
    arrays (the link core's ``LinkStats``: round trips, periods, and the period errors a
    fixed-rate run keeps, none in this one, which runs free)."""
    stats = dev.link_stats
    return 0 if stats is None else stats.held_bytes


def slope_per_minute(points: list[tuple[float, float]]) -> float | None:
    """Least-squares slope of (t in s, value) per minute; None for fewer than two times."""
    if len(points) < 2:
        return None
    mean_t = sum(t for t, _ in points) / len(points)
    mean_v = sum(v for _, v in points) / len(points)
    sxx = sum((t - mean_t) ** 2 for t, _ in points)
    if sxx <= 0.0:
        return None
    sxy = sum((t - mean_t) * (v - mean_v) for t, v in points)
    return sxy / sxx * 60.0


# ---- the run ------------------------------------------------------------------------------


class CountingScene:
    """A scene that renders ``scene`` and counts the samples that reach it; its effects are
    the stability guard's to judge, as the scene's own."""

    def __init__(self, scene: Scene) -> None:
        self.inner = scene
        self.name = scene.name
        self.dim = scene.dim
        self.effects = scene.effects
        self.calls = 0
        self._force = scene.force

    def force(self, x, v, dt):
        self.calls += 1
        return self._force(x, v, dt)


class _Progress:
    """The live progress line on stderr (rewritten in place on a terminal)."""

    def __init__(self, duration_s: float) -> None:
        self.duration_s = duration_s
        self.tty = sys.stderr.isatty()
        self.width = 0

    def show(self, s: dict) -> None:
        line = (
            f"soak {s['t_s']:5.0f}/{self.duration_s:g} s  cycles {s['cycles']}  "
            f"{s['rate_hz']:.0f} Hz  lost {s['lost']}  rss {_mib(s['rss_kib'])}  traced "
            f"{_mib(s['traced_kib'])} ({_mib(s['beyond_record_kib'])} beyond the record)  "
            f"box rss {_mib(s['box_rss_kib'])}"
        )
        if self.tty:
            sys.stderr.write("\r" + line.ljust(self.width))
            self.width = len(line)
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    def done(self) -> None:
        if self.tty and self.width:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _mib(kib: float | None) -> str:
    return "-" if kib is None else f"{kib / KIB:.1f} MiB"


def _sample(dev, box_pid: int, t0: float) -> dict:
    snap = dev.snapshot()
    traced, peak = tracemalloc.get_traced_memory()
    record = record_bytes(dev)
    sample = {
        "t_s": time.perf_counter() - t0,
        "cycles": snap.cycles,
        "rate_hz": snap.rate_hz,
        "lost": snap.lost,
        "rss_kib": rss_kib(),
        "box_rss_kib": rss_kib(box_pid),
        "traced_kib": traced / KIB,
        "traced_peak_kib": peak / KIB,
        "record_kib": record / KIB,
        "beyond_record_kib": (traced - record) / KIB,
    }
    rss = sample["rss_kib"]
    sample["rss_beyond_record_kib"] = None if rss is None else rss - record / KIB
    return sample


async def _soak(emu: EmulatorProcess, args, samples: list[dict], progress: _Progress):
    async with host.connect(
        emu.das,
        mgmt_port=emu.mgmt_port,
        device="spbs",
        transport=args.transport,
        driver=args.driver,
        rx_bytes=args.rx_bytes,
        tx_bytes=args.tx_bytes,
        connect_timeout_s=2.0,
    ) as dev:
        scene = CountingScene(load_scene("wall", dev.model.scene_dim))
        t0 = time.perf_counter()

        async def sampler() -> None:
            assert emu.proc is not None  # the with block started it
            due = t0
            while True:
                samples.append(_sample(dev, emu.proc.pid, t0))
                progress.show(samples[-1])
                due += args.sample_every
                await asyncio.sleep(max(0.0, due - time.perf_counter()))

        task = asyncio.create_task(sampler())
        try:
            result = await dev.run(scene, duration_s=args.duration, stability="warn")
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
        status = await dev.status()
    return result, status, scene.calls


def warmup_s(args: argparse.Namespace) -> float:
    """The warm-up: ``--warmup``, or the default (``ConfigurationError`` if it leaves no
    time to measure)."""
    warmup = args.warmup if args.warmup is not None else min(DEFAULT_WARMUP_S, args.duration / 3)
    if warmup >= args.duration:
        raise ConfigurationError(
            f"--warmup {warmup:g} s leaves nothing of a {args.duration:g} s soak to measure"
        )
    return warmup


def soak(args: argparse.Namespace) -> dict:
    """The run and its report (see the module docstring); this process on the host's CPU,
    the emulator on the box's."""
    placement: Placement | None = args.cpus
    warmup = warmup_s(args)
    emulator_args = ["--device", "spbs", "--operator", "wall-push", "--quiet"]
    if args.driver == "busy-poll" and args.transport == "udp":
        emulator_args.append("--busy-poll")
    samples: list[dict] = []
    progress = _Progress(args.duration)
    tracemalloc.start()
    try:
        with host_placed(placement), EmulatorProcess(emulator_args) as emu:
            if placement is not None:
                assert emu.proc is not None  # the with block started it
                pin(emu.proc.pid, placement.box)
            result, status, rendered = run_async(_soak(emu, args, samples, progress))
    finally:
        tracemalloc.stop()
        progress.done()
    return report(args, placement, warmup, samples, result, status, rendered)


def report(args, placement, warmup: float, samples, result, status, rendered: int) -> dict:
    after = [s for s in samples if s["t_s"] >= warmup]
    slopes, growth = {}, {}
    for key in ("rss_kib", "rss_beyond_record_kib", "traced_kib", "beyond_record_kib",
                "box_rss_kib"):  # fmt: skip
        points = [(s["t_s"], s[key]) for s in after if s[key] is not None]
        name = key.removesuffix("_kib")
        slopes[name] = slope_per_minute(points)
        growth[name] = points[-1][1] - points[0][1] if len(points) >= 2 else None
    box = dict(status.counters)
    checks = consistency(result, box, rendered)
    names = ("cycles", "lost", "resends", "late", "duplicates", "reordered")
    host_counters = {k: getattr(result, k) for k in names}
    return {
        "duration_s": args.duration,
        "transport": args.transport,
        "driver": args.driver,
        "rx": args.rx_bytes,
        "tx": args.tx_bytes,
        "cpus": None if placement is None else placement.as_dict(),
        "sample_every_s": args.sample_every,
        "warmup_s": warmup,
        "outcome": result.outcome.value,
        "error": result.error,
        "rate_hz": result.rate_hz,
        "rtt_us": result.rtt_us,
        "samples_rendered": rendered,
        "host": host_counters,
        "box": box | {"watchdog_trips": status.watchdog_trips},
        "faults": result.faults,
        "samples": samples,
        "slopes_kib_per_min": slopes,
        "growth_after_warmup_kib": growth,
        "checks": checks,
        "consistent": all(checks.values()),
    }


def consistency(result, box: dict, rendered: int) -> dict[str, bool]:
    """The end-of-run checks, by name (see the module docstring)."""
    cycles, resends = result.cycles, result.resends
    zero_commands = any(f.get("code") == "zero_command" for f in result.faults)
    seen = cycles + result.duplicates + result.late + result.reordered
    # the host sends the start command, one per cycle, its resends and three stopping ones
    sent = 1 + cycles + resends + 3
    return {
        "the run completed": result.outcome is host.Outcome.COMPLETED,
        "samples rendered = cycles": rendered <= cycles if zero_commands else rendered == cycles,
        "lost <= resends <= lost + late": result.lost <= resends <= result.lost + result.late,
        "box valid commands >= cycles": box.get("valid", -1) >= cycles,
        "box valid commands <= commands sent": box.get("valid", math.inf) <= sent,
        "box samples sent >= samples the host saw": (
            box.get("samples_sent", 0) + box.get("duplicate", 0) >= seen
        ),
        "nothing malformed or foreign at the box": (
            box.get("malformed", 1) == 0 and box.get("foreign", 1) == 0
        ),
    }


def run(args: argparse.Namespace) -> int:
    warmup_s(args)  # refused before anything runs
    result = soak(args)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_report(result)
    return 0 if result["consistent"] else 1


def print_report(r: dict) -> None:
    console = report_console()
    where = "not pinned" if r["cpus"] is None else str(Placement(**r["cpus"]))
    t = Table(
        title=f"soak: SPBS, wall, {r['transport']} {r['driver']} {r['rx']}/{r['tx']} B, "
        f"{r['duration_s']:g} s, {where}; memory in MiB"
    )
    for col in ("t s", "cycles", "Hz", "lost", "rss", "traced", "record", "beyond record",
                "box rss"):  # fmt: skip
        t.add_column(col, justify="right")
    for s in r["samples"]:
        t.add_row(
            f"{s['t_s']:.0f}", str(s["cycles"]), f"{s['rate_hz']:.0f}", str(s["lost"]),
            _cell(s["rss_kib"]), _cell(s["traced_kib"]), _cell(s["record_kib"]),
            _cell(s["beyond_record_kib"]), _cell(s["box_rss_kib"]),
        )  # fmt: skip
    console.print(t)
    slopes = ", ".join(
        f"{name} {'-' if v is None else f'{v:+.1f}'}" for name, v in r["slopes_kib_per_min"].items()
    )
    console.print(
        f"memory slope after {r['warmup_s']:g} s of warm-up, KiB per minute (least squares): "
        f"{slopes}"
    )
    console.print(
        f"{r['outcome']}: {r['host']['cycles']} cycles at {r['rate_hz']:.0f} Hz, "
        f"{r['samples_rendered']} samples rendered, lost {r['host']['lost']}, resends "
        f"{r['host']['resends']}; box: {r['box'].get('valid')} valid commands, "
        f"{r['box'].get('samples_sent')} samples sent"
    )
    for name, ok in r["checks"].items():
        console.print(f"  [{'green' if ok else 'red'}]{'ok' if ok else 'FAILED'}[/] {name}")
    for fault in r["faults"]:
        console.print(
            f"  [red]fault[/] ({fault.get('source')}, {fault.get('code')}): {fault.get('cause')}"
        )
    if r["error"]:
        console.print(f"error: {r['error']}")


def _cell(kib: float | None) -> str:
    return "-" if kib is None else f"{kib / KIB:.2f}"
