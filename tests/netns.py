"""Harness for the tests over a real kernel link (tests/test_netns.py): two network namespaces
joined by a veth pair (``bench.loss.NetnsPair``, shared with ``python -m bench loss``: the
box at 10.200.0.1 in ``hn-box-PID-N``, the host at 10.200.0.2 in ``hn-host-PID-N``, both on
ports of their own), iptables rules in the box's namespace, and observers that need no help
from the code under test:

- ``StatusPoller``: a thread that enters the host's namespace (``setns``, that thread only)
  and asks the box for its status over the management channel back to back on one
  connection (optionally its ADC too), each answer stamped with this machine's monotonic
  clock before and after; it never claims the box, so it needs no secret;
- ``WireTap``: a process in the box's namespace reading every frame of the box's veth end
  from a packet socket, stamped by the kernel: the commands as they reach the box (before
  netfilter's INPUT, so the ones a rule drops are seen too) and the replies the box sent
  (after netfilter's OUTPUT, so only those that left);
- ``TimedRestore``: an ``iptables-restore --noflush`` started in advance and waiting on its
  input, so that a set of rules is inserted (or deleted) in one atomic commit at a moment
  known to within that commit's time (``t_write`` .. ``t_done``);
- ``make_realtime``: SCHED_FIFO for the emulator and the poller where a test times the box,
  as a box's firmware runs, so that the load of a shared machine delays neither.

Every clock here is CLOCK_MONOTONIC, which network namespaces share: the emulator's
(``time.monotonic``), the host's (``time.perf_counter``, its recording's ``t0_clock_s``) and
this process's. The box's own times (``uptime_s``, a fault's ``at_s``) are mapped to it
through ``StatusPoller.box_t0``.

Cleanup: ``NetnsPair.close()`` (the fixtures' finalizers, ``atexit`` as a backstop) kills
what runs in the namespaces and removes the rules, the veth pair, the namespaces and the
secret file; everything started in them also gets a parent-death signal, and namespaces
left by a process that was killed outright are removed by the next ``up()``.
"""

from __future__ import annotations

import asyncio
import ctypes
import itertools
import json
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

from bench.loss import (
    BOX_IP,
    DATA_PORT,
    MGMT_PORT,
    DropRule,
    NetnsPair,
    restore_text,
    unavailable_reason,
)
from host.management_client import ManagementClient
from protocol.codes import FaultCode, SampleStatus
from protocol.errors import HapticError
from protocol.layouts import control_layout, sample_layout
from runtime.aio import run as run_async
from runtime.realtime import quiet_gc

CLONE_NEWNET = 0x40000000
SO_TIMESTAMPNS = 35  # asm-generic, x86 and arm alike
SOL_PACKET = 263
PACKET_STATISTICS = 6
PACKET_OUTGOING = 4
ETH_P_ALL = 0x0003  # outgoing frames reach only ETH_P_ALL packet sockets
ETH_P_IP = 0x0800
#: packet sizes the tests use (bench.loss.SIZES): samples with seq and status, commands with
#: an echo and flags
RX_BYTES = TX_BYTES = 24
REPO = Path(__file__).resolve().parents[1]
#: SCHED_FIFO priority of the emulator and the status poller when timing the watchdog (low:
#: the kernel's own real-time threads stay above it)
REALTIME_PRIORITY = 10


def require_netns() -> None:
    """Skip the calling test, with the reason, when namespaces or iptables are unavailable."""
    reason = unavailable_reason()
    if reason is not None:
        pytest.skip(f"real network faults: {reason}")


# ---- entering a namespace from one thread -------------------------------------------------

_libc = ctypes.CDLL(None, use_errno=True)


