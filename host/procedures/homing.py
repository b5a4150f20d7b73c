"""Homing of a device with relative encoders (the HIPHAD paper, section 4): the first phase of
its control algorithm, run every time the device starts.

Every joint is driven with a bounded torque to its most folded and then its most extended
mechanical stop, its encoder angle recorded at each, the zero taken in the middle of the two
(HIPHAD's first links: +/-68 deg, 136 deg in all), and the platform brought there by a PID on
the joint encoders. The state machine is the device model's (``devices.homing``, built by
``Hiphad.homing()``); this module adds what a host needs around it:

- ``HomingRun``, the pure core: ``step(q, t) -> torques`` until ``finished``; after the state
  machine says every joint has settled, the PID keeps holding for ``hold_s`` while the final
  error is measured; ``report()`` gives the limits, the middle, the encoder offsets that put
  zero there (``offset_counts`` of the device file) and the final error;
- ``home(dev)``, the runner: drives an open ``HapticDevice`` through ``step(torques=...)``,
  one command per sample, with the time of the state; Ctrl-C / SIGTERM stops it
  (``HomingInterrupted``) and leaves zero torques;
- ``write_device_file(source, offsets, out)``: a copy of the device's TOML with each joint's
  ``offset_counts`` set.

The torques go out raw (``step(torques=...)`` adds no gravity compensation): the encoders'
zero is unknown until homing ends, so no model torque can be trusted. The seek torque is
sized above the gravity load instead (``[homing] seek_torque_nm`` of the device file).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from devices.base import DeviceModel
from devices.homing import Homing, HomingPhase
from host.procedures.device_file import with_offset_counts
from host.procedures.device_file import write_device_file as _write
from protocol.errors import ConfigurationError, HapticError
from runtime.aio import stop_on_signals

#: how often a homing starts over after the box latched a fault
MAX_RESTARTS = 3
#: how long the PID keeps holding the middle after every joint settled, while the final
#: error is measured (s)
DEFAULT_HOLD_S = 0.5


class HomingFailedError(HapticError):
    """The device did not home: a joint timed out or measured another range than its
    mechanism's (an obstructed joint, a motor that cannot lift its limb)."""


class HomingInterrupted(HapticError):
    """Ctrl-C or SIGTERM stopped the homing before it finished; zero torques were sent."""


def check_homable(model: DeviceModel) -> None:
    """ConfigurationError unless the device model has a homing procedure."""
    if model.capabilities.homing is None:
        raise ConfigurationError(
            f"device {model.name!r} has no homing procedure (homing is for devices with "
            "relative encoders and mechanical stops, e.g. hiphad)"
        )


@dataclass(frozen=True, slots=True)
class HomingReport:
    """What homing found, per joint. Angles (rad) are in the coordinates of the device model
    homing ran with (its ``offset_counts``); ``offset_counts`` are the encoder offsets that
    put zero at the middle, ``offset_change_counts`` how far they are from the model's."""

    device: str
    lower_rad: tuple[float, ...]
    upper_rad: tuple[float, ...]
    middle_rad: tuple[float, ...]
    offset_counts: tuple[int, ...]
    offset_change_counts: tuple[int, ...]
    #: largest |q - middle| of each joint while the PID held the middle for ``hold_s``
    final_error_rad: tuple[float, ...]
    hold_s: float
    #: from the first command to the end of the hold (s, the states' time)
    duration_s: float
    cycles: int
    #: (time s, joint, phase entered) of every phase change
    events: tuple[tuple[float, int, str], ...]
    #: how often the homing started over after a fault of the box
    restarts: int = 0

    @property
    def range_rad(self) -> tuple[float, ...]:
        return tuple(hi - lo for lo, hi in zip(self.lower_rad, self.upper_rad, strict=True))

    def as_dict(self) -> dict[str, Any]:
        """What ``python -m host home --json`` prints (angles also in degrees)."""
        deg = math.degrees
        return {
            "device": self.device,
            "lower_deg": [round(deg(x), 3) for x in self.lower_rad],
            "upper_deg": [round(deg(x), 3) for x in self.upper_rad],
            "range_deg": [round(deg(x), 3) for x in self.range_rad],
            "middle_deg": [round(deg(x), 3) for x in self.middle_rad],
            "offset_counts": list(self.offset_counts),
            "offset_change_counts": list(self.offset_change_counts),
            "final_error_deg": [round(deg(x), 4) for x in self.final_error_rad],
            "hold_s": self.hold_s,
            "duration_s": round(self.duration_s, 3),
            "cycles": self.cycles,
            "restarts": self.restarts,
        }


