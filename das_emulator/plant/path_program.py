"""The waypoint programs of the ``path:FILE`` operator: the file format, read through the one
schema layer (``protocol.schema``), and the program's targets (docs/design.md, "The emulated
device's physics"; the programs shipped in ``das_emulator/operators/`` are the
planar-environment paper's insertion and prodding on the twin pantograph).

FILE is a TOML file (``.toml``) or the name of a shipped program (``path:insertion``)::

    name = "insertion"            # optional (default: the file's stem)
    description = "..."           # optional
    device = "twin_pantograph"    # optional: the program runs only on that device
    repeat = false                # optional: false holds the last pose, true loops
    [[waypoints]]
    t_s = 0.0                     # s; the first 0, then strictly increasing
    pose = "start"                # the first pose may be "start": the tip at start
    [[waypoints]]
    t_s = 1.5
    pose = [-0.040, 0.215, 0.08]  # one value per task axis (m; rad for rz)
    [[events]]                    # optional: labelled instants, for plots
    label = "A"
    t_s = 1.8
    text = "free motion"

Between consecutive waypoints the target moves by a raised cosine (zero velocity at each
waypoint); a waypoint equal to the previous one is a hold; angles are interpolated as written
(not wrapped). After the last waypoint the target holds the last pose, or, with ``repeat =
true``, the program starts again (it should then end where it starts: otherwise the target
jumps back and the spring-damper smooths the jump). ``load_path_program`` reads a file without
the emulator (a benchmark marks the events with it). Every problem is an ``OperatorSpecError``
naming the file, and the waypoint or event (counted from 1) at fault.
"""

from __future__ import annotations

import bisect
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

from das_emulator.plant.operator_spec import PROGRAMS_DIR, OperatorSpecError
from protocol.schema import Finite, SchemaError, Strict, Word, convert, invalid, shown
from runtime.shipped import shipped_file, shipped_names

#: the first waypoint's pose that means "the tip where it was at start"
START_POSE = "start"


def raised_cosine(u: float) -> float:
    """0 at u <= 0, 1 at u >= 1, smooth (zero slope at both ends) in between."""
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return 0.5 - 0.5 * math.cos(math.pi * u)


@dataclass(frozen=True)
class PathEvent:
    """A labelled instant of a program (s of operator time), for plots."""

    label: str
    t_s: float
    text: str = ""


@dataclass(frozen=True)
class PathProgram:
    """A waypoint program (format in the module docstring), as read by
    ``load_path_program``. ``poses[i]`` is the target at ``times[i]`` (one value per task
    axis); ``poses[0]`` is None when the file says ``"start"`` (the tip at start)."""

    name: str
    description: str
    device: str | None
    repeat: bool
    times: tuple[float, ...]
    poses: tuple[tuple[float, ...] | None, ...]
    events: tuple[PathEvent, ...] = ()
    source: str = ""

    @property
    def duration_s(self) -> float:
        """The last waypoint's time: the program's length (its period with ``repeat``)."""
        return self.times[-1]

    @property
    def starts_at_tip(self) -> bool:
        """Whether the first pose is the tip where it was at start."""
        return self.poses[0] is None

    def resolved_poses(self, start_tip: Sequence[float] | None = None) -> list[tuple[float, ...]]:
        """The poses with ``"start"`` replaced by ``start_tip`` (needed only then)."""
        first = self.poses[0]
        if first is None:
            if start_tip is None:
                raise OperatorSpecError(
                    f"path program {self.source or self.name!r} starts at the start tip: "
                    "give start_tip"
                )
            first = tuple(float(x) for x in start_tip)
        return [first, *(p for p in self.poses[1:] if p is not None)]

    def target_at(self, t_s: float, start_tip: Sequence[float] | None = None) -> tuple[float, ...]:
        """The target at operator time ``t_s`` (what ``PathOperator`` gives the plant)."""
        return path_target(self.times, self.resolved_poses(start_tip), self.repeat, t_s)


def path_target(
    times: Sequence[float], poses: Sequence[tuple[float, ...]], repeat: bool, t_s: float
) -> tuple[float, ...]:
    """The target at ``t_s`` of the poses at ``times`` joined by raised cosines: the first
    pose before the start, the last after the end (or, with ``repeat``, the program again)."""
    end = times[-1]
    if not t_s > 0.0:  # also NaN
        return poses[0]
    if t_s >= end:
        if not repeat:
            return poses[-1]
        t_s %= end
    i = min(bisect.bisect_right(times, t_s) - 1, len(times) - 2)
    a, b = poses[i], poses[i + 1]
    s = raised_cosine((t_s - times[i]) / (times[i + 1] - times[i]))
    return tuple(ai + s * (bi - ai) for ai, bi in zip(a, b, strict=True))


def available_path_programs() -> list[str]:
    """Names of the shipped waypoint programs."""
    return shipped_names(PROGRAMS_DIR)


