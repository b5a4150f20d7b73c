"""The simulated operator: where the hand wants the tip to be (docs/design.md, "simulated
operator"; the SPBS paper, section 4.3).

An operator is a trajectory of hand targets in the device's task space (metres, base frame;
radians for an ``rz`` axis), whose clock starts when a host first drives the motors
(``Board.apply_volts``): until then the hand rests at its start target. The plant pulls the
tip toward the target with the spring-damper hand of its parameter file (``[plant.hand]``:
stiffness, damping, force saturation). An operator whose ``target`` is None may push with a
pure force instead (``hand_force``, no spring: the ``force`` operator); the plant applies it
at the tip, saturated at the same maximum force. Chosen by name:

- ``idle``: no hand on the handle (no force at all);
- ``hold``: the hand holds the handle where it was at start;
- ``wall-push`` (the default): the experiment of the SPBS paper section 4.3. From the start (home)
  tip the target moves along one task axis (z for 3-D devices, the SPBS paper's wall at z = 0.020 m
  for the SPBS; the second axis, y, for planar devices, toward a wall 20 mm from home) to
  a few millimetres past the wall, so that the operator really pushes into a rendered wall,
  holds, comes back and rests, over and over. Each move is a raised cosine (zero velocity at
  both ends); the profile and the wall are ``[wall_push]`` of the parameter file;
- ``release:S``: the hand holds the handle where it was at start, then lets go S seconds after
  the host starts its loop (a device that carries its weight then falls, or is held by the
  host's gravity compensation);
- ``edges``: the calibration of the Pantograph Mk-II paper, section III-E, on a device with a
  mechanically limited rectangle (``[workspace_mm]``): rest in the bottom-left corner, then
  slide the tip along the four edges, pressed against them, one way round and back
  (``EdgesOperator``);
- ``replay:FILE``: a recorded trajectory, linearly interpolated and looped. FILE is a
  recording (``.csv`` or ``.npz``, the format of ``runtime.recording``: what ``host run
  --record`` writes) or a hand-written CSV file (UTF-8; blank lines and lines starting with
  ``#`` are ignored) whose first other line is a header naming the columns. Used columns:
  ``t`` (s, strictly increasing), ``tip_x``, ``tip_y`` (m), and optionally ``tip_z`` (m; the
  third task coordinate, held at the start tip when absent) and ``gripper_v`` (the gripper
  potentiometer, V); others are ignored. Time is taken relative to the first row; the
  trajectory loops with period t_last - t_first, so it should end where it starts (otherwise
  the hand jumps back and the spring-damper smooths the jump). A recording whose metadata
  names a device (``device``) replays only on that device; one without is accepted;
- ``force:F1,F2[,...][@T0]``: a pure, constant hand force on the handle from operator time T0
  (s; without ``@T0``: from the start of the operator's clock), none before; one value per
  task axis, N for a linear axis and N*m for an ``rz`` axis (``force:0,2,0@0.1`` pushes the
  twin pantograph's handle along +y with 2 N from 0.1 s). No spring holds the handle: with a
  known force step, an impedance-controlled device's response gives its perceived mass
  (``ForceOperator``);
- ``path:FILE``: a waypoint program (``PathOperator``, ``PathProgram``): FILE is a TOML file
  (``.toml``) or the name of a program shipped in ``das_emulator/operators/``
  (``path:insertion``). Format::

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
  waypoint); a waypoint equal to the previous one is a hold; angles are interpolated as
  written (not wrapped). After the last waypoint the target holds the last pose, or, with
  ``repeat = true``, the program starts again (it should then end where it starts: otherwise
  the target jumps back and the spring-damper smooths the jump). ``load_path_program`` reads
  a file without the emulator (a benchmark marks the events with it).

Bad names and bad files raise ``OperatorSpecError`` (a ``ConfigurationError``, hence a
ValueError) naming the file, and the row or waypoint (counted from 1) where one is at fault.
"""

from __future__ import annotations

