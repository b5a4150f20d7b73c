"""A kernel timer for the event loop, to the microsecond: Linux's ``timerfd`` (through the C
library; ``os.timerfd_create`` arrives only in Python 3.13) watched by ``loop.add_reader``.

Event-loop timers have a millisecond grain (uvloop and libuv count whole milliseconds; the
default loop's epoll rounds its timeout up to one), so a deadline a few hundred microseconds
away fires up to a millisecond late. A ``KernelTimer`` fires within tens of microseconds of
its time, on the loop's own thread. Each ``arm`` is a system call that reprograms the CPU's
timer (a few microseconds, more in a virtual machine), so it is for deadlines that must be
kept, not for every callback.

``KernelTimer.create(loop, callback)`` returns None where there is no timerfd (not Linux, or
a C library without it): the caller keeps its loop timers there. Times are absolute, on
``time.perf_counter``'s clock, which is CLOCK_MONOTONIC on Linux (checked at creation).
"""

from __future__ import annotations

import asyncio
import ctypes
import ctypes.util
import os
import sys
import time
from collections.abc import Callable

_CLOCK_MONOTONIC = 1
_TFD_NONBLOCK = os.O_NONBLOCK
_TFD_CLOEXEC = getattr(os, "O_CLOEXEC", 0o2000000)
_TFD_TIMER_ABSTIME = 1


def _timerfd_functions() -> tuple[Callable[..., int], Callable[..., int]] | None:
    """``(timerfd_create, timerfd_settime)`` of the C library, or None."""
    if not sys.platform.startswith("linux"):
        return None
    if time.get_clock_info("perf_counter").implementation != "clock_gettime(CLOCK_MONOTONIC)":
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        create, settime = libc.timerfd_create, libc.timerfd_settime
    except (OSError, AttributeError):
        return None
    create.argtypes = [ctypes.c_int, ctypes.c_int]
    settime.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
    return create, settime


_FUNCTIONS = _timerfd_functions()


class KernelTimer:
    """One timerfd on one loop: ``arm(when)`` (absolute ``perf_counter`` seconds) makes the
    loop call ``callback()`` once at that time; arming again moves it; ``disarm`` cancels it;
    ``close`` releases it."""

    __slots__ = ("_addr", "_armed", "_callback", "_fd", "_loop", "_settime", "_spec")

    def __init__(self, loop: asyncio.AbstractEventLoop, callback: Callable[[], None]) -> None:
        if _FUNCTIONS is None:
            raise OSError("no timerfd here (Linux only)")
        create, self._settime = _FUNCTIONS
        fd = create(_CLOCK_MONOTONIC, _TFD_NONBLOCK | _TFD_CLOEXEC)
        if fd < 0:
            err = ctypes.get_errno()
            raise OSError(err, f"timerfd_create: {os.strerror(err)}")
        self._fd = fd
        self._loop = loop
        self._callback = callback
        # struct itimerspec: it_interval (0: one shot), it_value; each a (seconds, ns) pair
        self._spec = (ctypes.c_long * 4)()
        self._addr = ctypes.addressof(self._spec)
        self._armed = False
        loop.add_reader(fd, self._fired)

    @classmethod
    def create(
        cls, loop: asyncio.AbstractEventLoop, callback: Callable[[], None]
    ) -> KernelTimer | None:
        """A timer, or None where the kernel or the C library has no timerfd."""
        if _FUNCTIONS is None:
            return None
        try:
            return cls(loop, callback)
        except OSError:
            return None

    def arm(self, when: float) -> None:
        """Fire at ``when`` (``time.perf_counter`` seconds; a time past fires at once)."""
        if not when > 0.0:  # also NaN: a zero it_value would disarm instead
            when = 1e-9
        spec = self._spec
        seconds = int(when)
        spec[2] = seconds
        spec[3] = int((when - seconds) * 1e9)
        self._set()
        self._armed = True

    def disarm(self) -> None:
        if self._armed:
            spec = self._spec
            spec[2] = spec[3] = 0
            self._set()
            self._armed = False

    def close(self) -> None:
        fd, self._fd = self._fd, -1
        if fd >= 0:
            self._armed = False
            try:
                self._loop.remove_reader(fd)
            except RuntimeError:  # its loop is already closed
                pass
            finally:
                os.close(fd)

    def _set(self) -> None:
        if self._settime(self._fd, _TFD_TIMER_ABSTIME, self._addr, None) != 0:
            err = ctypes.get_errno()
            raise OSError(err, f"timerfd_settime: {os.strerror(err)}")

    def _fired(self) -> None:
        try:
            os.read(self._fd, 8)  # the expiry count; reading re-arms the fd's readiness
        except BlockingIOError:
            return  # moved or disarmed after it had become ready
        self._armed = False
        self._callback()
