"""The one interface every device model implements (docs/design.md, "Device models").

A device model turns encoder counts into joint coordinates (SI: rad, or m for a prismatic
joint), runs forward and inverse kinematics, gives the tip Jacobian, and maps a Cartesian force
at the tip to joint torques (tau = J^T F, with the device's own paper formula where it has one).

Two paths, measured in ``bench kinematics``:
- the plain-float path (``tip``, ``joint_torques``) is what the 1 kHz loop calls: tuples of
  floats, no numpy on tiny vectors (docs/design.md, "Performance");
- the numpy path (``forward``, ``tip_jacobian``, ``jacobian``) is for tools, tests and the CLI.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from devices.capabilities import Capabilities
from protocol.counts import unwrap_int16_all
from protocol.errors import ConfigurationError

TWO_PI = 2.0 * math.pi


class DeviceError(ConfigurationError):
    """A device model was asked for something it cannot do (bad input, out of range)."""


class UnknownDeviceError(DeviceError, KeyError):
    """No device of that name is shipped and no such parameter file exists."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class NoValidSolutionError(DeviceError):
    """Forward or inverse kinematics found no solution inside the device's workspace."""


class SingularityError(DeviceError):
    """The configuration is too close to a singularity to map a force safely."""


class JointLimitError(DeviceError):
    """A joint coordinate lies outside the device's joint limits."""


@dataclass(frozen=True, slots=True)
class EncoderSpec:
    """One axis' encoder: counts to a joint coordinate and back.

    ``counts_per_turn`` is after quadrature decoding (HEDL 5540: 500 lines x4 = 2000).
    ``transmission`` is motor turns per joint turn (1 for direct drive). For a linear axis
    ``metres_per_turn`` is the joint travel per joint-side turn (capstan or lead); the joint
    coordinate is then in metres instead of radians.
    """

    counts_per_turn: int
    transmission: float = 1.0
    direction: int = 1
    offset_counts: int = 0
    metres_per_turn: float | None = None

    def __post_init__(self) -> None:
        if self.counts_per_turn <= 0:
            raise DeviceError(f"counts_per_turn must be positive, got {self.counts_per_turn}")
        if not math.isfinite(self.transmission) or self.transmission == 0:
            raise DeviceError(f"transmission must be finite and non-zero, got {self.transmission}")
        if self.direction not in (1, -1):
            raise DeviceError(f"direction must be +1 or -1, got {self.direction}")

    @property
    def units_per_count(self) -> float:
        """Joint coordinate per encoder count (rad/count, or m/count for a linear axis)."""
        turn = TWO_PI if self.metres_per_turn is None else self.metres_per_turn
        return self.direction * turn / (self.counts_per_turn * self.transmission)

    @property
    def motor_radians_per_unit(self) -> float:
        """Motor shaft rad per joint unit (rad or m), sign-free: the transmission ratio that
        reflects a rotor's inertia (x ratio^2) and a motor's speed onto the joint."""
        return TWO_PI / (self.counts_per_turn * abs(self.units_per_count))

    def to_joint(self, counts: float) -> float:
        """Unwrapped count -> joint coordinate (rad or m)."""
        return (counts - self.offset_counts) * self.units_per_count

    def to_counts(self, joint: float) -> int:
        """Joint coordinate -> nearest unwrapped count."""
        return round(joint / self.units_per_count) + self.offset_counts


@dataclass(frozen=True, slots=True)
class ActuatorSpec:
    """One motor and its amplifier: torque <-> current <-> amplifier input volts.

    ``amplifier_gain_a_per_v`` is the current-mode amplifier's transconductance; the host
    sends volts = current / gain, the box's amplifier turns volts back into amps.
    """

    torque_constant_nm_per_a: float
    amplifier_gain_a_per_v: float
    current_limit_a: float
    torque_limit_nm: float

    def torque_to_current(self, torque_nm: float) -> float:
        return torque_nm / self.torque_constant_nm_per_a

    def current_to_volts(self, current_a: float) -> float:
        return current_a / self.amplifier_gain_a_per_v

    def torque_to_volts(self, torque_nm: float) -> float:
        return torque_nm / (self.torque_constant_nm_per_a * self.amplifier_gain_a_per_v)