import bisect
import math
import tomllib
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from das_emulator.plant.params import WallPushProfile
from protocol.errors import ConfigurationError
from runtime.recording import RecordingError, read_recording
from runtime.shipped import shipped_file, shipped_names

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
REPLAY_COLUMNS = ("t", "tip_x", "tip_y", "tip_z", "gripper_v")
REPLAY_REQUIRED = ("t", "tip_x", "tip_y")


class OperatorSpecError(ConfigurationError):
    """An operator name or replay file that cannot be used."""


class Operator(ABC):
    """Hand targets over time. ``start`` is called once with the tip at time zero."""

    name: str = ""

    def start(self, tip: Sequence[float]) -> None:  # noqa: B027 - optional hook
        """Called by the plant with the start tip before the first ``target``."""

    @abstractmethod
    def target(self, t_s: float) -> tuple[float, ...] | None:
        """The hand's target tip at operator time ``t_s`` (s since start), or None when no
        hand touches the handle."""

    def gripper_v(self, t_s: float) -> float | None:
        """The gripper potentiometer voltage the operator sets, or None (board default)."""
        return None

    def hand_force(self, t_s: float) -> tuple[float, ...] | None:
        """A pure force of the hand on the tip at operator time ``t_s`` (N per linear task
        axis, N*m for an ``rz`` axis), or None: no force. The plant asks for it only when
        ``target`` is None, and only from an operator that overrides this method
        (``has_hand_force``)."""
        return None


def has_hand_force(operator: Operator) -> bool:
    """Whether ``operator`` overrides ``Operator.hand_force`` (the plants check it once per
    operator, not every step)."""
    return type(operator).hand_force is not Operator.hand_force


class IdleOperator(Operator):
    """No hand."""

    name = "idle"

    def target(self, t_s: float) -> None:
        return None


class HoldOperator(Operator):
    """The hand holds the tip where it was at start."""

    name = "hold"

    def __init__(self) -> None:
        self._hold: tuple[float, ...] | None = None

    def start(self, tip: Sequence[float]) -> None:
        self._hold = tuple(float(x) for x in tip)

    def target(self, t_s: float) -> tuple[float, ...] | None:
        return self._hold


class ReleaseOperator(HoldOperator):
    """The hand holds the tip where it was at start, then lets go ``after_s`` into the loop:
    what a device under gravity does when released (the HIPHAD paper, section 4)."""

    name = "release"

    def __init__(self, after_s: float) -> None:
        super().__init__()
        self.after_s = after_s

    def target(self, t_s: float) -> tuple[float, ...] | None:
        return self._hold if t_s < self.after_s else None


def raised_cosine(u: float) -> float:
    """0 at u <= 0, 1 at u >= 1, smooth (zero slope at both ends) in between."""
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return 0.5 - 0.5 * math.cos(math.pi * u)


