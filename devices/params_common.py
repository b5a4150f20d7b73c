"""Reading a device's parameter table (its TOML file) with messages that name the key.

``Params`` wraps one table and knows where it sits in the file (``joints[2]``,
``geometry``); its readers check the type and the range of each value and raise
``ParamError`` naming the key, e.g. ``joints[2].torque_limit_nm must be a number, got
'long'``; ``devices.load_device`` puts the file in front. ``Params.finish()`` refuses keys no
reader asked for (a misspelt optional key would otherwise be ignored without a word), listing
the known ones. Family classes use it in ``from_params``; so can a family added from outside
(``devices.register_family``).

Shared by every family: the ``[[joints]]`` tables, read by ``parse_joints``. Each joint table
has ``counts_per_turn`` (> 0, after quadrature decoding), optional ``transmission`` (motor
turns per joint turn, default 1), ``direction`` (+1 or -1, default 1), ``offset_counts``
(default 0), ``metres_per_turn`` (linear axes only), ``limits`` = [lo, hi] in the joint's SI
unit (rad or m; ``limits_deg`` in degrees for a revolute joint instead), lo < hi, and the
actuator: ``torque_constant_nm_per_a``, ``amplifier_gain_a_per_v``, ``current_limit_a``,
``torque_limit_nm`` (all > 0).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping, Sequence
from typing import Any

from devices.base import ActuatorSpec, DeviceError, EncoderSpec

#: top-level keys every device file may have whatever its family (the registry's and the
#: emulator's: ``[plant]`` is read by ``das_emulator.plant.params``)
COMMON_KEYS = ("family", "name", "description", "plant")

_MISSING: Any = object()


class ParamError(DeviceError):
    """One parameter is missing, ill-typed or out of range. ``key`` is its place in the file
    (``joints[2].torque_limit_nm``); the loader adds the file."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"{key} {problem}")
        self.key = key
        self.problem = problem


def shown(value: Any) -> str:
    """A TOML value as a message shows it: strings quoted, booleans as TOML writes them,
    tables and long arrays abbreviated."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, str):
        return repr(value if len(value) <= 40 else value[:40] + "...")
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class Params:
    """One table of a device file, read key by key (see the module docstring).

    ``where`` is the table's place in the file ('' for the top level)."""

    def __init__(self, table: Mapping[str, Any], where: str = "") -> None:
        if not isinstance(table, Mapping):
            raise ParamError(where or "the file", f"must be a table, got {shown(table)}")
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
            raise ParamError(self.key(name), "is missing (required)")
        return default

    # -- scalars ------------------------------------------------------------------------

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
        raw = self._get(name, default)
        key = self.key(name)
        if isinstance(raw, bool) or not isinstance(raw, int):
            if isinstance(raw, float) and raw.is_integer():
                raw = int(raw)
            else:
                raise ParamError(key, f"must be an integer, got {shown(raw)}")
        if minimum is not None and raw < minimum:
            raise ParamError(key, f"must be an integer >= {minimum}, got {raw}")
        return raw

    def string(self, name: str, default: Any = _MISSING) -> str:
        raw = self._get(name, default)
        if not isinstance(raw, str):
            raise ParamError(self.key(name), f"must be a string, got {shown(raw)}")
        return raw

    def choice(self, name: str, options: Sequence[Any], default: Any = _MISSING) -> Any:
        raw = self._get(name, default)
        if isinstance(raw, bool) or raw not in options:
            wanted = " or ".join(shown(o) if isinstance(o, str) else f"{o:+d}" for o in options)
            raise ParamError(self.key(name), f"must be {wanted}, got {shown(raw)}")
        return options[list(options).index(raw)]  # as the options spell it (1, not 1.0)

    # -- arrays and tables ---------------------------------------------------------------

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
            raise ParamError(key, f"must be a table ([{key}]), got {shown(raw)}")
        return Params(raw, key)

    def tables(self, name: str, count: int | None = None) -> list[Params]:
        """The array of tables ``name`` (``[[name]]`` in the file), of ``count`` when given."""
        raw = self._get(name, _MISSING)
        key = self.key(name)
        if not isinstance(raw, list) or not all(isinstance(t, Mapping) for t in raw):
            raise ParamError(key, f"must be an array of tables ([[{key}]]), got {shown(raw)}")
        if count is not None and len(raw) != count:
            raise ParamError(key, f"must be {count} [[{key}]] tables, got {len(raw)}")
        return [Params(t, f"{key}[{i}]") for i, t in enumerate(raw)]

    def fields(
        self, cls: type, exclude: Sequence[str] = (), **checks: dict[str, Any]
    ) -> dict[str, Any]:
        """Keyword arguments for the dataclass ``cls`` from this table: one key per field
        (but those in ``exclude``, which the caller reads its own way), read by the field's
        annotation (float, int, tuple of floats); fields with a default are optional.
        ``checks`` maps a field name to the reader's keyword arguments (``positive=True``)."""
        hints = typing.get_type_hints(cls)
        out: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name in exclude:
                continue
            has_default = (
                f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
            )
            if has_default and not self.has(f.name):
                continue
            tp = hints[f.name]
            options = checks.get(f.name, {})
            if tp is float:
                out[f.name] = self.number(f.name, **options)
            elif tp is int:
                out[f.name] = self.integer(f.name, **options)
            elif typing.get_origin(tp) is tuple and all(a is float for a in typing.get_args(tp)):
                out[f.name] = self.numbers(f.name, len(typing.get_args(tp)), **options)
            else:  # pragma: no cover - a field this reader does not know: a programming error
                raise TypeError(f"{cls.__name__}.{f.name}: no reader for {tp}")
        return out

    def finish(self) -> None:
        """Refuse the keys no reader asked for, naming the known ones."""
        for name in self.table:
            if name not in self._known:
                raise ParamError(
                    self.key(name), f"is not a known key; known: {', '.join(self._known)}"
                )