class HomingRun:
    """The pure core of one homing: ``step(q, t) -> torques`` (N*m) until ``finished``.
    No clock, no I/O: ``t`` is the state's time (s)."""

    def __init__(
        self,
        model: DeviceModel,
        *,
        hold_s: float = DEFAULT_HOLD_S,
        phase_timeout_s: float | None = None,
    ) -> None:
        check_homable(model)
        if not (math.isfinite(hold_s) and hold_s >= 0):
            raise ConfigurationError(f"hold_s must be a finite number >= 0, got {hold_s!r}")
        self.model = model
        self.hold_s = float(hold_s)
        # the Homable's members (check_homable), which DeviceModel does not declare
        self.homing: Homing = model.homing()  # type: ignore[attr-defined]
        if phase_timeout_s is not None:  # the device file's [homing] phase_timeout_s otherwise
            if not (math.isfinite(phase_timeout_s) and phase_timeout_s > 0):
                raise ConfigurationError(
                    f"phase_timeout_s must be a positive number of seconds, got {phase_timeout_s!r}"
                )
            config = dataclasses.replace(
                model.homing_config,  # type: ignore[attr-defined]  # a Homable's
                phase_timeout_s=phase_timeout_s,
            )
            self.homing = Homing(config, tuple(j.nominal_range for j in self.homing.joints))
        n = model.n_joints
        self._phases = tuple(j.phase for j in self.homing.joints)
        self.events: list[tuple[float, int, str]] = []
        self._start_t: float | None = None
        self._done_t: float | None = None
        self._end_t: float | None = None
        self._errors = [0.0] * n
        self.cycles = 0
        self.finished = False
        #: why it failed (None while it has not)
        self.failure: str | None = None

    @property
    def phases(self) -> tuple[HomingPhase, ...]:
        return self._phases

    def step(self, q: Sequence[float], t: float) -> tuple[float, ...]:
        """The torques for the joints ``q`` (rad) measured at ``t``; zeros once finished or
        failed."""
        n = self.model.n_joints
        if self.finished or self.failure is not None:
            return (0.0,) * n
        if not all(math.isfinite(x) for x in q[:n]):
            return (0.0,) * n  # no valid state this cycle: command nothing
        if self._start_t is None:
            self._start_t = t
        self.cycles += 1
        cmd = self.homing.step(q[:n], t)
        for i, (old, new) in enumerate(zip(self._phases, cmd.phases, strict=True)):
            if old is not new:
                self.events.append((t, i, new.value))
        self._phases = cmd.phases
        if cmd.failed:
            self.failure = "; ".join(self.homing.failures) or "homing failed"
            return (0.0,) * n
        if cmd.done:
            if self._done_t is None:
                self._done_t = t
            # every joint is DONE, so each found its middle
            middle = cast("list[float]", [j.middle for j in self.homing.joints])
            for i in range(n):
                self._errors[i] = max(self._errors[i], abs(q[i] - middle[i]))
            if t - self._done_t >= self.hold_s:
                self.finished = True
                self._end_t = t
                return (0.0,) * n
        return cmd.torques_nm

    def report(self) -> HomingReport:
        """The result; HomingFailedError if it failed or has not finished."""
        if self.failure is not None:
            raise HomingFailedError(f"homing failed: {self.failure}")
        if not self.finished:
            raise HomingFailedError(
                "homing has not finished: phases " + ", ".join(p.name for p in self._phases)
            )
        result = self.homing.result()
        rezeroed = self.model.rezeroed(result)  # type: ignore[attr-defined]  # a Homable's
        offsets = tuple(int(e.offset_counts) for e in rezeroed.encoders)
        before = tuple(int(e.offset_counts) for e in self.model.encoders)
        return HomingReport(
            device=str(self.model.params.get("name") or self.model.name),
            lower_rad=tuple(result.lower_rad),
            upper_rad=tuple(result.upper_rad),
            middle_rad=tuple(result.middle_rad),
            offset_counts=offsets,
            offset_change_counts=tuple(a - b for a, b in zip(offsets, before, strict=True)),
            final_error_rad=tuple(self._errors),
            hold_s=self.hold_s,
            duration_s=(self._end_t or 0.0) - (self._start_t or 0.0),
            cycles=self.cycles,
            events=tuple(self.events),
        )

    def rezeroed_model(self) -> DeviceModel:
        """The device model with the offsets homing found (after ``finished``)."""
        self.report()  # raises if there is nothing to rezero with
        return self.model.rezeroed(self.homing.result())  # type: ignore[attr-defined]  # ditto