class EdgesOperator(Operator):
    """The calibration of the Pantograph Mk-II paper, section III-E: the hand brings the tip
    into the bottom-left corner of the mechanically limited rectangle and holds it there,
    then slides it along the four edges, bottom, right, top, left (anticlockwise), and back
    the other way (left, top, right, bottom), and does it all again, over and over. Its
    targets run ``press_m`` outside the rectangle, so the hand presses the tip against each
    edge (and into each corner) with its stiffness times ``press_m``; each move is a raised
    cosine at a mean speed of ``speed_m_s``, with a pause of ``turn_s`` in each corner.
    ``rectangle_m`` is (x_left, x_right, y_bottom, y_top) in m. The figures are ASSUMED (the
    paper does not say how fast its user went): 0.6 N against the edge with the
    Pantograph's 200 N/m hand, 80 mm/s, a 1.5 s rest in the first corner."""

    name = "edges"

    def __init__(
        self,
        rectangle_m: Sequence[float],
        *,
        press_m: float = 0.003,
        speed_m_s: float = 0.08,
        approach_s: float = 1.0,
        corner_hold_s: float = 1.5,
        turn_s: float = 0.25,
    ) -> None:
        x_left, x_right, y_bottom, y_top = (float(v) for v in rectangle_m)
        if not (x_left < x_right and y_bottom < y_top):
            raise OperatorSpecError(f"edges: empty rectangle {tuple(rectangle_m)!r}")
        p = press_m
        bl, br = (x_left - p, y_bottom - p), (x_right + p, y_bottom - p)
        tr, tl = (x_right + p, y_top + p), (x_left - p, y_top + p)
        self.corners = {"bottom-left": bl, "bottom-right": br, "top-right": tr, "top-left": tl}
        self.approach_s = approach_s
        # one cycle from the bottom-left corner: (target to reach, move time, rest after)
        moves: list[tuple[tuple[float, float], float, float]] = []
        here = bl
        for goal in (br, tr, tl, bl, tl, tr, br, bl):
            length = math.dist(here, goal)
            moves.append((goal, length / speed_m_s, turn_s))
            here = goal
        self._cycle = [(bl, 0.0, corner_hold_s), *moves]
        self.period_s = sum(m + r for _, m, r in self._cycle)
        self._start: tuple[float, ...] | None = None

    def start(self, tip: Sequence[float]) -> None:
        if len(tip) != 2:
            raise OperatorSpecError("the edges operator moves a planar device's tip")
        self._start = (float(tip[0]), float(tip[1]))

    def target(self, t_s: float) -> tuple[float, ...] | None:
        start = self._start
        if start is None:
            return None
        t = max(t_s, 0.0)
        bl = self.corners["bottom-left"]
        if t < self.approach_s:  # from where the tip was to the first corner
            s = raised_cosine(t / self.approach_s)
            return (start[0] + s * (bl[0] - start[0]), start[1] + s * (bl[1] - start[1]))
        t = (t - self.approach_s) % self.period_s
        here = bl
        for goal, move_s, rest_s in self._cycle:
            if t < move_s:
                s = raised_cosine(t / move_s)
                return (here[0] + s * (goal[0] - here[0]), here[1] + s * (goal[1] - here[1]))
            t -= move_s
            if t < rest_s:
                return goal
            t -= rest_s
            here = goal
        return bl


class WallPushOperator(Operator):
    """The SPBS paper, section 4.3: push into the wall past it, hold, come back, rest, repeat."""

    name = "wall-push"

    def __init__(self, profile: WallPushProfile) -> None:
        self.profile = profile
        self._home: tuple[float, ...] | None = None
        self._goal = 0.0
        self.wall_m = math.nan

    def start(self, tip: Sequence[float]) -> None:
        p = self.profile
        if not 0 <= p.axis < len(tip):
            raise OperatorSpecError(f"wall-push axis {p.axis} is not a task axis of this device")
        self._home = tuple(float(x) for x in tip)
        home = self._home[p.axis]
        self.wall_m = p.wall_m if p.wall_m is not None else home + p.wall_offset_m
        direction = 1.0 if self.wall_m >= home else -1.0
        self._goal = self.wall_m + direction * p.overshoot_m

    def progress(self, t_s: float) -> float:
        """0 at home, 1 at the deepest point past the wall."""
        p = self.profile
        t = t_s % p.period_s if t_s >= 0.0 else 0.0
        t -= p.dwell_s
        if t < 0.0:
            return 0.0
        if t < p.approach_s:
            return raised_cosine(t / p.approach_s)
        t -= p.approach_s
        if t < p.hold_s:
            return 1.0
        t -= p.hold_s
        return 1.0 - raised_cosine(t / p.return_s)

    def target(self, t_s: float) -> tuple[float, ...] | None:
        home = self._home
        if home is None:
            return None
        axis = self.profile.axis
        s = self.progress(t_s)
        out = list(home)
        out[axis] = home[axis] + s * (self._goal - home[axis])
        return tuple(out)


