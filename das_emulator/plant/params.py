"""Physical parameters of the emulated mechanism and hand: the ``[plant]`` section of the
device's one parameter file (``devices/params/NAME.toml``), read and checked here. A device
file without one (a user's own device) gets the defaults below, which are plausible for a
desktop haptic device and ASSUMED. The tables, each optional:

- ``[plant.integration]``: ``step_s`` (the fixed sub-step), ``kinematics_period_s`` (how often
  the tip and its Jacobian are recomputed; in between the tip is linearised),
  ``max_catch_up_s`` (the longest gap one ``advance`` simulates);
- ``[plant.stops]``: the joint-limit spring-damper, as the natural frequency ``frequency_hz``
  of each joint's inertia on the stop spring and a ``damping_ratio`` (stiffness and damping per
  joint follow from the inertia, so the stop is equally stiff and stable on every joint);
- ``[plant.hand]``: the operator's hand, a spring-damper to its target, ``stiffness`` (N/m per
  task axis; N*m/rad for an orientation axis) and ``damping`` (N*s/m; N*m*s/rad), each a number
  or a list, and ``max_force_n``, the most the hand pushes;
- ``[plant.wall_push]``: the wall experiment of the SPBS paper (section 4.3): ``axis`` (task
  axis index), ``wall_m`` (absolute wall coordinate) or ``wall_offset_m`` (from the start
  tip), ``overshoot_m`` past the wall, and the phase durations ``dwell_s``, ``approach_s``,
  ``hold_s``, ``return_s``;
- ``[[plant.joints]]``, one per joint, or ``[plant.revolute]`` and ``[plant.prismatic]``
  defaults: ``inertia`` (kg*m^2 or kg), ``viscous`` (N*m*s/rad or N*s/m), ``coulomb`` (N*m or
  N) and ``coulomb_velocity`` (rad/s or m/s, the tanh smoothing of Coulomb friction near
  rest), all on the joint side of any transmission (``inertia``, the per-joint plant's
  lumped value, includes the reflected rotor), and ``rotor_inertia_kgm2``, the motor's rotor
  on the motor side, which the multibody plant reflects through the encoder's transmission
  (``EncoderSpec.motor_radians_per_unit``) as the joint's armature, or ``armature``, the
  reflected value itself (kg*m^2 or kg), where a gearbox lies behind the encoder (a servo
  that reports its output shaft).

The section is read through the one schema layer (``protocol.schema``; ``PlantFile``): unknown
keys are refused, naming the known ones, and every message names the file, the key, the bound
and the value given (``spbs.toml [plant]: hand.max_force_n must be a number > 0, got -1.0``).
``[plant.links]``, ``[plant.workspace_stops]`` and ``gravity_m_s2`` belong to the multibody
model builders (``das_emulator.plant.models``), which check them.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from devices.params_common import given
from protocol.errors import ConfigurationError
from protocol.schema import Finite, NonNegative, Positive, Strict, convert, invalid

if TYPE_CHECKING:
    from devices.base import DeviceModel

#: joint dynamics of a device file without ``[plant.revolute]`` / ``[plant.prismatic]`` or
#: ``[[plant.joints]]``: ASSUMED, a desktop haptic device's order of magnitude
DEFAULT_JOINT_DYNAMICS: dict[str, dict[str, float]] = {
    "revolute": {"inertia": 1.0e-3, "viscous": 1.0e-3, "coulomb": 2.0e-3},  # kg*m^2, N*m*s, N*m
    "prismatic": {"inertia": 0.3, "viscous": 0.5, "coulomb": 0.2},  # kg, N*s/m, N
}


class PlantParamsError(ConfigurationError):
    """A plant parameter file is missing, not TOML, or has a bad value."""


@dataclass(frozen=True, slots=True)
class JointDynamics:
    """One joint, joint side: inertia, viscous and Coulomb friction (SI, rad or m), and the
    motor's rotor inertia reflected through the transmission (``armature``: rotor inertia x
    (motor rad per joint unit)^2, kg*m^2 or kg). ``inertia`` is the per-joint plant's lumped
    inertia; the multibody plant takes the links' inertia from its model and adds
    ``armature``."""

    inertia: float
    viscous: float
    coulomb: float
    coulomb_velocity: float
    armature: float = 0.0


@dataclass(frozen=True, slots=True)
class StopModel:
    """Joint-limit stops: a spring-damper of natural frequency ``frequency_hz`` on each joint's
    inertia, damped at ``damping_ratio`` while moving into the stop."""

    frequency_hz: float = 50.0
    damping_ratio: float = 0.7

    def stiffness(self, inertia: float) -> float:
        """N*m/rad (or N/m) for a joint of this inertia."""
        w = 2.0 * math.pi * self.frequency_hz
        return inertia * w * w

    def damping(self, inertia: float) -> float:
        """N*m*s/rad (or N*s/m) for a joint of this inertia."""
        return 2.0 * self.damping_ratio * inertia * 2.0 * math.pi * self.frequency_hz


@dataclass(frozen=True, slots=True)
class HandModel:
    """The operator's hand: a spring-damper pulling the tip to the hand's target, per task
    axis, saturated at ``max_force_n`` (norm of the force vector)."""

    stiffness: tuple[float, ...]
    damping: tuple[float, ...]
    max_force_n: float


@dataclass(frozen=True, slots=True)
class WallPushProfile:
    """The wall-push motion (SPBS paper, section 4.3): from the start tip, along task ``axis``,
    to ``overshoot_m`` past the wall, hold, back, rest, repeated."""

    axis: int
    wall_m: float | None = None
    wall_offset_m: float = 0.020
    overshoot_m: float = 0.005
    dwell_s: float = 0.5
    approach_s: float = 1.0
    hold_s: float = 1.0
    return_s: float = 1.0

    @property
    def period_s(self) -> float:
        return self.dwell_s + self.approach_s + self.hold_s + self.return_s


@dataclass(frozen=True, slots=True)
class Integration:
    """Fixed-step integration settings."""

    step_s: float = 2.0e-4
    kinematics_period_s: float = 1.0e-3
    max_catch_up_s: float = 0.25


@dataclass(frozen=True, slots=True)
class PlantParams:
    """Everything the plant needs besides the device model."""

    joints: tuple[JointDynamics, ...]
    stops: StopModel
    hand: HandModel
    wall_push: WallPushProfile
    integration: Integration
    source: str = "<built in code>"


# ---- the [plant] section's schema (protocol.schema) --------------------------------------

#: a number, or a list of one number per task axis
PerAxis = NonNegative | tuple[NonNegative, ...]


class JointTable(Strict, frozen=True, kw_only=True):
    """``[plant.revolute]`` / ``[plant.prismatic]``: the defaults of every joint of that kind
    (an absent key keeps ``DEFAULT_JOINT_DYNAMICS``)."""

    inertia: Positive | None = None
    viscous: NonNegative | None = None
    coulomb: NonNegative | None = None
    coulomb_velocity: Positive | None = None
    rotor_inertia_kgm2: NonNegative | None = None
    armature: NonNegative | None = None

    def __post_init__(self) -> None:
        if self.armature is not None and self.rotor_inertia_kgm2 is not None:
            raise invalid("armature", "and rotor_inertia_kgm2 both given: keep one")


class JointRow(JointTable, frozen=True, kw_only=True):
    """One ``[[plant.joints]]`` table: ``inertia`` required, no friction unless given."""

    inertia: Positive


class StopsTable(Strict, frozen=True, kw_only=True):
    """``[plant.stops]`` (``StopModel``; an absent key keeps its default)."""

    frequency_hz: Positive | None = None
    damping_ratio: NonNegative | None = None


class HandTable(Strict, frozen=True, kw_only=True):
    """``[plant.hand]`` (``HandModel``)."""

    stiffness: PerAxis = 300.0
    damping: PerAxis = 6.0
    max_force_n: Positive = 15.0


class WallPushTable(Strict, frozen=True, kw_only=True):
    """``[plant.wall_push]`` (``WallPushProfile``; an absent key keeps its default, and the
    axis is the device's last position axis)."""

    axis: int | None = None
    wall_m: Finite | None = None
    wall_offset_m: Finite | None = None
    overshoot_m: NonNegative | None = None
    dwell_s: NonNegative | None = None
    approach_s: Positive | None = None
    hold_s: NonNegative | None = None
    return_s: Positive | None = None


class IntegrationTable(Strict, frozen=True, kw_only=True):
    """``[plant.integration]`` (``Integration``; an absent key keeps its default)."""

    step_s: Positive | None = None
    kinematics_period_s: Positive | None = None
    max_catch_up_s: Positive | None = None

    def __post_init__(self) -> None:
        if self.step_s is not None and self.step_s > MAX_STEP_S:
            raise invalid("step_s", f"{self.step_s} s is too coarse (at most 1 ms)")


class PlantFile(Strict, frozen=True, kw_only=True):
    """The ``[plant]`` section. ``links``, ``workspace_stops`` and ``gravity_m_s2`` are read
    (and checked) by the multibody model builders (``das_emulator.plant.models``)."""

    integration: IntegrationTable = IntegrationTable()
    stops: StopsTable = StopsTable()
    hand: HandTable = HandTable()
    wall_push: WallPushTable = WallPushTable()
    joints: tuple[JointRow, ...] | None = None
    revolute: JointTable = JointTable()
    prismatic: JointTable = JointTable()
    links: dict[str, Any] | None = None
    workspace_stops: dict[str, Any] | None = None
    gravity_m_s2: Any = None


#: the coarsest integration sub-step accepted (s)
MAX_STEP_S = 1.0e-3


def load_plant_params(device: DeviceModel, path: str | Path | None = None) -> PlantParams:
    """The plant parameters for ``device``: the ``[plant]`` section of its own parameter file,
    or of the TOML file ``path`` when given (a file without a ``[plant]`` table is read as
    the section itself)."""
    if path is None:
        data = device.params.get("plant", {})
        if not isinstance(data, dict):
            raise PlantParamsError(f"{device.source}: [plant] must be a table")
        return plant_params_from_dict(data, device, f"{device.source} [plant]")
    file = Path(path)
    source = str(file)
    try:
        with file.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise PlantParamsError(f"plant parameter file {source!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise PlantParamsError(f"{source}: not valid TOML: {exc}") from None
    if isinstance(data.get("plant"), dict):
        data, source = data["plant"], f"{source} [plant]"
    return plant_params_from_dict(data, device, source)


def _joint(
    table: JointTable, defaults: dict[str, float], motor_rad_per_unit: float
) -> JointDynamics:
    """``table`` with ``defaults`` for the keys it lacks, the rotor reflected as the
    armature."""
    if table.armature is not None:
        armature = table.armature
    else:
        rotor = table.rotor_inertia_kgm2 if table.rotor_inertia_kgm2 is not None else 0.0
        armature = rotor * motor_rad_per_unit**2
    values = {**defaults, **given(table)}
    return JointDynamics(
        inertia=values["inertia"],
        viscous=values.get("viscous", 0.0),
        coulomb=values.get("coulomb", 0.0),
        coulomb_velocity=values.get("coulomb_velocity", 5.0e-3),
        armature=armature,
    )


def _per_axis(
    source: str, label: str, value: float | tuple[float, ...], task_dim: int
) -> tuple[float, ...]:
    values = value if isinstance(value, tuple) else (value,) * task_dim
    if len(values) != task_dim:
        raise PlantParamsError(
            f"{source}: {label} needs one value per task axis ({task_dim}), got {len(values)}"
        )
    return tuple(float(v) for v in values)


def plant_params_from_dict(
    data: dict[str, Any], device: DeviceModel, source: str = "<dict>"
) -> PlantParams:
    """Build and check ``PlantParams`` for ``device`` from a parsed TOML table."""
    n, task_dim = device.n_joints, device.task_dim
    plant: PlantFile = convert(data, PlantFile, where=source, error=PlantParamsError)

    if plant.joints is not None:
        if len(plant.joints) != n:
            raise PlantParamsError(
                f"{source}: [[joints]] needs {n} entries for device {device.name!r}, "
                f"got {len(plant.joints)}"
            )
        joints = tuple(
            _joint(row, {}, enc.motor_radians_per_unit)
            for row, enc in zip(plant.joints, device.encoders, strict=True)
        )
    else:
        joints = tuple(
            _joint(
                plant.prismatic if enc.metres_per_turn is not None else plant.revolute,
                DEFAULT_JOINT_DYNAMICS[
                    "prismatic" if enc.metres_per_turn is not None else "revolute"
                ],
                enc.motor_radians_per_unit,
            )
            for enc in device.encoders
        )

    stops = StopModel(**given(plant.stops))
    hand = HandModel(
        stiffness=_per_axis(source, "hand.stiffness", plant.hand.stiffness, task_dim),
        damping=_per_axis(source, "hand.damping", plant.hand.damping, task_dim),
        max_force_n=plant.hand.max_force_n,
    )
    wall_t = given(plant.wall_push)
    axis = wall_t.pop("axis", 2 if task_dim >= 3 else 1)
    if not 0 <= axis < task_dim:
        raise PlantParamsError(
            f"{source}: wall_push.axis must be a task axis index 0..{task_dim - 1}, got {axis!r}"
        )
    wall = WallPushProfile(axis=axis, **wall_t)
    integration = Integration(**given(plant.integration))
    return PlantParams(joints, stops, hand, wall, integration, source)