def enter_netns(name: str) -> None:
    """Move the calling thread (only it) into network namespace ``name``: sockets it creates
    from now on live there. Call it from a thread of one's own, never the main thread."""
    if threading.current_thread() is threading.main_thread():
        raise RuntimeError("enter_netns moves the whole thread: use a thread of your own")
    fd = os.open(f"/run/netns/{name}", os.O_RDONLY)
    try:
        if _libc.setns(fd, CLONE_NEWNET) != 0:
            err = ctypes.get_errno()
            raise OSError(err, f"setns into {name}: {os.strerror(err)}")
    finally:
        os.close(fd)


class _NetnsThread:
    """A bounded worker thread inside a namespace; ``stop()`` ends it and re-raises what
    failed in it."""

    name = "netns worker"

    def __init__(self, netns: str, max_s: float) -> None:
        self.netns = netns
        self.max_s = max_s
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name=self.name, daemon=True)

    def _main(self) -> None:
        try:
            enter_netns(self.netns)
            self._work(time.monotonic() + self.max_s)
        except BaseException as exc:  # reported by stop()
            self._error = exc
        finally:
            self._ready.set()

    def _work(self, deadline: float) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def start(self, ready_timeout_s: float = 15.0):
        self._thread.start()
        if not self._ready.wait(ready_timeout_s):
            self.stop()
            raise TimeoutError(f"{self.name} did not start within {ready_timeout_s:g} s")
        if self._error is not None:
            raise self._error
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(10.0)
        if self._error is not None:
            raise self._error

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def make_realtime(pid: int, priority: int = REALTIME_PRIORITY) -> bool:
    """SCHED_FIFO at ``priority`` for process ``pid``'s threads (0: the calling thread), as a
    real box's firmware runs: the load of a shared machine then delays neither the box's
    watchdog nor an observer. False (and nothing changed) where that is not allowed."""
    param = os.sched_param(priority)
    tids = [0] if pid == 0 else [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    try:
        for tid in tids:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
    except (OSError, AttributeError):
        return False
    return True


# ---- the box's status, polled as fast as the management channel answers -------------------


@dataclass(frozen=True)
class Poll:
    """One status answer: this machine's clock when asked (``t_send``) and answered
    (``t_recv``), the box's clock (``uptime_s``) and what it said."""

    t_send: float
    t_recv: float
    uptime_s: float
    fault: str | None  # the latched fault's FaultCode name
    fault_at_s: float | None  # box uptime when it latched
    output_a: tuple[float, ...]
    commanded_a: tuple[float, ...]
    valid: int
    duplicate: int
    watchdog_trips: int
    owner: str | None
    adc: tuple[int, ...] | None = None

    @property
    def current_zero(self) -> bool:
        return all(i == 0.0 for i in self.output_a) and all(i == 0.0 for i in self.commanded_a)

    @property
    def max_output_a(self) -> float:
        return max(abs(i) for i in self.output_a)


def _from_status(status, t_send: float, t_recv: float, adc=None) -> Poll:
    fault = status.fault
    return Poll(
        t_send=t_send,
        t_recv=t_recv,
        uptime_s=status.uptime_s,
        fault=None if fault is None else FaultCode(fault.code).name,
        fault_at_s=None if fault is None else fault.at_s,
        output_a=tuple(status.output_current_a),
        commanded_a=tuple(status.commanded_current_a),
        valid=status.counters["valid"],
        duplicate=status.counters["duplicate"],
        watchdog_trips=status.watchdog_trips,
        owner=status.owner,
        adc=None if adc is None else tuple(adc.codes),
    )


class StatusPoller(_NetnsThread):
    """Polls the box's status (and with ``adc`` its ADC) from the host's namespace, one
    request at a time on one management connection, for at most ``max_s`` seconds and
    ``max_polls`` answers; ``polls`` grows while it runs. With ``idle_s`` it waits that long
    between answers until ``fast()`` is called (back to back from then on), so that a
    real-time poller takes the machine only when it matters. It never claims the box, so it
    needs no secret even from a box started with ``--secret-file`` (reading the status and
    the ADC needs none), and it does not disturb the host that owns the box."""

    name = "status poller"

    def __init__(
        self,
        pair: NetnsPair,
        *,
        adc: bool = False,
        realtime: bool = False,
        idle_s: float = 0.0,
        max_s: float = 90.0,
        max_polls: int = 10**6,
    ) -> None:
        super().__init__(pair.host, max_s)
        self.adc = adc
        self.realtime = realtime
        self.idle_s = idle_s
        self.max_polls = max_polls
        self.polls: list[Poll] = []
        self._fast = threading.Event()
        if idle_s <= 0:
            self._fast.set()

    def fast(self) -> None:
        """Poll back to back from now on."""
        self._fast.set()

    def _work(self, deadline: float) -> None:
        if self.realtime:
            make_realtime(0)  # this thread only: answers are read the moment they arrive
        with quiet_gc():  # a full collection over thousands of answers would stall it
            run_async(self._session(deadline))

    async def _session(self, deadline: float) -> None:
        box = await ManagementClient.connect(BOX_IP, MGMT_PORT, 5.0)
        try:
            await box.hello("netns test poller")
            clock, polls, stop = time.monotonic, self.polls, self._stop
            while not stop.is_set() and len(polls) < self.max_polls:
                t_send = clock()
                if t_send > deadline:
                    break
                status = await box.status()
                t_recv = clock()
                adc = await box.read_adc() if self.adc else None  # right after the status
                polls.append(_from_status(status, t_send, t_recv, adc))
                self._ready.set()
                if not self._fast.is_set():
                    await asyncio.sleep(self.idle_s)
        finally:
            await box.close()

    # ---- reading the polls ------------------------------------------------------------

    def wait_for(self, predicate: Callable[[Poll], bool], timeout_s: float) -> Poll | None:
        """The first new poll (from now on) that satisfies ``predicate``, or None."""
        start = len(self.polls)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self._thread.is_alive():
            polls = self.polls
            for p in polls[start:]:
                if predicate(p):
                    return p
            start = len(polls)
            time.sleep(0.002)
        return None

    @property
    def box_t0(self) -> float:
        """The box's clock origin on this machine's monotonic clock, from the answer that
        took the least time (its error is at most half that time)."""
        best = min(self.polls, key=lambda p: p.t_recv - p.t_send)
        return (best.t_send + best.t_recv) / 2 - best.uptime_s

    def on_box_clock(self, p: Poll) -> float:
        """When the box composed answer ``p``, on this machine's clock."""
        return self.box_t0 + p.uptime_s

    def gaps_ms(self, polls: Sequence[Poll]) -> list[float]:
        """Time between consecutive answers (box clock), ms."""
        return [(b.uptime_s - a.uptime_s) * 1e3 for a, b in itertools.pairwise(polls)]


def box_status(pair: NetnsPair) -> Poll:
    """One status answer of the box, asked from the host's namespace."""
    poller = StatusPoller(pair, max_polls=1, max_s=15.0)
    poller.start()
    poller.stop()
    return poller.polls[0]


# ---- what crosses the box's veth end ------------------------------------------------------


@dataclass(frozen=True)
class Frame:
    """One datagram of the data port on the box's veth end, kernel-stamped (``t``, this
    machine's monotonic clock): a ``command`` arriving or a ``reply`` leaving."""

    t: float
    kind: str
    values: tuple

    @property
    def volts(self) -> tuple[float, ...]:
        return tuple(self.values[0:4])

    @property
    def is_zero(self) -> bool:
        return all(v == 0.0 for v in self.volts)


class WireTap:
    """Every frame on the box's veth end, read by a packet socket in the box's namespace:
    the data port's datagrams, decoded, in ``frames`` once ``stop()`` has returned.
    ``kernel_drops`` is what the socket itself could not keep (0 for an honest record).

    It runs as a process of its own (``python -m tests.netns tap``), so that reading ten
    thousand frames a second competes neither for this process's interpreter lock with the
    status poller nor with the test; it stops when its input is closed, or after ``max_s``."""

    def __init__(self, pair: NetnsPair, *, max_s: float = 90.0) -> None:
        self.pair = pair
        self.max_s = max_s
        self.frames: list[Frame] = []
        self.kernel_drops = self.kernel_packets = -1
        self.proc: subprocess.Popen | None = None

    def start(self, ready_timeout_s: float = 15.0) -> WireTap:
        argv = [sys.executable, "-m", "tests.netns", "tap", self.pair.box_if, f"{self.max_s:g}"]
        self.proc = self.pair.popen(
            "box",
            argv,
            cwd=REPO,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        ready: list[str] = []
        reader = threading.Thread(target=lambda: ready.append(self.proc.stdout.readline()))
        reader.daemon = True
        reader.start()
        reader.join(ready_timeout_s)
        if not ready or ready[0].strip() != "ready":
            self.proc.kill()
            _out, err = self.proc.communicate(timeout=10)
            raise HapticError(f"the wire tap did not start: {err.strip()[-300:]}")
        return self

    def stop(self, timeout_s: float = 60.0) -> None:
        proc = self.proc
        if proc is None or proc.stdin is None or proc.stdin.closed:
            return
        out, err = proc.communicate(timeout=timeout_s)  # closes its input: the tap stops
        if proc.returncode != 0:
            raise HapticError(f"the wire tap failed ({proc.returncode}): {err.strip()[-300:]}")
        lines = out.splitlines()
        stats = json.loads(lines[-1])
        self.kernel_packets, self.kernel_drops = stats["packets"], stats["drops"]
        self.frames = [Frame(row[0], row[1], tuple(row[2:])) for row in map(json.loads, lines[:-1])]

    def __enter__(self) -> WireTap:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def commands(self, t_from: float = float("-inf"), t_to: float = float("inf")) -> list[Frame]:
        return [f for f in self.frames if f.kind == "command" and t_from <= f.t < t_to]

    def replies(self, t_from: float = float("-inf"), t_to: float = float("inf")) -> list[Frame]:
        return [f for f in self.frames if f.kind == "reply" and t_from <= f.t < t_to]


def _tap_main(ifname: str, max_s: float) -> int:
    """``python -m tests.netns tap IFNAME MAX_S``, run inside the box's namespace: print
    "ready", then, once stdin is closed (or after MAX_S), one JSON line per frame and one
    with the socket's own counters."""
    deadline = time.monotonic() + max_s
    stop = threading.Event()

    def wait_for_eof() -> None:
        sys.stdin.read()
        stop.set()

    threading.Thread(target=wait_for_eof, daemon=True).start()
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    sock.bind((ifname, 0))
    sock.settimeout(0.02)
    command, sample = control_layout(TX_BYTES), sample_layout(RX_BYTES)
    # the kernel stamps frames with the real-time clock: map it to the monotonic one
    offset = time.time() - time.monotonic()
    frames: list[Frame] = []
    print("ready", flush=True)
    while not stop.is_set() and time.monotonic() < deadline and len(frames) < 5 * 10**6:
        try:
            data, anc, _flags, addr = sock.recvmsg(2048, socket.CMSG_SPACE(16))
        except TimeoutError:
            continue
        frame = _decode(data, anc, addr, offset, command, sample)
        if frame is not None:
            frames.append(frame)
    packets, drops = struct.unpack("II", sock.getsockopt(SOL_PACKET, PACKET_STATISTICS, 8))
    sock.close()
    out = sys.stdout
    for f in frames:
        out.write(json.dumps([f.t, f.kind, *f.values]) + "\n")
    out.write(json.dumps({"packets": packets, "drops": drops}) + "\n")
    out.flush()
    return 0


def _decode(data: bytes, anc, addr, offset: float, command, sample) -> Frame | None:
    """A command arriving at the box or a reply leaving it, or None for any other frame."""
    if len(data) < 14 + 20 + 8 or struct.unpack_from("!H", data, 12)[0] != ETH_P_IP:
        return None
    ip = data[14:]
    ihl = (ip[0] & 0x0F) * 4
    if ip[9] != socket.IPPROTO_UDP:
        return None
    sport, dport = struct.unpack_from("!HH", ip, ihl)
    payload = ip[ihl + 8 :]
    t = None
    for level, kind, blob in anc:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(blob) >= 16:
            sec, nsec = struct.unpack_from("qq", blob)
            t = sec + nsec * 1e-9 - offset
    if t is None:
        t = time.monotonic()
    outgoing = addr[2] == PACKET_OUTGOING
    if dport == DATA_PORT and not outgoing and len(payload) == command.size:
        return Frame(t, "command", command.unpack(payload))
    if sport == DATA_PORT and outgoing and len(payload) == sample.size:
        return Frame(t, "reply", sample.unpack(payload))
    return None


def reply_has_fault(frame: Frame) -> bool:
    return bool(frame.values[6] & SampleStatus.FAULT)


# ---- rules committed at a known moment ----------------------------------------------------


class TimedRestore:
    """``iptables-restore --noflush`` started now in the box's namespace, waiting on its
    input; ``commit()`` writes the rules (``action`` ``-I`` inserts, ``-D`` deletes) and
    waits: the commit happened between ``t_write`` and ``t_done``."""

    def __init__(self, pair: NetnsPair, rules: Sequence[DropRule], action: str) -> None:
        self.text = restore_text(rules, action)
        self.proc = pair.popen(
            "box",
            ["iptables-restore", "-w", "--noflush"],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.t_write = self.t_done = float("nan")

    def commit(self, timeout_s: float = 10.0) -> TimedRestore:
        assert self.proc.stdin is not None
        self.t_write = time.monotonic()
        self.proc.stdin.write(self.text)
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout_s)
        finally:
            self.t_done = time.monotonic()
        assert self.proc.stderr is not None
        err = self.proc.stderr.read()
        self.proc.stderr.close()
        if self.proc.returncode != 0:
            raise HapticError(f"iptables-restore failed: {err.strip()}\n{self.text}")
        return self


# ---- scenes and recordings ----------------------------------------------------------------


def pressing_scene(directory: Path) -> str:
    """A scene file with a spring whose anchor is 5 mm from the SPBS tip's home, where the
    ``hold`` operator keeps the tip: the host commands a steady 5 N (and the box drives a
    steady current) from the moment the stability guard arms the scene, so that any torque
    the box applied would show."""
    path = directory / "pressing-spring.toml"
    path.write_text(
        'name = "pressing-spring"\n'
        'description = "a spring anchored 5 mm from the held tip: a steady pull"\n'
        "dim = 3\n\n"
        "[[effects]]\n"
        'type = "spring"\n'
        'name = "pull"\n'
        "anchor_m = [0.35, 0.0, 0.005]\n"
        "stiffness_n_per_m = 1000.0\n"
        "damping_ns_per_m = 0.5\n",
        encoding="utf-8",
    )
    return str(path)


def recorded_commands(path: Path) -> tuple[list[float], list[bool]]:
    """(t on this machine's monotonic clock, torque non-zero) per cycle of a recording."""
    from runtime.recording import read_recording

    meta, cols = read_recording(path)
    t0 = float(meta["t0_clock_s"])
    taus = [cols[f"tau{i}"] for i in range(4)]
    times = [t0 + float(t) for t in cols["t"]]
    nonzero = [any(abs(float(c[k])) > 0.0 for c in taus if c[k] == c[k]) for k in range(len(times))]
    return times, nonzero


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "tap":
        sys.exit(_tap_main(sys.argv[2], float(sys.argv[3])))
    sys.exit("usage: python -m tests.netns tap IFNAME MAX_S (inside the box's namespace)")