class ReplayOperator(Operator):
    """A recorded trajectory (format in the module docstring), looped. ``device``, when
    given, is the emulated device's name: a recording of another device is refused."""

    name = "replay"

    def __init__(self, path: str | Path, task_dim: int, device: str | None = None) -> None:
        self.path = Path(path)
        self.task_dim = task_dim
        self.metadata, self.times, self.points, self.gripper = _read_replay(
            self.path, task_dim, device
        )
        self.period_s = self.times[-1] - self.times[0]
        self._fill: tuple[float, ...] = ()

    def start(self, tip: Sequence[float]) -> None:
        # coordinates the file does not give are held at the start tip
        self._fill = tuple(float(x) for x in tip)

    def _locate(self, t_s: float) -> tuple[int, float]:
        t0 = self.times[0]
        t = t0 + (t_s % self.period_s if t_s >= 0.0 else 0.0)
        i = bisect.bisect_right(self.times, t) - 1
        i = min(max(i, 0), len(self.times) - 2)
        span = self.times[i + 1] - self.times[i]
        return i, (t - self.times[i]) / span

    def target(self, t_s: float) -> tuple[float, ...]:
        i, u = self._locate(t_s)
        a, b = self.points[i], self.points[i + 1]
        out = [ai + u * (bi - ai) for ai, bi in zip(a, b, strict=True)]
        if len(out) < self.task_dim:
            fill = self._fill or (0.0,) * self.task_dim
            out.extend(fill[len(out) : self.task_dim])
        return tuple(out)

    def gripper_v(self, t_s: float) -> float | None:
        if self.gripper is None:
            return None
        i, u = self._locate(t_s)
        return self.gripper[i] + u * (self.gripper[i + 1] - self.gripper[i])


def _read_replay(
    path: Path, task_dim: int, device: str | None
) -> tuple[dict[str, str], list[float], list[tuple[float, ...]], list[float] | None]:
    if not path.exists():
        raise OperatorSpecError(f"replay file {str(path)!r} does not exist")
    try:
        metadata, columns = read_recording(path)
    except RecordingError as exc:
        raise OperatorSpecError(f"replay: {exc}") from None
    recorded = metadata.get("device", "").strip()
    if device is not None and recorded and recorded != device:
        raise OperatorSpecError(
            f"replay file {str(path)!r} is a recording of device {recorded!r}, but the emulated "
            f"device is {device!r}: replay it with --device {recorded} (or its .toml file)"
        )
    missing = [c for c in REPLAY_REQUIRED if c not in columns]
    if missing:
        raise OperatorSpecError(
            f"replay file {str(path)!r}: no column {', '.join(missing)}; the header must name "
            f"the columns t, tip_x, tip_y (optionally tip_z, gripper_v; other columns, such as "
            f"a host recording's, are ignored), got {','.join(columns)!r}"
        )
    # coordinates beyond the device's tip are ignored (a planar run records tip_z as NaN)
    coords = [c for c in ("tip_x", "tip_y", "tip_z") if c in columns][:task_dim]
    used = ["t", *coords, *(["gripper_v"] if "gripper_v" in columns else [])]
    t = columns["t"]
    if t.size < 2:
        raise OperatorSpecError(f"replay file {str(path)!r} needs at least two rows of data")
    for name in used:
        bad = np.flatnonzero(~np.isfinite(columns[name]))
        if bad.size:
            row = int(bad[0])
            raise OperatorSpecError(
                f"replay file {str(path)!r}, data row {row + 1}: {name} must be finite, "
                f"got {float(columns[name][row])!r}"
            )
    steps = np.flatnonzero(np.diff(t) <= 0.0)
    if steps.size:
        row = int(steps[0]) + 1
        raise OperatorSpecError(
            f"replay file {str(path)!r}, data row {row + 1}: t = {t[row]:g} s does not "
            f"increase (previous {t[row - 1]:g} s)"
        )
    times = t.tolist()
    points = list(zip(*(columns[c].tolist() for c in coords), strict=True))
    gripper = columns["gripper_v"].tolist() if "gripper_v" in columns else None
    return metadata, times, points, gripper