@dataclass(frozen=True, slots=True)
class ForwardSolution:
    """Forward kinematics at one joint configuration.

    ``tip`` in metres; ``rotation`` a 3x3 row-major tuple for devices with an orientation
    (SPBS platform), else None; ``candidates`` every solution found (for SPBS all up to eight
    platform orientations, as 3x3 tuples), the selected one included.
    """

    tip: tuple[float, ...]
    rotation: tuple[tuple[float, ...], ...] | None = None
    candidates: tuple[Any, ...] = field(default=())


def _joint_to_motor_torque(enc: EncoderSpec, joint_torque: float) -> float:
    if enc.metres_per_turn is not None:  # N at the joint -> N*m at the joint-side shaft
        joint_torque = joint_torque * enc.metres_per_turn / TWO_PI
    return joint_torque / enc.transmission


def _motor_to_joint_torque(enc: EncoderSpec, motor_torque: float) -> float:
    joint_torque = motor_torque * enc.transmission
    if enc.metres_per_turn is not None:
        joint_torque = joint_torque * TWO_PI / enc.metres_per_turn
    return joint_torque


def affine_map(
    pairs: Sequence[tuple[float, float]],
) -> Callable[[Sequence[float]], tuple[float, ...]]:
    """``x -> ((x[i] - offset_i) * scale_i for each (offset_i, scale_i))``, as far as both
    go (a longer ``x`` has its extra values ignored, a shorter one gives fewer): the
    per-cycle unit conversions, written out for up to four values (a third of a
    comprehension's cost)."""
    frozen = tuple(pairs)
    n = len(frozen)

    def general(x: Sequence[float]) -> tuple[float, ...]:
        return tuple([(v - o) * k for (o, k), v in zip(frozen, x, strict=False)])

    if n == 1:
        ((o0, k0),) = frozen
        return lambda x: ((x[0] - o0) * k0,) if len(x) >= 1 else ()
    if n == 2:
        (o0, k0), (o1, k1) = frozen
        return lambda x: ((x[0] - o0) * k0, (x[1] - o1) * k1) if len(x) >= 2 else general(x)
    if n == 3:
        (o0, k0), (o1, k1), (o2, k2) = frozen

        def three(x: Sequence[float]) -> tuple[float, ...]:
            if len(x) < 3:
                return general(x)
            return ((x[0] - o0) * k0, (x[1] - o1) * k1, (x[2] - o2) * k2)

        return three
    if n == 4:
        (o0, k0), (o1, k1), (o2, k2), (o3, k3) = frozen

        def four(x: Sequence[float]) -> tuple[float, ...]:
            if len(x) < 4:
                return general(x)
            return ((x[0] - o0) * k0, (x[1] - o1) * k1, (x[2] - o2) * k2, (x[3] - o3) * k3)

        return four
    return general


class CountUnwrapper:
    """Extends the box's 16-bit wrapping counters into unbounded counts, one per channel."""

    __slots__ = ("_last", "_total")

    def __init__(self, channels: int = 4) -> None:
        self._last: Sequence[int] | None = None
        self._total: tuple[int, ...] = (0,) * channels

    def update(self, raw: Sequence[int]) -> tuple[int, ...]:
        """The unbounded counts after the readings ``raw`` (the first readings are taken as
        they are)."""
        last = self._last
        if last is None:
            total = self._total = tuple(raw)
        else:
            total = self._total = unwrap_int16_all(last, raw, self._total)
        self._last = raw
        return total


