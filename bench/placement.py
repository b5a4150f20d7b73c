"""Where the processes of a benchmark run: the CPU of the host side and of the box side
(``--cpus``), pinning a process and every thread of it, and, for what runs beside them (the
live view's page, ``bench.page``), a lower CPU priority it cannot raise again and a process
tree kept on its own CPUs.

Where the scheduler puts the host and the box changes a baseline several-fold between runs
(docs/design.md, "Performance"): the benchmarks that cross processes pin them.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass

from protocol.errors import ConfigurationError

# ---- the host's and the box's CPUs ---------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Placement:
    """The CPU of the host side (this process: the host, or the raw ping-pong's client) and
    the CPU of the box side (the emulator subprocess, or the ping-pong's echo server)."""

    host: int
    box: int

    def as_dict(self) -> dict[str, int]:
        return {"host": self.host, "box": self.box}

    def __str__(self) -> str:
        return f"host on CPU {self.host}, box on CPU {self.box}"


def can_pin() -> bool:
    """Whether this platform can pin a process to a CPU (Linux can)."""
    return hasattr(os, "sched_setaffinity") and hasattr(os, "sched_getaffinity")


def default_placement() -> Placement | None:
    """Host on CPU 0 and box on CPU 1, on two different cores; where this process may not
    use both, the first two CPUs it may use (one CPU: both on it); None where nothing can be
    pinned."""
    if not can_pin():
        return None
    cpus = sorted(os.sched_getaffinity(0))
    if 0 in cpus and 1 in cpus:
        return Placement(0, 1)
    return Placement(cpus[0], cpus[1] if len(cpus) > 1 else cpus[0])


def _thread_ids(pid: int) -> list[int]:
    try:
        return [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:  # no /proc: the process' main thread only
        return [pid]


def pin(pid: int, cpu: int) -> None:
    """Every thread of process ``pid`` onto ``cpu`` (threads it starts later inherit it from
    their parent thread). ``ConfigurationError`` if the CPU cannot be used."""
    for tid in _thread_ids(pid):
        try:
            os.sched_setaffinity(tid, {cpu})
        except ProcessLookupError:  # a thread that ended meanwhile
            continue
        except OSError as exc:
            raise ConfigurationError(
                f"--cpus: cannot run process {pid} on CPU {cpu}: {exc.strerror or exc}"
            ) from None


@contextlib.contextmanager
def host_placed(placement: Placement | None) -> Iterator[None]:
    """Inside the block every thread of this process runs on ``placement.host`` (None:
    nothing changes); the threads' CPUs are given back at the end."""
    if placement is None:
        yield
        return
    pid = os.getpid()
    before = {}
    for tid in _thread_ids(pid):
        with contextlib.suppress(OSError):
            before[tid] = os.sched_getaffinity(tid)
    pin(pid, placement.host)
    try:
        yield
    finally:
        everywhere = before.get(pid, os.sched_getaffinity(0))
        for tid in _thread_ids(pid):
            with contextlib.suppress(OSError):
                os.sched_setaffinity(tid, before.get(tid, everywhere))


# ---- what runs beside them: a lower priority, its own CPUs ---------------------------------

#: the CPU priorities of a process that runs beside the loop and the box: what a report calls
#: each (``lower_priority`` sets it)
PRIORITIES = {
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
    return bool(libc.prctl(_PR_CAPBSET_DROP, _CAP_SYS_NICE, 0, 0, 0) == 0)


def lower_priority(priority: str) -> None:
    """This process at ``priority`` (a key of ``PRIORITIES``), before it starts the page's
    processes: they inherit it (a browser's children all run below the loop and the box,
    which keep the normal priority), and cannot raise it again (``drop_priority_raising``)."""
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