class ForceOperator(Operator):
    """A pure, constant hand force on the tip from operator time ``from_s`` on (none before,
    none at ``from_s`` itself): N per linear task axis, N*m for an ``rz`` axis. No spring:
    a known force step, to measure the mass an impedance-controlled device presents. The
    operator's clock stands at 0 until a host starts its loop, so no force acts before."""

    name = "force"

    def __init__(self, force: Sequence[float], from_s: float = 0.0) -> None:
        values = tuple(float(f) for f in force)
        if not values or not all(math.isfinite(f) for f in values):
            raise OperatorSpecError(f"force: the force must be finite numbers, got {force!r}")
        if not (math.isfinite(from_s) and from_s >= 0.0):
            raise OperatorSpecError(f"force: the start time must be >= 0 s, got {from_s!r}")
        self.force = values
        self.from_s = float(from_s)

    def start(self, tip: Sequence[float]) -> None:
        if len(tip) != len(self.force):
            raise OperatorSpecError(
                f"force: {len(self.force)} values for a device with {len(tip)} task axes"
            )

    def target(self, t_s: float) -> None:
        return None

    def hand_force(self, t_s: float) -> tuple[float, ...] | None:
        return self.force if t_s > self.from_s else None


def _parse_force(spec: str, text: str, task_dim: int) -> ForceOperator:
    usage = (
        f"force:F1,...,F{task_dim}[@T0] (one value per task axis: N for a linear axis, N*m "
        "for a rotation; T0 in s, default 0)"
    )
    values_text, at, start_text = text.partition("@")
    try:
        values = [float(v) for v in values_text.split(",")]
    except ValueError:
        raise OperatorSpecError(f"force needs numbers: {usage}, got {spec!r}") from None
    if len(values) != task_dim:
        raise OperatorSpecError(
            f"force: {spec!r} gives {len(values)} values but the device has {task_dim} task "
            f"axes: {usage}"
        )
    if not all(math.isfinite(v) for v in values):
        raise OperatorSpecError(f"force values must be finite: {usage}, got {spec!r}")
    from_s = 0.0
    if at:
        try:
            from_s = float(start_text)
        except ValueError:
            from_s = math.nan
        if not (math.isfinite(from_s) and from_s >= 0.0):
            raise OperatorSpecError(f"force: T0 must be seconds >= 0: {usage}, got {spec!r}")
    return ForceOperator(values, from_s)


# ---- waypoint programs (path:FILE) -------------------------------------------------------------

_PROGRAM_KEYS = ("name", "description", "device", "repeat", "waypoints", "events")
_WAYPOINT_KEYS = ("t_s", "pose")
_EVENT_KEYS = ("label", "t_s", "text")
#: the first waypoint's pose that means "the tip where it was at start"
START_POSE = "start"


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
        return _path_target(self.times, self.resolved_poses(start_tip), self.repeat, t_s)


def _path_target(
    times: Sequence[float], poses: Sequence[tuple[float, ...]], repeat: bool, t_s: float
) -> tuple[float, ...]:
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


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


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
    if not path.exists():
        raise OperatorSpecError(f"{where} does not exist")
    if not path.is_file():
        raise OperatorSpecError(f"{where} is not a file")
    try:
        with path.open("rb") as f:
            table = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        text = " ".join(str(exc).split())
        raise OperatorSpecError(f"{where}: not valid TOML: {text}") from None
    except UnicodeDecodeError:
        raise OperatorSpecError(f"{where}: not valid TOML: the file is not UTF-8 text") from None
    except OSError as exc:
        raise OperatorSpecError(f"{where}: cannot read the file: {exc.strerror or exc}") from None
    _unknown_keys(table, _PROGRAM_KEYS, where)
    name = _text(table, "name", where, default=path.stem, required=True)
    description = _text(table, "description", where, default="")
    recorded = _text(table, "device", where, default="", required=True) or None
    if device is not None and recorded is not None and recorded != device:
        raise OperatorSpecError(
            f"{where} is a program for device {recorded!r}, but the emulated device is "
            f"{device!r}: run it with --device {recorded} (or its .toml file)"
        )
    repeat = table.get("repeat", False)
    if not isinstance(repeat, bool):
        raise OperatorSpecError(f"{where}: repeat must be true or false, got {repeat!r}")
    times, poses = _read_waypoints(table.get("waypoints"), task_dim, where)
    events = _read_events(table.get("events", []), times[-1], where)
    return PathProgram(
        name=name,
        description=description,
        device=recorded,
        repeat=repeat,
        times=times,
        poses=poses,
        events=events,
        source=str(path),
    )


