"""Reading a device's parameter file (its TOML table) through the one schema layer
(``protocol.schema``; docs/design.md, "Schemas").

Each family declares its file as a ``DeviceFile`` subclass: a frozen msgspec Struct whose
fields are the file's keys, with ``Meta`` bounds for ranges and ``__post_init__`` (raising
``protocol.schema.invalid(key, problem)``) for what msgspec cannot state (lo < hi, a reach).
``read_device_file(params, Schema)`` checks the whole table at once and raises a
``DeviceError`` naming the key, the bound and the value given, e.g. ``joints[2].torque_limit_nm
must be a number, got 'long'``; ``devices.load_device`` puts the file in front. Unknown keys are
refused, naming the known ones (a misspelt optional key would otherwise be ignored without a
word). A family added from outside (``devices.register_family``) does the same in its
``from_params``.

Shared by every family: the keys any device file may have (``family``, ``name``,
``description``, and ``plant``, which ``das_emulator.plant.params`` reads), and the
``[[joints]]`` tables (``JointSpec``). Each joint table has ``counts_per_turn`` (> 0, after
quadrature decoding), optional ``transmission`` (motor turns per joint turn, non-zero, default
1), ``direction`` (+1 or -1, default 1), ``offset_counts`` (default 0), ``metres_per_turn``
(> 0, linear axes only), ``limits`` = [lo, hi] in the joint's SI unit (rad or m;
``limits_deg`` in degrees for a revolute joint instead), lo < hi, and the actuator:
``torque_constant_nm_per_a``, ``amplifier_gain_a_per_v``, ``current_limit_a``,
``torque_limit_nm`` (all > 0).

``Params`` (a table read key by key) and ``parse_joints`` are the older readers, kept for code
that reads a table without a schema of its own; their checks are the schema's constrained
types, so their messages are the same.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, ClassVar, Literal, TypeVar

import msgspec
from msgspec import Meta

from devices.base import ActuatorSpec, DeviceError, EncoderSpec
from protocol.schema import (
    Count,
    Finite,
    NonNegative,
    Positive,
    SchemaError,
    Strict,
    convert,
    describe,
    invalid,
    shown,
)

#: the one error of a value that does not match its schema (``protocol.schema.SchemaError``):
#: ``path`` is the key (``joints[2].torque_limit_nm``), ``problem`` the rest of the message
ParamError = SchemaError

F = TypeVar("F", bound="DeviceFile")

#: two finite numbers: [lo, hi]
Pair = tuple[Finite, Finite]

_DEG = math.pi / 180.0
_MISSING: Any = object()


# ---- the [[joints]] tables ---------------------------------------------------------------


class JointSpec(Strict, frozen=True, kw_only=True):
    """One ``[[joints]]`` table: the encoder, the joint's limits and the actuator."""

    counts_per_turn: Count
    transmission: Finite = 1.0
    direction: Literal[1, -1] = 1
    offset_counts: int = 0
    metres_per_turn: Positive | None = None
    limits: Pair | None = None
    limits_deg: Pair | None = None
    torque_constant_nm_per_a: Positive
    amplifier_gain_a_per_v: Positive
    current_limit_a: Positive
    torque_limit_nm: Positive

    def __post_init__(self) -> None:
        if self.transmission == 0.0:
            raise invalid("transmission", f"must be a non-zero number, got {self.transmission}")
        linear = self.metres_per_turn is not None
        if self.limits is not None and self.limits_deg is not None:
            raise invalid("limits_deg", "and limits both given: keep one")
        if self.limits_deg is not None:
            if linear:
                raise invalid(
                    "limits_deg", "is for a revolute joint; this one is linear: give limits in m"
                )
            key, (lo, hi), unit = "limits_deg", self.limits_deg, "deg"
        elif self.limits is not None:
            key, (lo, hi), unit = "limits", self.limits, ("m" if linear else "rad")
        else:
            raise invalid(
                "limits", "is missing (required): [lo, hi] in m or rad, or limits_deg in degrees"
            )
        if not lo < hi:
            raise invalid(key, f"must be [lo, hi] with lo < hi, got [{lo:g}, {hi:g}] {unit}")

    def encoder(self) -> EncoderSpec:
        return EncoderSpec(
            counts_per_turn=self.counts_per_turn,
            transmission=self.transmission,
            direction=self.direction,
            offset_counts=self.offset_counts,
            metres_per_turn=self.metres_per_turn,
        )

    def actuator(self) -> ActuatorSpec:
        return ActuatorSpec(
            torque_constant_nm_per_a=self.torque_constant_nm_per_a,
            amplifier_gain_a_per_v=self.amplifier_gain_a_per_v,
            current_limit_a=self.current_limit_a,
            torque_limit_nm=self.torque_limit_nm,
        )

    def joint_limits(self) -> tuple[float, float]:
        """[lo, hi] in the joint's SI unit (rad or m)."""
        if self.limits_deg is not None:
            return (self.limits_deg[0] * _DEG, self.limits_deg[1] * _DEG)
        assert self.limits is not None  # __post_init__ made sure
        return (self.limits[0], self.limits[1])


