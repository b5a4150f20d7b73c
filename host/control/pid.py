"""A discrete PID with integral clamping and an additive feedforward, as a pure core.

The planar-robot report (section II.D, Fig. 4) closes each motor's velocity with a PID plus
a friction feedforward, and (section II.E, Fig. 6) its task-space loop with a PID; both use
integral clamping against wind-up (section II.E). This is that controller, one channel:

    u = ff + kp e + clamp(ki * integral(e dt), +-integral_limit) + kd de/dt

then limited to +-``output_limit``. The integral is stored as the integral *term* (already
multiplied by ki), so changing ki does not step the output, and clamping it is exact. The
derivative is of the error, by backward difference (zero on the first update). Every update
takes its own time step ``dt`` (s): the core owns no clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from protocol.errors import ConfigurationError


@dataclass(frozen=True, slots=True)
class PidGains:
    """Gains of one channel, in the channel's own units (output per error, per error*s,
    per error/s); ``integral_limit`` bounds the integral term and ``output_limit`` the
    output, both in output units (inf: none)."""

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    integral_limit: float = math.inf
    output_limit: float = math.inf

    def __post_init__(self) -> None:
        for name, value in (("kp", self.kp), ("ki", self.ki), ("kd", self.kd)):
            if not (math.isfinite(value) and value >= 0):
                raise ConfigurationError(f"PID gain {name} must be finite and >= 0, got {value}")
        for name, value in (
            ("integral_limit", self.integral_limit),
            ("output_limit", self.output_limit),
        ):
            if math.isnan(value) or value < 0:
                raise ConfigurationError(f"PID {name} must be >= 0, got {value}")

    def scaled(self, factor: float) -> PidGains:
        """The same controller with output units multiplied by ``factor`` (a unit change)."""
        return PidGains(
            self.kp * factor,
            self.ki * factor,
            self.kd * factor,
            self.integral_limit * factor,
            self.output_limit * factor,
        )


class Pid:
    """One PID channel; ``update(error, dt, feedforward)`` -> output."""

    __slots__ = ("_previous", "gains", "integral")

    def __init__(self, gains: PidGains) -> None:
        self.gains = gains
        #: the integral term ki * integral(e dt), clamped to +-integral_limit
        self.integral = 0.0
        self._previous: float | None = None

    def reset(self) -> None:
        self.integral = 0.0
        self._previous = None

    def update(self, error: float, dt: float, feedforward: float = 0.0) -> float:
        if not (dt > 0 and math.isfinite(dt)):
            raise ConfigurationError(f"PID time step must be positive and finite, got {dt}")
        g = self.gains
        lim = g.integral_limit
        self.integral = min(lim, max(-lim, self.integral + g.ki * error * dt))
        derivative = 0.0 if self._previous is None else (error - self._previous) / dt
        self._previous = error
        u = feedforward + g.kp * error + self.integral + g.kd * derivative
        return min(g.output_limit, max(-g.output_limit, u))


class PidBank:
    """Independent PID channels updated together (one per joint or task coordinate)."""

    __slots__ = ("channels",)

    def __init__(self, gains: Sequence[PidGains]) -> None:
        self.channels = tuple(Pid(g) for g in gains)

    def reset(self) -> None:
        for c in self.channels:
            c.reset()

    def update(
        self,
        errors: Sequence[float],
        dt: float,
        feedforward: Sequence[float] | None = None,
    ) -> tuple[float, ...]:
        ff = (0.0,) * len(self.channels) if feedforward is None else feedforward
        return tuple(c.update(e, dt, f) for c, e, f in zip(self.channels, errors, ff, strict=True))