def _unknown_keys(table: dict[str, Any], known: Sequence[str], where: str) -> None:
    unknown = [k for k in table if k not in known]
    if unknown:
        raise OperatorSpecError(
            f"{where}: unknown key {unknown[0]!r}; the keys are {', '.join(known)}"
        )


def _text(
    table: dict[str, Any], key: str, where: str, *, default: str, required: bool = False
) -> str:
    if key not in table:
        return default
    value = table[key]
    if not isinstance(value, str) or (required and not value.strip()):
        kind = "a non-empty string" if required else "a string"
        raise OperatorSpecError(f"{where}: {key} must be {kind}, got {value!r}")
    return value.strip() if required else value


def _read_waypoints(
    waypoints: object, task_dim: int | None, where: str
) -> tuple[tuple[float, ...], tuple[tuple[float, ...] | None, ...]]:
    if not isinstance(waypoints, list) or not all(isinstance(w, dict) for w in waypoints):
        raise OperatorSpecError(
            f"{where}: needs [[waypoints]] tables, each with t_s and pose, got "
            f"{'none' if waypoints is None else repr(waypoints)}"
        )
    if len(waypoints) < 2:
        raise OperatorSpecError(f"{where}: needs at least two waypoints, got {len(waypoints)}")
    times: list[float] = []
    poses: list[tuple[float, ...] | None] = []
    dim = task_dim
    for i, w in enumerate(waypoints, start=1):
        at = f"{where}, waypoint {i}"
        _unknown_keys(w, _WAYPOINT_KEYS, at)
        for key in _WAYPOINT_KEYS:
            if key not in w:
                raise OperatorSpecError(f"{at}: no {key}")
        t = w["t_s"]
        if not _is_number(t) or not math.isfinite(t):
            raise OperatorSpecError(f"{at}: t_s must be a finite number of seconds, got {t!r}")
        t = float(t)
        if i == 1 and t != 0.0:
            raise OperatorSpecError(f"{at}: the first waypoint must be at t_s = 0, got {t:g}")
        if times and not t > times[-1]:
            raise OperatorSpecError(
                f"{at}: t_s = {t:g} s does not increase (previous {times[-1]:g} s)"
            )
        pose = w["pose"]
        if i == 1 and pose == START_POSE:
            times.append(t)
            poses.append(None)
            continue
        if not isinstance(pose, list) or not all(_is_number(v) for v in pose):
            hint = f' (or "{START_POSE}")' if i == 1 else ""
            if pose == START_POSE:
                hint = f' ("{START_POSE}" only as the first pose)'
            raise OperatorSpecError(
                f"{at}: pose must be a list of numbers, one per task axis{hint}, got {pose!r}"
            )
        if dim is None:
            dim = len(pose)
        if len(pose) != dim or not pose:
            whose = "the device has" if task_dim is not None else "the first pose has"
            raise OperatorSpecError(
                f"{at}: pose has {len(pose)} values, {whose} {dim} (one per task axis)"
            )
        bad = [v for v in pose if not math.isfinite(v)]
        if bad:
            raise OperatorSpecError(f"{at}: pose values must be finite, got {bad[0]!r}")
        times.append(t)
        poses.append(tuple(float(v) for v in pose))
    return tuple(times), tuple(poses)