def joint_parts(
    joints: Sequence[JointSpec],
) -> tuple[list[EncoderSpec], list[ActuatorSpec], list[tuple[float, float]]]:
    """(encoders, actuators, joint_limits) of the ``[[joints]]`` tables."""
    return (
        [j.encoder() for j in joints],
        [j.actuator() for j in joints],
        [j.joint_limits() for j in joints],
    )


# ---- the device file ---------------------------------------------------------------------


class DeviceFile(Strict, frozen=True, kw_only=True):
    """The keys every device file has whatever its family, and its ``[[joints]]``; a family's
    schema subclasses it with its own keys and sets ``n_joints``."""

    #: the number of ``[[joints]]`` tables the family has (None: any)
    n_joints: ClassVar[int | None] = None

    family: str | None = None  # read by devices.registry
    name: str | None = None
    description: str | None = None
    plant: dict[str, Any] | None = None  # read by das_emulator.plant.params
    joints: tuple[JointSpec, ...]

    def __post_init__(self) -> None:
        n = self.n_joints
        if n is not None and len(self.joints) != n:
            raise invalid("joints", f"must be {n} [[joints]] tables, got {len(self.joints)}")

    def joint_parts(
        self,
    ) -> tuple[list[EncoderSpec], list[ActuatorSpec], list[tuple[float, float]]]:
        """(encoders, actuators, joint_limits) of the file's ``[[joints]]``."""
        return joint_parts(self.joints)


#: the top-level keys every device file may have whatever its family (the registry's and the
#: emulator's: ``[plant]`` is read by ``das_emulator.plant.params``)
COMMON_KEYS = ("family", "name", "description", "plant")


def read_device_file(params: Any, schema: type[F]) -> F:
    """``params`` (a device file's table) as the family's ``schema``, or a DeviceError whose
    message is ``key problem`` (``devices.load_device`` puts the file in front)."""
    return convert(params, schema, error=DeviceError)


def given(table: msgspec.Struct) -> dict[str, Any]:
    """The keys of a table whose optional fields default to None (absent: the value type's
    own default) that the file gives, with their values."""
    return {k: v for k, v in msgspec.structs.asdict(table).items() if v is not None}


def check_fields(value: Any, schema: type[Strict], what: str) -> None:
    """Check a dataclass built in code (not read from a file) against the schema of the table
    it is read from: a DeviceError ``what: key problem`` if a field is out of its bounds."""
    convert(dataclasses.asdict(value), schema, where=what, error=DeviceError)


# ---- the older readers -------------------------------------------------------------------


def _checked(key: str, raw: Any, tp: Any) -> Any:
    """``raw`` as the constrained type ``tp``, or ParamError naming ``key`` (the schema's
    messages: the bound and the value given)."""
    try:
        return msgspec.convert(raw, tp)
    except msgspec.ValidationError as exc:
        path, problem = describe(exc, raw, tp)
        full = key if not path else (f"{key}{path}" if path.startswith("[") else f"{key}.{path}")
        raise _refused(full, problem) from None


def _refused(key: str, problem: str) -> SchemaError:
    return ParamError(f"{key} {problem}", key, problem)


def check_number(
    key: str,
    raw: Any,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    nonzero: bool = False,
) -> float:
    """``raw`` as a finite float (> 0, >= 0 or != 0 when asked), or ParamError naming
    ``key``."""
    value: float = _checked(key, raw, _number_type(positive, nonnegative))
    if nonzero and value == 0.0:
        raise _refused(key, f"must be a non-zero number, got {shown(raw)}")
    return value


def check_numbers(
    key: str,
    raw: Any,
    length: int | None = None,
    *,
    positive: bool = False,
    nonnegative: bool = False,
) -> tuple[float, ...]:
    """``raw`` as a tuple of finite floats (of ``length`` when given), or ParamError."""
    item = _number_type(positive, nonnegative)
    tp = tuple.__class_getitem__((item, ...) if length is None else (item,) * length)
    return tuple(_checked(key, raw, tp))


def _number_type(positive: bool, nonnegative: bool) -> Any:
    return Positive if positive else (NonNegative if nonnegative else Finite)


