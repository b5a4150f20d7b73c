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
- ``replay:FILE``: a recorded trajectory, linearly interpolated and looped (``ReplayOperator``;
  the file: ``das_emulator.plant.replay_file``). Time is taken relative to the first row; the
  trajectory loops with period t_last - t_first, so it should end where it starts (otherwise
  the hand jumps back and the spring-damper smooths the jump); task coordinates the file does
  not give are held at the start tip;
- ``force:F1,F2[,...][@T0]``: a pure, constant hand force on the handle from operator time T0
  (s; without ``@T0``: from the start of the operator's clock), none before; one value per
  task axis, N for a linear axis and N*m for an ``rz`` axis (``force:0,2,0@0.1`` pushes the
  twin pantograph's handle along +y with 2 N from 0.1 s). No spring holds the handle: with a
  known force step, an impedance-controlled device's response gives its perceived mass
  (``ForceOperator``);
- ``path:FILE``: a waypoint program (``PathOperator``): timed poses joined by raised cosines,
  with labelled events for plots. FILE is a TOML file or the name of a program shipped in
  ``das_emulator/operators/`` (``path:insertion``); the format and its reader
  (``load_path_program``, ``PathProgram``): ``das_emulator.plant.path_program``.

The text of ``--operator`` is parsed by ``das_emulator.plant.operator_spec``;
``make_operator`` builds the operator it names. Bad names and bad files raise
``OperatorSpecError`` (a ``ConfigurationError``, hence a ValueError) naming the file, and the
row or waypoint (counted from 1) where one is at fault.
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path
from typing import assert_never

from das_emulator.plant.operator_spec import (
    DEFAULT_OPERATOR,
    FORCE_PREFIX,
    OPERATOR_NAMES,
    PATH_PREFIX,
    PROGRAMS_DIR,
    RELEASE_PREFIX,
    REPLAY_PREFIX,
    OperatorSpec,
    OperatorSpecError,
    parse_operator_spec,
)
from das_emulator.plant.params import WallPushProfile
from das_emulator.plant.path_program import (
    START_POSE,
    PathEvent,
    PathProgram,
    available_path_programs,
    load_path_program,
    path_program_file,
    path_target,
    raised_cosine,
)
from das_emulator.plant.replay_file import REPLAY_COLUMNS, REPLAY_REQUIRED, read_replay

__all__ = [
    "DEFAULT_OPERATOR",
    "FORCE_PREFIX",
    "OPERATOR_NAMES",
    "PATH_PREFIX",
    "PROGRAMS_DIR",
    "RELEASE_PREFIX",
    "REPLAY_COLUMNS",
    "REPLAY_PREFIX",
    "REPLAY_REQUIRED",
    "START_POSE",
    "EdgesOperator",
    "ForceOperator",
    "HoldOperator",
    "IdleOperator",
    "Operator",
    "OperatorSpec",
    "OperatorSpecError",
    "PathEvent",
    "PathOperator",
    "PathProgram",
    "ReleaseOperator",
    "ReplayOperator",
    "WallPushOperator",
    "available_path_programs",
    "has_hand_force",
    "load_path_program",
    "make_operator",
    "parse_operator_spec",
    "path_program_file",
    "raised_cosine",
]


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
    """A recorded trajectory (the file: ``das_emulator.plant.replay_file``), looped.
    ``device``, when given, is the emulated device's name: a recording of another device is
    refused."""

    name = "replay"

    def __init__(self, path: str | Path, task_dim: int, device: str | None = None) -> None:
        self.path = Path(path)
        self.task_dim = task_dim
        trajectory = read_replay(self.path, task_dim, device)
        self.metadata = trajectory.metadata
        self.times = trajectory.times
        self.points = trajectory.points
        self.gripper = trajectory.gripper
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
        return path_target(self._times, poses, self._repeat, t_s)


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
    check). ``workspace`` is the device's mechanically limited rectangle (x_left, x_right,
    y_bottom, y_top, m), which ``edges`` needs (None: the device has none)."""
    if isinstance(spec, Operator):
        return spec
    parsed = parse_operator_spec(spec, task_dim)
    match parsed.kind:
        case "idle":
            return IdleOperator()
        case "hold":
            return HoldOperator()
        case "wall-push":
            return WallPushOperator(wall_push)
        case "release":
            return ReleaseOperator(parsed.seconds)
        case "edges":
            if workspace is None:
                raise OperatorSpecError(
                    "the edges operator needs a device with a mechanically limited workspace "
                    "rectangle ([workspace_mm], the pantograph)"
                )
            return EdgesOperator(workspace)
        case "replay":
            return ReplayOperator(parsed.file, task_dim, device)
        case "force":
            return ForceOperator(parsed.force, parsed.seconds)
        case "path":
            return PathOperator(load_path_program(parsed.file, task_dim=task_dim, device=device))
    assert_never(parsed.kind)
