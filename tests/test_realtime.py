"""Real-time priority (``runtime.realtime``): the checks, the calling thread's policy taken and
given back, the host's loop and the emulated box at SCHED_FIFO through the API and the real
command lines, the refusals (no capability, a spinning driver, a bad priority), and the jitter
benchmark's rows at both policies. Timing is measured in bench/, never asserted here."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import threading

import pytest

import host
from bench.placement import drop_priority_raising
from host.testing import EmulatorProcess
from runtime.aio import run as run_async
from runtime.realtime import (
    DEFAULT_REALTIME_PRIORITY,
    RealtimeError,
    check_realtime_allowed,
    check_realtime_priority,
    realtime_priority,
)


def _allowed() -> bool:
    try:
        check_realtime_allowed(DEFAULT_REALTIME_PRIORITY)
    except RealtimeError:
        return False
    return True


needs_realtime = pytest.mark.skipif(
    not _allowed(), reason="this user may not take real-time priority (root runs it: CI does)"
)


def _without_sys_nice() -> None:
    """In the child before exec: no CAP_SYS_NICE after the exec, and an rtprio limit of 0."""
    if os.geteuid() == 0 and not drop_priority_raising():
        raise OSError("cannot drop CAP_SYS_NICE from the bounding set")
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))


def cli(module: str, *args: str, unprivileged: bool = False, timeout: float = 60.0):
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=_without_sys_nice if unprivileged else None,
    )


@pytest.mark.parametrize("good", [None, 1, DEFAULT_REALTIME_PRIORITY, 99])
def test_priorities_from_1_to_99_or_none(good):
    assert check_realtime_priority(good) == good


@pytest.mark.parametrize("bad", [0, 100, -5, True, 1.5, "10", float("nan")])
def test_other_priorities_are_refused_with_their_range(bad):
    with pytest.raises(RealtimeError, match="1"):
        check_realtime_priority(bad)


@needs_realtime
def test_the_calling_thread_alone_takes_the_priority_and_gives_it_back():
    seen = {}

    def worker():
        with realtime_priority(7):
            seen["inside"] = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
            seen["main"] = os.sched_getscheduler(threading.main_thread().native_id)
        seen["after"] = os.sched_getscheduler(0)

    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert seen["inside"] == (os.SCHED_FIFO, 7)
    assert seen["main"] == os.SCHED_OTHER  # Linux schedules threads, not processes
    assert seen["after"] == os.SCHED_OTHER
    with realtime_priority(None):
        assert os.sched_getscheduler(0) == os.SCHED_OTHER


@pytest.mark.skipif(sys.platform != "linux", reason="capabilities and rlimits are Linux's")
@pytest.mark.parametrize(
    "module, args",
    [
        ("host", ["run", "--realtime", "--das", "127.0.0.1:9"]),
        ("host", ["demo", "--realtime", "--duration", "1"]),
        ("das_emulator", ["--realtime"]),
    ],
)
def test_without_the_capability_both_command_lines_refuse_in_one_line(module, args):
    r = cli(module, *args, unprivileged=True)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "refused real-time priority 10" in lines[0]
    assert "CAP_SYS_NICE" in lines[0] and "ulimit -r" in lines[0]


@pytest.mark.parametrize(
    "module, args, fragment",
    [
        ("host", ["run", "--realtime", "--driver", "busy-poll", "--das", "127.0.0.1:9"], "spins"),
        ("host", ["run", "--realtime", "0", "--das", "127.0.0.1:9"], "from 1 to 99"),
        ("host", ["demo", "--realtime", "x"], "whole number"),
        ("host", ["demo", "--realtime", "--driver", "busy-poll"], "spins"),
        ("das_emulator", ["--realtime", "--busy-poll"], "spins"),
        ("das_emulator", ["--realtime", "100"], "from 1 to 99"),
    ],
)
def test_a_spinning_driver_or_a_bad_priority_is_refused_before_anything_starts(
    module, args, fragment
):
    r = cli(module, *args)
    assert r.returncode == 2, r.stderr
    assert fragment in r.stderr
    assert "Traceback" not in r.stderr


@needs_realtime
def test_a_run_at_realtime_priority_renders_from_a_sched_fifo_thread_and_the_box_runs_so():
    policies = set()

    def scene(x, v, dt):  # the scene is computed on the loop's thread, every cycle
        policies.add(os.sched_getscheduler(0))
        return (0.0, 0.0, 0.0)

    with EmulatorProcess(["--operator", "idle", "--realtime"]) as emu:
        assert os.sched_getscheduler(emu.proc.pid) == os.SCHED_FIFO
        assert os.sched_getparam(emu.proc.pid).sched_priority == DEFAULT_REALTIME_PRIORITY

        async def go():
            async with host.connect(emu.das, mgmt_port=emu.mgmt_port, connect_timeout_s=2.0) as d:
                return await d.run(
                    scene, duration_s=0.5, rate_hz=1000, realtime_priority=20, handle_signals=False
                )

        result = run_async(go())
    assert result.ok, result.error
    assert result.cycles > 100
    assert policies == {os.SCHED_FIFO}
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # given back after the run


def test_the_api_refuses_realtime_priority_for_the_busy_poll_driver_before_the_run():
    with EmulatorProcess(["--operator", "idle"]) as emu:

        async def go():
            async with host.connect(
                emu.das, mgmt_port=emu.mgmt_port, driver="busy-poll", connect_timeout_s=2.0
            ) as dev:
                with pytest.raises(RealtimeError, match="spins"):
                    await dev.run("wall", duration_s=0.2, realtime_priority=10)
                with pytest.raises(RealtimeError, match="from 1 to 99"):
                    await dev.run("wall", duration_s=0.2, realtime_priority=0)
                return await dev.run("wall", duration_s=0.2, handle_signals=False)

        result = run_async(go())
    assert result.ok, result.error  # the refusals left the device usable


@needs_realtime
def test_demo_runs_host_and_box_at_realtime_priority():
    r = cli("host", "demo", "--realtime", "--rate", "1000", "--duration", "1", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["cycles"] > 100


@needs_realtime
def test_the_jitter_benchmark_gives_the_bare_baseline_and_both_policies():
    r = cli(
        "bench", "jitter", "--duration", "0.5", "--variants", "bare,plain",
        "--scheduling", "normal,realtime", "--json", timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    got = {(row["variant"], row["driver"], row["scheduling"]) for row in rows}
    assert got == {
        ("bare", "raw", "normal"),
        ("plain", "asyncio", "normal"),
        ("bare", "raw", "realtime"),
        ("plain", "asyncio", "realtime"),
    }
    for row in rows:
        assert row["cycles"] > 100, row
        assert row["periods_over"] >= 0 and row["period_error_max_us"] >= 0.0


def test_a_platform_without_sched_fifo_is_told_so(monkeypatch):
    monkeypatch.delattr(os, "sched_setscheduler")
    with pytest.raises(RealtimeError, match="no SCHED_FIFO"), realtime_priority(10):
        pass
