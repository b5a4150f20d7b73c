"""What the two plants share (``mechanism.Plant``, ``multibody.MultibodyPlant``; docs/design.md,
"The emulated device's physics"):

- the clock: time zero anchored at the start (``start``, or the first ``advance``), the
  time simulated since (``elapsed_s``, on the plant's step grid), the time frozen because a
  gap was too long to simulate (``skipped_s``);
- the operator and its own clock, which stands at zero while it is held (``hold_operator``:
  the box waits with the hand resting on the handle) and runs from ``start_operator`` (when a
  host starts its loop);
- each step's choice of the hand's action: the spring toward the operator's target, a pure
  force (an operator that overrides ``Operator.hand_force``, checked once when it is set), or
  no hand at all; the force saturated at the hand's maximum with its direction kept;
- the motor torques' input (held until the next call, non-finite values taken as zero).

A plant subclass runs its own steps (``_run_to``) and applies the hand its own way.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence

from das_emulator.plant.operator import IdleOperator, Operator, has_hand_force
from das_emulator.plant.params import PlantParams
from devices.base import DeviceModel
from protocol.errors import ConfigurationError


def finite_joints(values: Sequence[float], n: int, what: str) -> list[float]:
    """``values`` as ``n`` floats, or ``ConfigurationError`` naming ``what``."""
    if len(values) != n or not all(math.isfinite(x) for x in values):
        raise ConfigurationError(f"{what} must be {n} finite numbers, got {values!r}")
    return [float(x) for x in values]


def saturation(norm2: float, max_force: float) -> float:
    """The factor that brings a force of squared norm ``norm2`` within ``max_force`` (1.0
    when it is within already): one factor for every axis keeps the force's direction."""
    if norm2 > max_force * max_force:
        return max_force / math.sqrt(norm2)
    return 1.0


class OperatedPlant(ABC):
    """The clock, the operator and the hand's bookkeeping of a plant (see the module)."""

    __slots__ = (
        "_hand_force",
        "_max_force",
        "_n",
        "_no_force",
        "_operator",
        "_operator_from",
        "_pushes",
        "_t0",
        "_target_prev",
        "_task_dim",
        "_tau_motor",
        "device",
        "params",
        "skipped_s",
    )

    def _init_operated(
        self, device: DeviceModel, params: PlantParams, operator: Operator | None
    ) -> None:
        """The shared state; the subclass calls it first in its constructor."""
        n = device.n_joints
        if len(params.joints) != n:
            raise ConfigurationError(
                f"{params.source}: {len(params.joints)} joints, device has {n}"
            )
        self.device = device
        self.params = params
        self.operator = operator if operator is not None else IdleOperator()
        self._n = n
        self._task_dim = device.task_dim
        self._tau_motor: list[float] = [0.0] * n
        self._max_force = params.hand.max_force_n
        self._no_force: tuple[float, ...] = (0.0,) * device.task_dim
        self._hand_force: Sequence[float] = self._no_force
        #: the target of the previous step (the target's velocity), None after a gap
        self._target_prev: Sequence[float] | None = None
        self._t0: float | None = None
        #: the elapsed time at which the operator's clock started (None: held at zero)
        self._operator_from: float | None = 0.0
        self.skipped_s = 0.0

    # ---- the operator -----------------------------------------------------------------------

    @property
    def operator(self) -> Operator:
        """The operator's hand (whether it pushes with a pure force is checked when set)."""
        return self._operator

    @operator.setter
    def operator(self, operator: Operator) -> None:
        self._operator = operator
        self._pushes = has_hand_force(operator)

    def hold_operator(self) -> None:
        """Keep the operator at its time zero (hand at its start target) until
        ``start_operator`` is called: the box waits with the hand resting on the handle."""
        self._operator_from = None

    def start_operator(self) -> None:
        """Start the operator's trajectory from now (no effect if it already runs)."""
        if self._operator_from is None:
            self._operator_from = self.elapsed_s

    def _operator_time(self, elapsed_s: float) -> float:
        """The operator's time when the plant's clock reads ``elapsed_s``."""
        start = self._operator_from
        return 0.0 if start is None else elapsed_s - start

    @property
    def operator_time_s(self) -> float:
        return self._operator_time(self.elapsed_s)

    def gripper_v(self) -> float | None:
        return self._operator.gripper_v(self.operator_time_s)

    def _hand_input(self, t_op: float) -> tuple[Sequence[float] | None, Sequence[float] | None]:
        """The hand's action in a step at operator time ``t_op``: (target, None) for the
        spring toward a target, (None, force) for a pure force, (None, None) for no hand
        (whose force then reads zero)."""
        operator = self._operator
        target = operator.target(t_op)
        if target is not None:
            return target, None
        self._target_prev = None
        push = operator.hand_force(t_op) if self._pushes else None
        if push is None:
            self._hand_force = self._no_force
        return None, push

    @property
    def hand_force(self) -> tuple[float, ...]:
        """The hand's force on the tip in the last step (N; N*m for an rz axis)."""
        return tuple(self._hand_force)

    # ---- the clock --------------------------------------------------------------------------

    def start(self, now: float) -> None:
        """Anchor the step grid (and the operator's time zero) at ``now``."""
        if not math.isfinite(now):
            raise ConfigurationError(f"start time must be finite, got {now!r}")
        self._t0 = float(now)
        self._restart()

    @abstractmethod
    def _restart(self) -> None:
        """Set the subclass's clock back to zero elapsed time."""

    @property
    def started(self) -> bool:
        return self._t0 is not None

    @property
    @abstractmethod
    def elapsed_s(self) -> float:
        """Seconds simulated (and frozen) since start, on the step grid."""

    @property
    def time_s(self) -> float:
        """The time the plant has been advanced to (on the step grid)."""
        return (self._t0 or 0.0) + self.elapsed_s

    def advance(self, now: float) -> int:
        """Run whole steps up to ``now`` (the first call only starts the clock); returns the
        number of steps run. A non-finite ``now`` is ignored."""
        if not math.isfinite(now):
            return 0
        if self._t0 is None:
            self.start(now)
            return 0
        return self._run_to(now - self._t0)

    @abstractmethod
    def _run_to(self, elapsed_s: float) -> int:
        """Run the subclass's whole steps up to ``elapsed_s`` since start."""

    def _froze(self, seconds: float) -> None:
        """``seconds`` were not simulated (a gap longer than ``max_catch_up_s``)."""
        self.skipped_s += seconds
        self._target_prev = None

    # ---- inputs -----------------------------------------------------------------------------

    def set_joint_torques(self, tau: Sequence[float]) -> None:
        """Motor torques at the joints (N*m, or N), held until the next call. Non-finite
        values are taken as zero (the amplifier never produces them)."""
        out = self._tau_motor
        for i in range(self._n):
            t = float(tau[i]) if i < len(tau) else 0.0
            out[i] = t if math.isfinite(t) else 0.0
        self._torques_changed()

    def _torques_changed(self) -> None:  # noqa: B027 - optional hook
        """The subclass's hook after ``set_joint_torques``."""

    @property
    def joint_torques(self) -> tuple[float, ...]:
        """The motor torques being applied."""
        return tuple(self._tau_motor)