def path_program_file(name_or_path: str | Path) -> Path:
    """The file of a shipped program name, or the given ``.toml`` path."""
    return shipped_file(PROGRAMS_DIR, name_or_path, "path program", "programs", OperatorSpecError)


# ---- the file's schema ------------------------------------------------------------------


class _Waypoint(Strict, frozen=True, kw_only=True):
    t_s: Finite
    #: a list of numbers, or (the first waypoint only) "start"; checked by the program
    pose: str | tuple[float, ...]


class _Event(Strict, frozen=True, kw_only=True):
    label: Word
    #: within the program (0..the last waypoint's t_s): checked by the program
    t_s: float
    text: str = ""


class _ProgramFile(Strict, frozen=True, kw_only=True):
    name: Word | None = None
    description: str = ""
    device: Word | None = None
    repeat: bool = False
    waypoints: tuple[_Waypoint, ...]
    events: tuple[_Event, ...] = ()

    def __post_init__(self) -> None:
        for key, value in (("name", self.name), ("device", self.device)):
            if value is not None and not value.strip():
                raise invalid(key, f"must be a non-empty string, got {shown(value)}")
        waypoints = self.waypoints
        if len(waypoints) < 2:
            raise ValueError(f"needs at least two waypoints, got {len(waypoints)}")
        previous: float | None = None
        for i, w in enumerate(waypoints):
            _check_waypoint(w, i, previous)
            previous = w.t_s
        end = waypoints[-1].t_s
        for i, e in enumerate(self.events):
            if not e.label.strip():
                problem = f"must be a non-empty string, got {shown(e.label)}"
                raise invalid(f"events[{i}].label", problem)
            if not (math.isfinite(e.t_s) and 0.0 <= e.t_s <= end):
                raise invalid(f"events[{i}]", f"t_s {_within(end)}, got {shown(e.t_s)}")


def _check_waypoint(w: _Waypoint, i: int, previous: float | None) -> None:
    """What the schema cannot say of waypoint ``i`` (from 0): the times start at 0 and
    increase; a pose is a non-empty list of finite numbers, or "start" as the first."""
    at = f"waypoints[{i}]"
    if previous is None and w.t_s != 0.0:
        raise invalid(at, f"the first waypoint must be at t_s = 0, got {w.t_s:g}")
    if previous is not None and not w.t_s > previous:
        raise invalid(at, f"t_s = {w.t_s:g} s does not increase (previous {previous:g} s)")
    pose = w.pose
    if isinstance(pose, str):
        if pose == START_POSE and i == 0:
            return
        raise invalid(at, f"pose {_pose_words(i, pose)}, got {shown(pose)}")
    if not pose:
        raise invalid(at, f"pose {_pose_words(i, pose)}, got []")
    bad = [v for v in pose if not math.isfinite(v)]
    if bad:
        raise invalid(at, f"pose values must be finite, got {bad[0]!r}")


def _pose_words(i: int, pose: object) -> str:
    """What waypoint ``i``'s pose must be, with a hint about "start"."""
    hint = f' (or "{START_POSE}")' if i == 0 else ""
    if pose == START_POSE:
        hint = f' ("{START_POSE}" only as the first pose)'
    return f"must be a list of numbers, one per task axis{hint}"


def _within(end: float | None) -> str:
    span = f" (0..{end:g})" if end is not None else ""
    return f"must be a number of seconds within the program{span}"


# ---- reading a file ---------------------------------------------------------------------


def load_path_program(
    name_or_path: str | Path, *, task_dim: int | None = None, device: str | None = None
) -> PathProgram:
    """Read and check a waypoint program: a shipped name (``"insertion"``) or a ``.toml``
    file. ``task_dim``, when given, is the number of values every pose must have (otherwise
    they must all have as many as the first); ``device``, when given, is the emulated
    device's name, and a program for another device is refused. Every problem is an
    ``OperatorSpecError`` naming the file (and the waypoint or event, counted from 1). Pure:
    TOML and checks, no simulation."""
    path = path_program_file(name_or_path)
    where = f"path program {str(path)!r}"
    table = _read_toml(path, where)
    try:
        program: _ProgramFile = convert(table, _ProgramFile)
    except SchemaError as exc:
        raise OperatorSpecError(_message(exc, table, where)) from None
    recorded = program.device.strip() if program.device is not None else None
    if device is not None and recorded is not None and recorded != device:
        raise OperatorSpecError(
            f"{where} is a program for device {recorded!r}, but the emulated device is "
            f"{device!r}: run it with --device {recorded} (or its .toml file)"
        )
    poses = _poses(program.waypoints, task_dim, where)
    return PathProgram(
        name=program.name.strip() if program.name is not None else path.stem,
        description=program.description,
        device=recorded,
        repeat=program.repeat,
        times=tuple(w.t_s for w in program.waypoints),
        poses=poses,
        events=tuple(PathEvent(e.label.strip(), e.t_s, e.text) for e in program.events),
        source=str(path),
    )