async def home(
    dev: Any,
    *,
    hold_s: float = DEFAULT_HOLD_S,
    handle_signals: bool = True,
    on_event: Callable[[float, int, str], None] | None = None,
    max_restarts: int = MAX_RESTARTS,
    phase_timeout_s: float | None = None,
) -> HomingReport:
    """Home the open ``HapticDevice`` ``dev`` (the HIPHAD paper, section 4) and return what
    was found; the device is left with zero torques, however this ends. HomingFailedError if
    a joint failed, HomingInterrupted on Ctrl-C / SIGTERM (with ``handle_signals``).
    ``on_event(t, joint, phase)`` is called at every phase change; ``phase_timeout_s``
    replaces the device file's limit on each phase.

    A fault the box latches meanwhile (its watchdog, after a stall of the link) zeroes its
    outputs, and a joint that stops moving would then look like one at its stop: where the
    samples carry the box's fault flag (16 bytes and more), the fault is cleared and the
    homing starts over, at most ``max_restarts`` times."""
    n = dev.model.n_joints
    zeros = (0.0,) * n
    stop = asyncio.Event()
    restarts = 0
    with stop_on_signals(stop.set, enabled=handle_signals):
        try:
            while True:
                core = HomingRun(dev.model, hold_s=hold_s, phase_timeout_s=phase_timeout_s)
                seen = 0
                state = await dev.read()
                while not core.finished and core.failure is None:
                    if stop.is_set():
                        raise HomingInterrupted(
                            "homing interrupted: zero torques sent, nothing found"
                        )
                    if state.box_fault:
                        break
                    torques = core.step(state.q, state.t)
                    if on_event is not None:
                        for event in core.events[seen:]:
                            on_event(*event)
                    seen = len(core.events)
                    state = await dev.step(torques=torques)
                if not state.box_fault:
                    break
                restarts += 1
                if restarts > max_restarts:
                    raise HomingFailedError(
                        f"homing failed: the box latched a fault {restarts} times "
                        "(see python -m host status)"
                    )
                if on_event is not None:
                    on_event(state.t, -1, "the box latched a fault: cleared, starting over")
                await dev.clear_fault()
        finally:
            with contextlib.suppress(HapticError):
                await dev.step(torques=zeros)
    return dataclasses.replace(core.report(), restarts=restarts)


# ---- the device file ----------------------------------------------------------------------


def with_offsets(text: str, offsets: Sequence[int]) -> str:
    """``text`` of a device file with the offsets homing found in each ``[[joints]]``."""
    return with_offset_counts(text, offsets, "found by homing")


def write_device_file(
    source: str | Path, offsets: Sequence[int], out: str | Path, *, overwrite: bool = False
) -> Path:
    """A copy of the device file with the offsets homing found (``device_file``)."""
    return _write(source, offsets, out, note="found by homing", overwrite=overwrite)