def _read_events(events: object, end_s: float, where: str) -> tuple[PathEvent, ...]:
    if not isinstance(events, list) or not all(isinstance(e, dict) for e in events):
        raise OperatorSpecError(
            f"{where}: events must be [[events]] tables (label, t_s, text), got {events!r}"
        )
    out = []
    for i, e in enumerate(events, start=1):
        at = f"{where}, event {i}"
        _unknown_keys(e, _EVENT_KEYS, at)
        if "label" not in e or "t_s" not in e:
            raise OperatorSpecError(f"{at}: needs a label and a t_s")
        label = _text(e, "label", at, default="", required=True)
        t = e["t_s"]
        if not _is_number(t) or not (math.isfinite(t) and 0.0 <= t <= end_s):
            raise OperatorSpecError(
                f"{at}: t_s must be a number of seconds within the program (0..{end_s:g}), "
                f"got {t!r}"
            )
        out.append(PathEvent(label, float(t), _text(e, "text", at, default="")))
    return tuple(out)


class PathOperator(Operator):
    """A waypoint program (``PathProgram``): raised-cosine moves between the waypoints,
    holding the last pose at the end or looping (``repeat``)."""

    name = "path"

    def __init__(self, program: PathProgram) -> None:
        self.program = program
        self._times = program.times
        self._repeat = program.repeat
        self._poses: list[tuple[float, ...]] | None = (
            None if program.starts_at_tip else program.resolved_poses()
        )

    def start(self, tip: Sequence[float]) -> None:
        poses = self.program.resolved_poses(tip)
        if len(poses[-1]) != len(tip):
            raise OperatorSpecError(
                f"path program {self.program.source or self.program.name!r}: poses of "
                f"{len(poses[-1])} values for a device with {len(tip)} task axes"
            )
        self._poses = poses

    def target(self, t_s: float) -> tuple[float, ...] | None:
        poses = self._poses
        if poses is None:  # "start" before the plant said where that is
            return None
        return _path_target(self._times, poses, self._repeat, t_s)


def make_operator(
    spec: str | Operator,
    task_dim: int,
    wall_push: WallPushProfile,
    device: str | None = None,
    workspace: Sequence[float] | None = None,
) -> Operator:
    """The operator named by ``spec`` (see the module docstring); an Operator passes through.
    ``device`` is the emulated device's name: ``replay:FILE`` refuses a recording whose
    metadata names another device, ``path:FILE`` a program for another device (None: no
    check). ``workspace`` is the device's
    mechanically limited rectangle (x_left, x_right, y_bottom, y_top, m), which ``edges``
    needs (None: the device has none)."""
    if isinstance(spec, Operator):
        return spec
    if not isinstance(spec, str):
        raise OperatorSpecError(f"operator must be a name, got {spec!r}")
    name = spec.strip()
    if name == "idle":
        return IdleOperator()
    if name == "hold":
        return HoldOperator()
    if name == "wall-push":
        return WallPushOperator(wall_push)
    if name.startswith(RELEASE_PREFIX):
        text = name[len(RELEASE_PREFIX) :].strip()
        try:
            after_s = float(text)
        except ValueError:
            after_s = math.nan
        if not (math.isfinite(after_s) and after_s >= 0):
            raise OperatorSpecError(f"release needs seconds >= 0: release:S, got {spec!r}")
        return ReleaseOperator(after_s)
    if name == "edges":
        if workspace is None:
            raise OperatorSpecError(
                "the edges operator needs a device with a mechanically limited workspace "
                "rectangle ([workspace_mm], the pantograph)"
            )
        return EdgesOperator(workspace)
    if name.startswith(REPLAY_PREFIX):
        file = name[len(REPLAY_PREFIX) :].strip()
        if not file:
            raise OperatorSpecError("replay needs a file: replay:PATH.csv or replay:PATH.npz")
        return ReplayOperator(file, task_dim, device)
    if name.startswith(FORCE_PREFIX):
        return _parse_force(spec, name[len(FORCE_PREFIX) :].strip(), task_dim)
    if name.startswith(PATH_PREFIX):
        file = name[len(PATH_PREFIX) :].strip()
        if not file:
            raise OperatorSpecError(
                "path needs a program: path:FILE.toml or the name of a shipped one "
                f"({', '.join(available_path_programs())})"
            )
        return PathOperator(load_path_program(file, task_dim=task_dim, device=device))
    raise OperatorSpecError(f"unknown operator {spec!r}; choose one of {', '.join(OPERATOR_NAMES)}")