def _read_toml(path: Path, where: str) -> dict[str, Any]:
    if not path.exists():
        raise OperatorSpecError(f"{where} does not exist")
    if not path.is_file():
        raise OperatorSpecError(f"{where} is not a file")
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        text = " ".join(str(exc).split())
        raise OperatorSpecError(f"{where}: not valid TOML: {text}") from None
    except UnicodeDecodeError:
        raise OperatorSpecError(f"{where}: not valid TOML: the file is not UTF-8 text") from None
    except OSError as exc:
        raise OperatorSpecError(f"{where}: cannot read the file: {exc.strerror or exc}") from None


def _poses(
    waypoints: Sequence[_Waypoint], task_dim: int | None, where: str
) -> tuple[tuple[float, ...] | None, ...]:
    """Each waypoint's pose (None for "start"), all of ``task_dim`` values (None: of as many
    as the first numeric pose)."""
    dim = task_dim
    poses: list[tuple[float, ...] | None] = []
    for i, w in enumerate(waypoints, start=1):
        if isinstance(w.pose, str):  # "start", first only (the schema's check)
            poses.append(None)
            continue
        if dim is None:
            dim = len(w.pose)
        if len(w.pose) != dim:
            whose = "the device has" if task_dim is not None else "the first pose has"
            raise OperatorSpecError(
                f"{where}, waypoint {i}: pose has {len(w.pose)} values, {whose} {dim} "
                "(one per task axis)"
            )
        poses.append(tuple(w.pose))
    return tuple(poses)


# ---- the schema's findings in the program's words ---------------------------------------

_ELEMENTS = {"waypoints": "waypoint", "events": "event"}
_SCHEMAS: dict[str, type[Strict]] = {"": _ProgramFile, "waypoints": _Waypoint, "events": _Event}


def _keys(group: str) -> str:
    return ", ".join(f.encode_name for f in msgspec.structs.fields(_SCHEMAS[group]))


def _message(exc: SchemaError, table: dict[str, Any], where: str) -> str:
    """``where``: the problem ``exc`` found, at the waypoint or event it is in (from 1)."""
    path, problem = exc.path, exc.problem
    group, index, key = _split(path)
    missing = problem.startswith("is missing")
    if problem.startswith("is not a known key"):
        return f"{_at(where, group, index)}: unknown key {key!r}; the keys are {_keys(group)}"
    if group == "" and key == "waypoints":
        given = "none" if "waypoints" not in table else shown(table["waypoints"])
        return f"{where}: needs [[waypoints]] tables, each with t_s and pose, got {given}"
    if group == "" and key == "events":
        return f"{where}: events must be [[events]] tables (label, t_s, text), got " + shown(
            table.get("events")
        )
    at = _at(where, group, index)
    if group == "events" and missing and key in ("label", "t_s"):
        return f"{at}: needs a label and a t_s"
    if missing:
        return f"{at}: no {key}"
    item = _item(table, group, index)
    got = f", got {shown(item[key])}" if isinstance(item, dict) and key in item else ""
    if group == "waypoints" and key == "t_s":
        return f"{at}: t_s must be a finite number of seconds{got}"
    if group == "waypoints" and key == "pose":
        return f"{at}: pose {_pose_words(index or 0, item.get('pose'))}{got}"
    if group == "events" and key == "t_s":
        return f"{at}: t_s {_within(_end(table))}{got}"
    return f"{at}: {key} {problem}" if key else f"{at}: {problem}"


def _split(path: str) -> tuple[str, int | None, str]:
    """``waypoints[1].pose[2]`` -> ("waypoints", 1, "pose"); ``repeat`` -> ("", None,
    "repeat"); ``waypoints`` -> ("", None, "waypoints")."""
    head, _, rest = path.partition(".")
    name, bracket, index_text = head.partition("[")
    if bracket and name in _ELEMENTS:
        index = int(index_text.split("]")[0])
        return name, index, rest.split("[")[0]
    return "", None, head.split("[")[0]


def _at(where: str, group: str, index: int | None) -> str:
    return where if not group or index is None else f"{where}, {_ELEMENTS[group]} {index + 1}"


def _item(table: dict[str, Any], group: str, index: int | None) -> Any:
    if not group or index is None:
        return table
    items = table.get(group)
    return items[index] if isinstance(items, list) and index < len(items) else None


def _end(table: dict[str, Any]) -> float | None:
    """The last waypoint's t_s in the raw table, if it is a number."""
    waypoints = table.get("waypoints")
    if isinstance(waypoints, list) and waypoints and isinstance(waypoints[-1], dict):
        t = waypoints[-1].get("t_s")
        if isinstance(t, int | float) and not isinstance(t, bool):
            return float(t)
    return None
