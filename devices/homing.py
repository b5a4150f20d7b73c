"""Homing of a device with relative encoders (HIPHAD paper, section 4, HIPHAD): drive each joint to
both mechanical limits, compute the middle, go there and hold it with a PID.

A pure state machine: it takes joint angles and the time and returns joint torque
set-points (velocity control with a capped torque while seeking a limit, then a PID on a
ramp to the middle); ``Hiphad.homing()`` builds one for the device's joints.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

from devices.base import DeviceError
from devices.params_common import check_fields, given
from protocol.schema import NonNegative, Positive, Strict


class HomingError(DeviceError):
    """The homing state machine was driven in a way it does not allow, or has no result."""


class HomingPhase(enum.Enum):
    """Where one joint is in the homing procedure."""

    #: velocity-controlled drive to the lower mechanical limit, torque capped
    SEEK_LOWER = "seek_lower"
    #: the same towards the upper limit
    SEEK_UPPER = "seek_upper"
    #: PID on a ramped set-point to the middle of the two limits
    CENTRE = "centre"
    #: settled at the middle; the PID keeps holding it until the caller takes over
    DONE = "done"
    #: gave up (timeout, or the measured range is not the mechanism's); zero torque
    FAILED = "failed"


class HomingEvent(enum.Enum):
    """What happened to a joint during one update."""

    LIMIT_REACHED = "limit_reached"
    RANGE_OK = "range_ok"
    RANGE_MISMATCH = "range_mismatch"
    SETTLED = "settled"
    TIMED_OUT = "timed_out"


#: every legal (phase, event) -> next phase; anything else is a HomingError
HOMING_TRANSITIONS: dict[tuple[HomingPhase, HomingEvent], HomingPhase] = {
    (HomingPhase.SEEK_LOWER, HomingEvent.LIMIT_REACHED): HomingPhase.SEEK_UPPER,
    (HomingPhase.SEEK_UPPER, HomingEvent.RANGE_OK): HomingPhase.CENTRE,
    (HomingPhase.SEEK_UPPER, HomingEvent.RANGE_MISMATCH): HomingPhase.FAILED,
    (HomingPhase.CENTRE, HomingEvent.SETTLED): HomingPhase.DONE,
    (HomingPhase.SEEK_LOWER, HomingEvent.TIMED_OUT): HomingPhase.FAILED,
    (HomingPhase.SEEK_UPPER, HomingEvent.TIMED_OUT): HomingPhase.FAILED,
    (HomingPhase.CENTRE, HomingEvent.TIMED_OUT): HomingPhase.FAILED,
}


@dataclass(frozen=True, slots=True)
class HomingConfig:
    """Homing parameters (the paper gives the procedure, not the numbers; defaults are ours,
    sized for HIPHAD's direct-drive joints and a 1 ms loop)."""

    seek_speed_rad_s: float = 0.5
    seek_velocity_gain_nm_s_per_rad: float = 2.0
    #: torque cap while seeking: above limb 3's gravity load, below the amplifier's limit
    seek_torque_nm: float = 0.40
    #: a joint counts as stopped at a limit below this speed for stall_time_s
    stall_speed_rad_s: float = 0.02
    stall_time_s: float = 0.2
    velocity_filter_s: float = 0.01
    #: accepted difference between the measured and the nominal range of motion
    range_tolerance_rad: float = math.radians(4.0)
    kp_nm_per_rad: float = 3.0
    ki_nm_per_rad_s: float = 10.0
    kd_nm_s_per_rad: float = 0.1
    integral_limit_nm: float = 0.4
    torque_limit_nm: float = 0.45
    #: done once the joint has stayed this close to the middle for settle_time_s (a band held
    #: for a while, not a speed threshold: encoder quantisation makes the speed estimate noisy)
    settle_tolerance_rad: float = math.radians(0.2)
    settle_time_s: float = 0.3
    phase_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        check_fields(self, HomingTable, "hiphad homing")


class HomingTable(Strict, frozen=True, kw_only=True):
    """The ``[homing]`` table of a device file: ``HomingConfig``'s fields and their bounds,
    each optional (an absent key keeps ``HomingConfig``'s default)."""

    seek_speed_rad_s: Positive | None = None
    seek_velocity_gain_nm_s_per_rad: NonNegative | None = None
    seek_torque_nm: Positive | None = None
    stall_speed_rad_s: NonNegative | None = None
    stall_time_s: NonNegative | None = None
    velocity_filter_s: Positive | None = None
    range_tolerance_rad: NonNegative | None = None
    kp_nm_per_rad: NonNegative | None = None
    ki_nm_per_rad_s: NonNegative | None = None
    kd_nm_s_per_rad: NonNegative | None = None
    integral_limit_nm: NonNegative | None = None
    torque_limit_nm: NonNegative | None = None
    settle_tolerance_rad: NonNegative | None = None
    settle_time_s: NonNegative | None = None
    phase_timeout_s: Positive | None = None

    def config(self) -> HomingConfig:
        """The ``HomingConfig`` of this table: the keys given, the defaults for the rest."""
        return HomingConfig(**given(self))


@dataclass(frozen=True, slots=True)
class HomingCommand:
    """One update's output: torque set-points (N*m) and each joint's phase."""

    torques_nm: tuple[float, ...]
    phases: tuple[HomingPhase, ...]

    @property
    def done(self) -> bool:
        return all(p is HomingPhase.DONE for p in self.phases)

    @property
    def failed(self) -> bool:
        return any(p is HomingPhase.FAILED for p in self.phases)


@dataclass(frozen=True, slots=True)
class HomingResult:
    """Limits and middle found, in the encoder's (unreferenced) joint coordinates, rad."""

    lower_rad: tuple[float, ...]
    upper_rad: tuple[float, ...]
    middle_rad: tuple[float, ...]


_SEEK_PHASES = (HomingPhase.SEEK_LOWER, HomingPhase.SEEK_UPPER)
_ACTIVE_PHASES = (HomingPhase.SEEK_LOWER, HomingPhase.SEEK_UPPER, HomingPhase.CENTRE)


def _clamp(x: float, limit: float) -> float:
    return -limit if x < -limit else (limit if x > limit else x)


class JointHoming:
    """Homing of one joint: ``update(angle, now) -> torque``. Pure: no clock, no I/O."""

    __slots__ = (
        "_integral",
        "_last_angle",
        "_last_now",
        "_phase_start",
        "_quiet_since",
        "_reference",
        "_velocity",
        "config",
        "failure",
        "lower",
        "nominal_range",
        "phase",
        "upper",
    )

    def __init__(self, config: HomingConfig, nominal_range_rad: float) -> None:
        self.config = config
        self.nominal_range = nominal_range_rad
        self.phase = HomingPhase.SEEK_LOWER
        self.lower: float | None = None
        self.upper: float | None = None
        self.failure: str | None = None
        self._last_angle: float | None = None
        self._last_now = 0.0
        self._velocity = 0.0
        self._phase_start = 0.0
        self._quiet_since: float | None = None
        self._integral = 0.0
        self._reference = 0.0

    @property
    def middle(self) -> float | None:
        if self.lower is None or self.upper is None:
            return None
        return 0.5 * (self.lower + self.upper)

    def _fire(self, event: HomingEvent, now: float, angle: float) -> None:
        try:
            nxt = HOMING_TRANSITIONS[(self.phase, event)]
        except KeyError:
            raise HomingError(
                f"homing: event {event.name} is not allowed in phase {self.phase.name}"
            ) from None
        self.phase = nxt
        self._phase_start = now
        self._quiet_since = None
        if nxt is HomingPhase.CENTRE:
            self._reference = angle
            self._integral = 0.0

    def _quiet_for(self, now: float, quiet: bool) -> float:
        """How long the joint has been quiet (0 if it is moving)."""
        if not quiet:
            self._quiet_since = None
            return 0.0
        if self._quiet_since is None:
            self._quiet_since = now
        return now - self._quiet_since

    def update(self, angle: float, now: float) -> float:
        """Advance with a new angle measurement (rad) taken at ``now`` (s); returns the torque
        set-point (N*m). Transitions first (timeout, limit reached, settled), then the output
        of the phase the joint is in."""
        c = self.config
        if self._last_angle is None:
            self._last_angle, self._last_now, self._phase_start = angle, now, now
        dt = now - self._last_now
        if dt < 0:
            raise HomingError(f"homing: time went backwards ({self._last_now} -> {now})")
        if dt > 0:
            raw = (angle - self._last_angle) / dt
            self._velocity += dt / (c.velocity_filter_s + dt) * (raw - self._velocity)
        self._last_angle, self._last_now = angle, now
        v = self._velocity

        phase = self.phase
        if phase in _ACTIVE_PHASES and now - self._phase_start > c.phase_timeout_s:
            self.failure = f"timed out after {c.phase_timeout_s:g} s in phase {phase.name}"
            self._fire(HomingEvent.TIMED_OUT, now, angle)
        elif phase in _SEEK_PHASES:
            stopped = self._quiet_for(now, abs(v) < c.stall_speed_rad_s) >= c.stall_time_s
            if stopped and phase is HomingPhase.SEEK_LOWER:
                self.lower = angle
                self._fire(HomingEvent.LIMIT_REACHED, now, angle)
            elif stopped:
                self.upper = angle
                assert self.lower is not None  # SEEK_UPPER comes after SEEK_LOWER found it
                measured = self.upper - self.lower
                if abs(measured - self.nominal_range) <= c.range_tolerance_rad:
                    self._fire(HomingEvent.RANGE_OK, now, angle)
                else:
                    self.failure = (
                        f"measured range {math.degrees(measured):.1f} deg, expected "
                        f"{math.degrees(self.nominal_range):.1f} +/- "
                        f"{math.degrees(c.range_tolerance_rad):.1f} deg (obstructed joint?)"
                    )
                    self._fire(HomingEvent.RANGE_MISMATCH, now, angle)
        elif phase is HomingPhase.CENTRE:
            settled = (
                self._reference == self.middle and abs(angle - self.middle) < c.settle_tolerance_rad
            )
            if self._quiet_for(now, settled) >= c.settle_time_s:
                self._fire(HomingEvent.SETTLED, now, angle)

        phase = self.phase
        if phase in _SEEK_PHASES:
            direction = -1.0 if phase is HomingPhase.SEEK_LOWER else 1.0
            speed_error = direction * c.seek_speed_rad_s - v
            torque = _clamp(c.seek_velocity_gain_nm_s_per_rad * speed_error, c.seek_torque_nm)
        elif phase is HomingPhase.FAILED:
            torque = 0.0
        else:
            torque = self._hold(angle, v, dt)
        return torque

    def _hold(self, angle: float, v: float, dt: float) -> float:
        """PID on a set-point ramped to the middle at the seek speed (CENTRE and DONE)."""
        c = self.config
        target = self.middle
        assert target is not None  # CENTRE and DONE come after both limits were found
        step = c.seek_speed_rad_s * dt
        ref = self._reference
        self._reference = ref = (
            target if abs(target - ref) <= step else ref + math.copysign(step, target - ref)
        )
        error = ref - angle
        if c.ki_nm_per_rad_s > 0:
            bound = c.integral_limit_nm / c.ki_nm_per_rad_s  # integral clamping (anti-windup)
            self._integral = _clamp(self._integral + error * dt, bound)
        torque = (
            c.kp_nm_per_rad * error + c.ki_nm_per_rad_s * self._integral - c.kd_nm_s_per_rad * v
        )
        return _clamp(torque, c.torque_limit_nm)


class Homing:
    """Homing of all joints at once (the axes are decoupled): ``step(q, now) -> HomingCommand``.
    If any joint fails, every joint gets zero torque from then on."""

    __slots__ = ("joints",)

    def __init__(self, config: HomingConfig, nominal_ranges_rad: Sequence[float]) -> None:
        self.joints = tuple(JointHoming(config, r) for r in nominal_ranges_rad)

    def step(self, q: Sequence[float], now: float) -> HomingCommand:
        if len(q) != len(self.joints):
            raise HomingError(f"homing: expected {len(self.joints)} joint angles, got {len(q)}")
        torques = tuple(j.update(float(x), now) for j, x in zip(self.joints, q, strict=True))
        phases = tuple(j.phase for j in self.joints)
        if HomingPhase.FAILED in phases:
            torques = (0.0,) * len(torques)
        return HomingCommand(torques, phases)

    @property
    def failures(self) -> tuple[str, ...]:
        return tuple(f"joint {i}: {j.failure}" for i, j in enumerate(self.joints) if j.failure)

    def result(self) -> HomingResult:
        if not all(j.phase is HomingPhase.DONE for j in self.joints):
            raise HomingError(
                "homing has not finished: phases "
                + ", ".join(j.phase.name for j in self.joints)
                + ("; " + "; ".join(self.failures) if self.failures else "")
            )
        # every joint DONE: each found both limits, so none of these is None
        return HomingResult(
            cast("tuple[float, ...]", tuple(j.lower for j in self.joints)),
            cast("tuple[float, ...]", tuple(j.upper for j in self.joints)),
            cast("tuple[float, ...]", tuple(j.middle for j in self.joints)),
        )