class Params:
    """One table of a file, read key by key (the older reader; a schema is the newer one).

    ``where`` is the table's place in the file ('' for the top level). Every reader checks
    its key with the schema's constrained types and raises ParamError naming it;
    ``finish()`` refuses the keys no reader asked for, listing the known ones."""

    def __init__(self, table: Mapping[str, Any], where: str = "") -> None:
        if not isinstance(table, Mapping):
            raise _refused(where or "the file", f"must be a table, got {shown(table)}")
        self.table = table
        self.where = where
        self._known: list[str] = []

    @classmethod
    def top(cls, params: Mapping[str, Any]) -> Params:
        """The top-level table, with the keys every device file may have already known."""
        p = cls(params)
        p._known.extend(COMMON_KEYS)
        return p

    def key(self, name: str) -> str:
        return f"{self.where}.{name}" if self.where else name

    def has(self, name: str) -> bool:
        self._note(name)
        return name in self.table

    def _note(self, name: str) -> None:
        if name not in self._known:
            self._known.append(name)

    def _get(self, name: str, default: Any) -> Any:
        self._note(name)
        if name in self.table:
            return self.table[name]
        if default is _MISSING:
            key = self.key(name)
            raise _refused(key, "is missing (required)")
        return default

    def number(
        self,
        name: str,
        default: Any = _MISSING,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        nonzero: bool = False,
    ) -> float:
        """A finite number (an integer is accepted), optionally > 0, >= 0 or != 0."""
        raw = self._get(name, default)
        if raw is None and default is None:
            return None  # type: ignore[return-value]
        return check_number(
            self.key(name), raw, positive=positive, nonnegative=nonnegative, nonzero=nonzero
        )

    def integer(self, name: str, default: Any = _MISSING, *, minimum: int | None = None) -> int:
        tp = int if minimum is None else Annotated[int, Meta(ge=minimum)]
        result: int = _checked(self.key(name), self._get(name, default), tp)
        return result

    def string(self, name: str, default: Any = _MISSING) -> str:
        result: str = _checked(self.key(name), self._get(name, default), str)
        return result

    def choice(self, name: str, options: Sequence[Any], default: Any = _MISSING) -> Any:
        return _checked(self.key(name), self._get(name, default), Literal[tuple(options)])

    def numbers(
        self,
        name: str,
        length: int | None = None,
        default: Any = _MISSING,
        *,
        positive: bool = False,
        nonnegative: bool = False,
    ) -> tuple[float, ...]:
        """An array of finite numbers, of ``length`` entries when given."""
        raw = self._get(name, default)
        return check_numbers(
            self.key(name), raw, length, positive=positive, nonnegative=nonnegative
        )

    def table_of(self, name: str, default: Any = _MISSING) -> Params:
        """The sub-table ``name`` (``[name]`` in the file); an absent optional one is empty."""
        raw = self._get(name, default)
        key = self.key(name)
        if not isinstance(raw, Mapping):
            raise _refused(key, f"must be a table ([{key}]), got {shown(raw)}")
        return Params(raw, key)

    def tables(self, name: str, count: int | None = None) -> list[Params]:
        """The array of tables ``name`` (``[[name]]`` in the file), of ``count`` when given."""
        raw = self._get(name, _MISSING)
        key = self.key(name)
        if not isinstance(raw, list) or not all(isinstance(t, Mapping) for t in raw):
            raise _refused(key, f"must be an array of tables ([[{key}]]), got {shown(raw)}")
        if count is not None and len(raw) != count:
            raise _refused(key, f"must be {count} [[{key}]] tables, got {len(raw)}")
        return [Params(t, f"{key}[{i}]") for i, t in enumerate(raw)]

    def finish(self) -> None:
        """Refuse the keys no reader asked for, naming the known ones."""
        for name in self.table:
            if name not in self._known:
                key = self.key(name)
                raise _refused(key, f"is not a known key; known: {', '.join(self._known)}")


def parse_joints(
    params: Mapping[str, Any] | Params, count: int | None = None
) -> tuple[list[EncoderSpec], list[ActuatorSpec], list[tuple[float, float]]]:
    """(encoders, actuators, joint_limits) from the ``[[joints]]`` tables (``JointSpec``);
    ``count`` is the number of joints the family has (checked when given)."""
    p = params if isinstance(params, Params) else Params(params)
    key = p.key("joints")
    joints: tuple[JointSpec, ...] = _checked(key, p._get("joints", _MISSING), tuple[JointSpec, ...])
    if count is not None and len(joints) != count:
        raise _refused(key, f"must be {count} [[{key}]] tables, got {len(joints)}")
    return joint_parts(joints)


__all__ = [
    "COMMON_KEYS",
    "DeviceFile",
    "JointSpec",
    "Pair",
    "ParamError",
    "Params",
    "check_fields",
    "check_number",
    "check_numbers",
    "given",
    "joint_parts",
    "parse_joints",
    "read_device_file",
    "shown",
]
