"""Fakes for pure tests without sockets, the project's and a user's: a manual clock, a
3-joint Cartesian device (tip = joint coordinates), a one-wall scene, and a fake board that
records what the box firmware did to it (the emulated hardware's surface)."""

from __future__ import annotations

import numpy as np

from devices.base import (
    ActuatorSpec,
    DeviceModel,
    EncoderSpec,
    ForwardSolution,
    NoValidSolutionError,
)
from protocol.errors import ConfigurationError

ACT = ActuatorSpec(
    torque_constant_nm_per_a=0.02,
    amplifier_gain_a_per_v=2.0,
    current_limit_a=5.0,
    torque_limit_nm=0.1,
)


class CartesianDevice(DeviceModel):
    """Three prismatic-like joints whose coordinates are the tip (m); J = I."""

    name = "cartesian"
    n_joints = 3
    task_dim = 3

    def __init__(self, transmission: float = 1.0) -> None:
        enc = EncoderSpec(counts_per_turn=1000, transmission=transmission)
        super().__init__([enc] * 3, [ACT] * 3, [(-1.0, 1.0)] * 3)
        self.fail_above = None

    def forward(self, q):
        if self.fail_above is not None and q[0] > self.fail_above:
            raise NoValidSolutionError("outside the fake workspace")
        return ForwardSolution(tuple(q))

    def tip(self, q):
        return self.forward(q).tip

    def inverse(self, tip):
        return tuple(tip)

    def tip_jacobian(self, q):
        return np.eye(3)

    def joint_torques(self, q, force):
        return tuple(force)


class WallScene:
    """A spring wall at x = x0 pushing back along -x; ``nan`` makes it return NaN."""

    name = "fake-wall"
    dim = 3

    def __init__(self, x0: float = 0.01, k: float = 1000.0) -> None:
        self.x0 = x0
        self.k = k
        self.nan = False

    def force(self, x, v, dt):
        if self.nan:
            return (float("nan"), 0.0, 0.0)
        depth = x[0] - self.x0
        return (-self.k * depth, 0.0, 0.0) if depth > 0 else (0.0, 0.0, 0.0)


class ManualClock:
    """A clock that moves only when told: pass ``clock.now`` to the pure cores, or the clock
    itself where a callable is wanted."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.now = float(start_s)

    def __call__(self) -> float:
        return self.now

    def advance(self, dt_s: float) -> float:
        if dt_s < 0:
            raise ConfigurationError("a manual clock does not go backwards")
        self.now += dt_s
        return self.now


class FakeBoard:
    """Records what the firmware did to it; counts are settable."""

    #: the device the board drives (None: a board that does not know it)
    device_name: str | None = None

    def __init__(self) -> None:
        self.counts = (0, 0, 0, 0)
        self.applied: list[tuple[float, ...]] = []
        self.zeroed = 0
        self.commanded_current_a = (0.0,) * 4
        self.output_current_a = (0.0,) * 4
        self.clamped = False
        self.folding_back = False
        self.current_limit_a = (5.0,) * 4
        self.advanced_to = 0.0
        self.resets = 0

    def advance(self, now: float) -> None:
        self.advanced_to = now

    def apply_volts(self, volts, now: float, *, advance: bool = True) -> None:
        self.applied.append(tuple(volts))
        self.commanded_current_a = tuple(2.5 * v for v in volts)
        self.output_current_a = self.commanded_current_a

    def zero_outputs(self, now: float) -> None:
        self.zeroed += 1
        self.commanded_current_a = (0.0,) * 4
        self.output_current_a = (0.0,) * 4

    def read_counts(self):
        return self.counts

    def reset_counters(self) -> None:
        self.resets += 1
        self.counts = (0, 0, 0, 0)

    def read_adc(self):
        return (100, 200, 300, 400, 500, 600, 700, 800)

    def adc_volts(self):
        return tuple(c * 5.0 / 4096 for c in self.read_adc())

    def plant_counters(self) -> dict[str, float]:
        """A box's physics counters (``status_reply.plant``); a fake has no physics."""
        return {}

    def set_current_limits(self, limits) -> None:
        if any(x > 12.5 for x in limits):
            raise ConfigurationError("current limit above the amplifier's 12.5 A rating")
        self.current_limit_a = tuple(limits)
