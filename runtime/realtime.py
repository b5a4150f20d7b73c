"""Keeping the garbage collector and the machine's other work off the real-time path.

The loop's per-cycle work allocates small tuples and frees them at once (no reference
cycles), so CPython's generational collector only adds pauses: a gen-0 pass every ~700
allocations and, now and then, a full pass of several milliseconds that shows up in the
p99.9 round trip. ``quiet_gc()`` freezes what start-up allocated (it is never scanned again)
and switches automatic collection off for the run, restoring it afterwards.

``realtime_priority(priority)`` runs the calling thread under Linux's ``SCHED_FIFO`` at
``priority`` (1-99) inside a block. At the normal policy the scheduler lets the kernel's own
threads take the loop's CPU for milliseconds: on the project's 2-core virtual machine a bare
Python loop paced at 1 kHz, with nothing of this project in it, missed its deadline by 1-4 ms
every 0.512 s while the other core was busy (the memory monitor ``kdamond`` ran on its CPU),
and not once at ``SCHED_FIFO`` (docs/reliability.md). A thread at that policy runs until it
sleeps or blocks, so it is for a loop that waits for its packets or its deadlines, never for
a spinning one. Taking it needs root, ``CAP_SYS_NICE`` or an ``rtprio`` limit (``ulimit -r``).
"""

from __future__ import annotations

import contextlib
import gc
import os
from collections.abc import Iterator
from typing import overload

from protocol.errors import ConfigurationError

#: the SCHED_FIFO priority a bare ``--realtime`` takes: above every normal thread, below the
#: kernel's own real-time threads (which run at 50 and 99)
DEFAULT_REALTIME_PRIORITY = 10
MIN_REALTIME_PRIORITY = 1
MAX_REALTIME_PRIORITY = 99


class RealtimeError(ConfigurationError):
    """The real-time priority asked for is invalid or refused by the system."""


@overload
def check_realtime_priority(priority: None, what: str = ...) -> None: ...
@overload
def check_realtime_priority(priority: int, what: str = ...) -> int: ...
@overload
def check_realtime_priority(priority: object, what: str = ...) -> int | None: ...
def check_realtime_priority(priority: object, what: str = "realtime_priority") -> int | None:
    """``priority`` as an int in 1..99, or None (the normal policy); RealtimeError otherwise."""
    if priority is None:
        return None
    if isinstance(priority, bool) or not isinstance(priority, int):
        raise RealtimeError(
            f"{what} must be a whole number from {MIN_REALTIME_PRIORITY} to "
            f"{MAX_REALTIME_PRIORITY} (or none), got {priority!r}"
        )
    if not MIN_REALTIME_PRIORITY <= priority <= MAX_REALTIME_PRIORITY:
        raise RealtimeError(
            f"{what} must be from {MIN_REALTIME_PRIORITY} to {MAX_REALTIME_PRIORITY}, "
            f"got {priority}"
        )
    return priority


def _require_fifo(what: str) -> None:
    if not all(hasattr(os, name) for name in ("sched_setscheduler", "sched_getscheduler")):
        raise RealtimeError(f"{what}: this platform has no SCHED_FIFO (Linux has)")


def _set_fifo(priority: int, what: str) -> None:
    _require_fifo(what)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        raise RealtimeError(
            f"{what}: the system refused real-time priority {priority}: run as root, or give "
            f"the user CAP_SYS_NICE or an rtprio limit of at least {priority} (ulimit -r)"
        ) from None
    except OSError as exc:
        raise RealtimeError(
            f"{what}: real-time priority {priority}: {exc.strerror or exc}"
        ) from None


def spinning_refusal(what: str, spinner: str) -> RealtimeError:
    """The one refusal of real-time priority for code that spins (``spinner``: which): a
    SCHED_FIFO thread that never sleeps would take its core from everything else."""
    return RealtimeError(
        f"{what} is not for {spinner}: it spins, and at real-time priority it would take its "
        "core from everything else"
    )


def check_realtime_allowed(priority: int | None, what: str = "realtime_priority") -> None:
    """RealtimeError now, before any connection, if the calling thread could not take
    ``priority`` (it is taken and given back at once)."""
    if priority is None:
        return
    with realtime_priority(priority, what):
        pass


def set_process_realtime(priority: int | None, what: str = "--realtime") -> None:
    """The calling thread at SCHED_FIFO ``priority`` for good (None: nothing changes); the
    threads it starts afterwards inherit it. For a process that is the real-time part as a
    whole (the emulated box), called before it starts its threads."""
    if priority is not None:
        _set_fifo(check_realtime_priority(priority, what), what)


@contextlib.contextmanager
def realtime_priority(priority: int | None, what: str = "realtime_priority") -> Iterator[None]:
    """The calling thread (not the process: Linux schedules threads) at SCHED_FIFO
    ``priority`` inside the block, its policy before given back after; None: nothing
    changes. RealtimeError if it cannot be taken."""
    priority = check_realtime_priority(priority, what)
    if priority is None:
        yield
        return
    _require_fifo(what)
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    _set_fifo(priority, what)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, param)


@contextlib.contextmanager
def quiet_gc() -> Iterator[None]:
    """No automatic garbage collection inside the block; a full collection after it."""
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()
        gc.collect()
