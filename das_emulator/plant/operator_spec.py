"""The ``--operator`` text (``das_emulator.plant.operator`` describes each operator): pure
text, no operator built. ``parse_operator_spec`` turns ``release:2.5`` or ``force:0,2,0@0.1``
into an ``OperatorSpec``; ``operator.make_operator`` builds the operator it names. A text
that names none raises ``OperatorSpecError`` (a ``ConfigurationError``, hence a ValueError)
saying what the forms are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from protocol.errors import ConfigurationError
from runtime.shipped import shipped_names

DEFAULT_OPERATOR = "wall-push"
OPERATOR_NAMES = (
    "idle",
    "hold",
    "wall-push",
    "replay:FILE",
    "release:S",
    "edges",
    "force:F1,F2[,...][@T0]",
    "path:FILE",
)
REPLAY_PREFIX = "replay:"
RELEASE_PREFIX = "release:"
FORCE_PREFIX = "force:"
PATH_PREFIX = "path:"
#: the waypoint programs shipped with the emulator (``path:NAME``)
PROGRAMS_DIR = Path(__file__).resolve().parent.parent / "operators"

OperatorKind = Literal["idle", "hold", "wall-push", "edges", "release", "replay", "force", "path"]
_PLAIN: dict[str, OperatorKind] = {
    "idle": "idle",
    "hold": "hold",
    "wall-push": "wall-push",
    "edges": "edges",
}


class OperatorSpecError(ConfigurationError):
    """An operator name, replay file or path program that cannot be used."""


@dataclass(frozen=True, slots=True)
class OperatorSpec:
    """An operator named by its text: its kind and what the text gives it."""

    kind: OperatorKind
    #: ``release``: when the hand lets go; ``force``: when the force starts (s)
    seconds: float = 0.0
    #: ``replay`` and ``path``: the file (or a shipped program's name)
    file: str = ""
    #: ``force``: one value per task axis (N; N*m for a rotation)
    force: tuple[float, ...] = ()


def parse_operator_spec(spec: object, task_dim: int) -> OperatorSpec:
    """The operator ``spec`` names on a device of ``task_dim`` task axes (the forms of
    ``OPERATOR_NAMES``), or ``OperatorSpecError`` quoting it."""
    if not isinstance(spec, str):
        raise OperatorSpecError(f"operator must be a name, got {spec!r}")
    name = spec.strip()
    if name in _PLAIN:
        return OperatorSpec(_PLAIN[name])
    if name.startswith(RELEASE_PREFIX):
        after_s = _seconds(name[len(RELEASE_PREFIX) :])
        if not after_s >= 0:  # also NaN
            raise OperatorSpecError(f"release needs seconds >= 0: release:S, got {spec!r}")
        return OperatorSpec("release", seconds=after_s)
    if name.startswith(REPLAY_PREFIX):
        file = name[len(REPLAY_PREFIX) :].strip()
        if not file:
            raise OperatorSpecError("replay needs a file: replay:PATH.csv or replay:PATH.npz")
        return OperatorSpec("replay", file=file)
    if name.startswith(FORCE_PREFIX):
        return _force(spec, name[len(FORCE_PREFIX) :].strip(), task_dim)
    if name.startswith(PATH_PREFIX):
        file = name[len(PATH_PREFIX) :].strip()
        if not file:
            raise OperatorSpecError(
                "path needs a program: path:FILE.toml or the name of a shipped one "
                f"({', '.join(shipped_names(PROGRAMS_DIR))})"
            )
        return OperatorSpec("path", file=file)
    raise OperatorSpecError(f"unknown operator {spec!r}; choose one of {', '.join(OPERATOR_NAMES)}")


def _seconds(text: str) -> float:
    """``text`` as a finite number, NaN when it is none."""
    try:
        value = float(text.strip())
    except ValueError:
        return math.nan
    return value if math.isfinite(value) else math.nan


def _force(spec: str, text: str, task_dim: int) -> OperatorSpec:
    usage = (
        f"force:F1,...,F{task_dim}[@T0] (one value per task axis: N for a linear axis, N*m "
        "for a rotation; T0 in s, default 0)"
    )
    values_text, at, start_text = text.partition("@")
    try:
        values = tuple(float(v) for v in values_text.split(","))
    except ValueError:
        raise OperatorSpecError(f"force needs numbers: {usage}, got {spec!r}") from None
    if len(values) != task_dim:
        raise OperatorSpecError(
            f"force: {spec!r} gives {len(values)} values but the device has {task_dim} task "
            f"axes: {usage}"
        )
    if not all(math.isfinite(v) for v in values):
        raise OperatorSpecError(f"force values must be finite: {usage}, got {spec!r}")
    from_s = _seconds(start_text) if at else 0.0
    if not from_s >= 0.0:  # also NaN
        raise OperatorSpecError(f"force: T0 must be seconds >= 0: {usage}, got {spec!r}")
    return OperatorSpec("force", seconds=from_s, force=values)