class DeviceModel(ABC):
    """Base class of every device model. Subclasses set the class attributes and implement the
    abstract methods; the rest is shared.

    Conventions: ``q`` is the tuple of joint coordinates (rad, or m for a prismatic joint), one
    per encoder channel the device uses; ``tip`` is in metres in the device's base frame;
    forces in N, torques in N*m.
    """

    #: registry name, e.g. "spbs"
    name: str = ""
    #: number of joints (= encoder channels and motor channels used, at most 4)
    n_joints: int = 0
    #: dimension of the tip vector (2 for planar devices, 3 otherwise)
    task_dim: int = 0
    #: how many leading tip components are a position in metres (the scene's dimension);
    #: None means all of them (the twin pantograph's third component is a rotation). Read
    #: ``scene_dim``, which resolves None.
    position_dim: int | None = None
    #: trailing joints a user may leave out (filled from ``home()``; SPBS's handle roll)
    n_optional_joints: int = 0
    #: condition number above which a force is faded out, and above which it is refused
    condition_fade_start: float = 50.0
    condition_limit: float = 500.0
    #: the parameter table the model was built from (its TOML file, ``plant`` section
    #: included), and where it came from; set by ``devices.load_device``
    params: dict[str, Any] = {}  # noqa: RUF012 - replaced per instance, never mutated
    source: str = "<built in code>"

    def __init__(
        self,
        encoders: Sequence[EncoderSpec],
        actuators: Sequence[ActuatorSpec],
        joint_limits: Sequence[tuple[float, float]],
    ) -> None:
        if not (len(encoders) == len(actuators) == len(joint_limits) == self.n_joints):
            raise DeviceError(
                f"{self.name}: expected {self.n_joints} encoders, actuators and joint limits, "
                f"got {len(encoders)}, {len(actuators)}, {len(joint_limits)}"
            )
        self.encoders = tuple(encoders)
        self.actuators = tuple(actuators)
        self.joint_limits = tuple((float(lo), float(hi)) for lo, hi in joint_limits)
        # the linear conversions of the hot path, folded into one factor per joint
        self._amps_per_effort = tuple(
            _joint_to_motor_torque(e, 1.0) / a.torque_constant_nm_per_a
            for e, a in zip(self.encoders, self.actuators, strict=True)
        )
        self._counts_to_joints = affine_map(
            [(e.offset_counts, e.units_per_count) for e in self.encoders]
        )
        self._efforts_to_amps = affine_map([(0.0, k) for k in self._amps_per_effort])
        self._amps_to_efforts = affine_map([(0.0, 1.0 / k) for k in self._amps_per_effort])
        self._efforts_to_volts = affine_map(
            [
                (0.0, k / a.amplifier_gain_a_per_v)
                for k, a in zip(self._amps_per_effort, self.actuators, strict=True)
            ]
        )

    @property
    def scene_dim(self) -> int:
        """The dimension a scene for this device has: the leading tip components that are a
        position in metres (``position_dim``, or all of ``task_dim``)."""
        return self.position_dim or self.task_dim

    @property
    def capabilities(self) -> Capabilities:
        """The optional capabilities (observer, gravity model, link drawing), checked once."""
        caps = self.__dict__.get("_capabilities")
        if caps is None:
            caps = self.__dict__["_capabilities"] = Capabilities.of(self)
        return caps

    # ---- counts <-> joints (one boundary) -------------------------------------------------

    def counts_to_joints(self, counts: Sequence[float]) -> tuple[float, ...]:
        """Unwrapped encoder counts (one per joint; extra channels ignored) -> joints
        (``EncoderSpec.to_joint`` for each, folded into one multiply)."""
        return self._counts_to_joints(counts)

    def joints_to_counts(self, q: Sequence[float]) -> tuple[int, ...]:
        return tuple(enc.to_counts(x) for enc, x in zip(self.encoders, q, strict=True))

    def check_joint_limits(self, q: Sequence[float]) -> None:
        for i, (x, (lo, hi)) in enumerate(zip(q, self.joint_limits, strict=True)):
            if not (lo <= x <= hi):
                raise JointLimitError(
                    f"{self.name}: joint {i} = {x:.6g} is outside its limits [{lo:.6g}, {hi:.6g}]"
                )

    def within_joint_limits(self, q: Sequence[float]) -> bool:
        return all(lo <= x <= hi for x, (lo, hi) in zip(q, self.joint_limits, strict=True))

    # ---- joint torque <-> motor current <-> amplifier volts (one boundary) -------------------

    def joint_torques_to_currents(self, tau: Sequence[float]) -> tuple[float, ...]:
        """Joint torques (N*m, or N for a linear axis) -> motor currents (A). The motor
        torque is the joint torque divided by the transmission (motor turns per joint turn);
        a linear axis' force is first turned into a joint-side torque by metres_per_turn."""
        return self._efforts_to_amps(tau)

    def currents_to_joint_torques(self, currents: Sequence[float]) -> tuple[float, ...]:
        """Motor currents (A) -> joint torques (N*m, or N): the inverse of the above."""
        return self._amps_to_efforts(currents)

    def joint_torques_to_volts(self, tau: Sequence[float]) -> tuple[float, ...]:
        """Joint torques -> amplifier input volts (current / amplifier gain)."""
        return self._efforts_to_volts(tau)

    def motor_torque_limits_as_joint(self) -> tuple[float, ...]:
        """Each motor's torque limit expressed at its joint (N*m, or N)."""
        return tuple(
            _motor_to_joint_torque(enc, act.torque_limit_nm)
            for enc, act in zip(self.encoders, self.actuators, strict=True)
        )

    # ---- kinematics -------------------------------------------------------------------------

    @abstractmethod
    def forward(self, q: Sequence[float]) -> ForwardSolution:
        """Full forward kinematics (numpy allowed); raises NoValidSolutionError."""

    def tip(self, q: Sequence[float]) -> tuple[float, ...]:
        """Tip position in metres (hot path; plain floats). Default: ``forward(q).tip``."""
        return self.forward(q).tip

    @abstractmethod
    def inverse(self, tip: Sequence[float]) -> tuple[float, ...]:
        """Joint coordinates that put the tip at ``tip``; raises NoValidSolutionError."""

    @abstractmethod
    def tip_jacobian(self, q: Sequence[float]) -> np.ndarray:
        """d tip / d q, shape (task_dim, n_joints), analytic."""

    def jacobian(self, q: Sequence[float]) -> np.ndarray:
        """The Jacobian as the device's paper defines it (defaults to the tip Jacobian)."""
        return self.tip_jacobian(q)

    def condition_number(self, q: Sequence[float]) -> float:
        """2-norm condition number of the paper's Jacobian at q (inf at a singularity)."""
        j = np.asarray(self.jacobian(q), dtype=float)
        try:
            return float(np.linalg.cond(j))
        except np.linalg.LinAlgError:
            return math.inf

    def force_scale(self, condition: float) -> float:
        """Fade-out factor in [0, 1] for a configuration of the given condition number: 1 below
        ``condition_fade_start``, falling linearly to 0 at ``condition_limit``."""
        if not math.isfinite(condition) or condition >= self.condition_limit:
            return 0.0
        if condition <= self.condition_fade_start:
            return 1.0
        span = self.condition_limit - self.condition_fade_start
        return (self.condition_limit - condition) / span

    def joint_torques(self, q: Sequence[float], force: Sequence[float]) -> tuple[float, ...]:
        """Joint torques (N*m, or N for a prismatic joint) that produce ``force`` (N) at the
        tip: tau = J_tip^T F, faded out near singularities. Subclasses override with a
        plain-float version of their paper's formula."""
        j = self.tip_jacobian(q)
        scale = self.force_scale(self.condition_number(q))
        tau = j.T @ np.asarray(force, dtype=float)
        return tuple(float(t) * scale for t in tau)

    # ---- self test --------------------------------------------------------------------------

    def finite_difference_jacobian(self, q: Sequence[float], step: float = 1e-6) -> np.ndarray:
        """Central-difference d tip / d q, for the self-test against ``tip_jacobian``."""
        q = [float(x) for x in q]
        cols = []
        for i in range(self.n_joints):
            hi = list(q)
            lo = list(q)
            hi[i] += step
            lo[i] -= step
            cols.append((np.asarray(self.tip(hi)) - np.asarray(self.tip(lo))) / (2 * step))
        return np.column_stack(cols)

    def home(self) -> tuple[float, ...]:
        """A joint configuration well inside the workspace (used by tests and the plant)."""
        return tuple(0.5 * (lo + hi) for lo, hi in self.joint_limits)

    def sample_joints(self, rng: np.random.Generator, n: int, margin: float = 0.1) -> np.ndarray:
        """n random joint configurations inside the limits shrunk by ``margin`` of the range."""
        lo = np.array([a for a, _ in self.joint_limits])
        hi = np.array([b for _, b in self.joint_limits])
        span = hi - lo
        return rng.uniform(lo + margin * span, hi - margin * span, size=(n, self.n_joints))