def check_number(
    key: str,
    raw: Any,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    nonzero: bool = False,
) -> float:
    """``raw`` as a finite float, or ParamError naming ``key``."""
    if not _is_number(raw):
        raise ParamError(key, f"must be a number, got {shown(raw)}")
    value = float(raw)
    if not math.isfinite(value):
        raise ParamError(key, f"must be a finite number, got {shown(raw)}")
    if positive and not value > 0.0:
        raise ParamError(key, f"must be a number > 0, got {shown(raw)}")
    if nonnegative and not value >= 0.0:
        raise ParamError(key, f"must be a number >= 0, got {shown(raw)}")
    if nonzero and value == 0.0:
        raise ParamError(key, f"must be a non-zero number, got {shown(raw)}")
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
    what = f"an array of {length} numbers" if length is not None else "an array of numbers"
    if not isinstance(raw, list):
        raise ParamError(key, f"must be {what}, got {shown(raw)}")
    if length is not None and len(raw) != length:
        raise ParamError(key, f"must be {what}, got {len(raw)}: {shown(raw)}")
    return tuple(
        check_number(f"{key}[{i}]", x, positive=positive, nonnegative=nonnegative)
        for i, x in enumerate(raw)
    )


def parse_joints(params: Mapping[str, Any] | Params, count: int | None = None):
    """(encoders, actuators, joint_limits) from the ``[[joints]]`` tables; ``count`` is the
    number of joints the family has (checked when given)."""
    p = params if isinstance(params, Params) else Params.top(params)
    encoders, actuators, limits = [], [], []
    for j in p.tables("joints", count):
        linear = j.has("metres_per_turn")
        encoders.append(
            EncoderSpec(
                counts_per_turn=j.integer("counts_per_turn", minimum=1),
                transmission=j.number("transmission", 1.0, nonzero=True),
                direction=j.choice("direction", (1, -1), 1),
                offset_counts=j.integer("offset_counts", 0),
                metres_per_turn=j.number("metres_per_turn", None, positive=True),
            )
        )
        actuators.append(
            ActuatorSpec(
                torque_constant_nm_per_a=j.number("torque_constant_nm_per_a", positive=True),
                amplifier_gain_a_per_v=j.number("amplifier_gain_a_per_v", positive=True),
                current_limit_a=j.number("current_limit_a", positive=True),
                torque_limit_nm=j.number("torque_limit_nm", positive=True),
            )
        )
        limits.append(_joint_limits(j, linear))
        j.finish()
    return encoders, actuators, limits


def _joint_limits(j: Params, linear: bool) -> tuple[float, float]:
    has_rad, has_deg = j.has("limits"), j.has("limits_deg")
    if has_rad and has_deg:
        raise ParamError(j.key("limits_deg"), "and limits both given: keep one")
    if has_deg:
        if linear:
            raise ParamError(
                j.key("limits_deg"), "is for a revolute joint; this one is linear: give limits in m"
            )
        key = j.key("limits_deg")
        lo, hi = j.numbers("limits_deg", 2)
        unit, scale = "deg", math.pi / 180.0
    elif has_rad:
        key = j.key("limits")
        lo, hi = j.numbers("limits", 2)
        unit, scale = ("m" if linear else "rad"), 1.0
    else:
        raise ParamError(
            j.key("limits"),
            "is missing (required): [lo, hi] in m or rad, or limits_deg in degrees",
        )
    if not lo < hi:
        raise ParamError(key, f"must be [lo, hi] with lo < hi, got [{lo:g}, {hi:g}] {unit}")
    return lo * scale, hi * scale
