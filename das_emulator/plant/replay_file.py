"""The trajectory of the ``replay:FILE`` operator, read from a file (docs/design.md, "The
emulated device's physics"; README, "Recordings").

FILE is a recording (``.csv`` or ``.npz``, the format of ``runtime.recording``: what ``host
run --record`` writes) or a hand-written CSV file (UTF-8; blank lines and lines starting with
``#`` are ignored) whose first other line is a header naming the columns. Used columns: ``t``
(s, strictly increasing), ``tip_x``, ``tip_y`` (m), and optionally ``tip_z`` (m; the third
task coordinate) and ``gripper_v`` (the gripper potentiometer, V); others are ignored. A
recording whose metadata names a device (``device``) replays only on that device; one without
is accepted. Every problem is an ``OperatorSpecError`` naming the file, and the data row
(counted from 1) at fault.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from das_emulator.plant.operator_spec import OperatorSpecError
from runtime.recording import RecordingError, read_recording

REPLAY_COLUMNS = ("t", "tip_x", "tip_y", "tip_z", "gripper_v")
REPLAY_REQUIRED = ("t", "tip_x", "tip_y")


@dataclass(frozen=True)
class ReplayTrajectory:
    """What a replay file gives: its metadata, the times (s, strictly increasing), the tip
    at each (at most ``task_dim`` coordinates, the ones the file has) and the gripper's
    voltage at each (None: the file has no such column)."""

    metadata: dict[str, str]
    times: list[float]
    points: list[tuple[float, ...]]
    gripper: list[float] | None


def read_replay(path: Path, task_dim: int, device: str | None) -> ReplayTrajectory:
    """The trajectory in ``path`` for a device of ``task_dim`` task axes; ``device``, when
    given, is the emulated device's name, and a recording of another device is refused."""
    where = f"replay file {str(path)!r}"
    if not path.exists():
        raise OperatorSpecError(f"{where} does not exist")
    try:
        metadata, columns = read_recording(path)
    except RecordingError as exc:
        raise OperatorSpecError(f"replay: {exc}") from None
    recorded = metadata.get("device", "").strip()
    if device is not None and recorded and recorded != device:
        raise OperatorSpecError(
            f"{where} is a recording of device {recorded!r}, but the emulated "
            f"device is {device!r}: replay it with --device {recorded} (or its .toml file)"
        )
    missing = [c for c in REPLAY_REQUIRED if c not in columns]
    if missing:
        raise OperatorSpecError(
            f"{where}: no column {', '.join(missing)}; the header must name "
            f"the columns t, tip_x, tip_y (optionally tip_z, gripper_v; other columns, such as "
            f"a host recording's, are ignored), got {','.join(columns)!r}"
        )
    # coordinates beyond the device's tip are ignored (a planar run records tip_z as NaN)
    coords = [c for c in ("tip_x", "tip_y", "tip_z") if c in columns][:task_dim]
    used = ["t", *coords, *(["gripper_v"] if "gripper_v" in columns else [])]
    t = columns["t"]
    if t.size < 2:
        raise OperatorSpecError(f"{where} needs at least two rows of data")
    for name in used:
        bad = np.flatnonzero(~np.isfinite(columns[name]))
        if bad.size:
            row = int(bad[0])
            raise OperatorSpecError(
                f"{where}, data row {row + 1}: {name} must be finite, "
                f"got {float(columns[name][row])!r}"
            )
    steps = np.flatnonzero(np.diff(t) <= 0.0)
    if steps.size:
        row = int(steps[0]) + 1
        raise OperatorSpecError(
            f"{where}, data row {row + 1}: t = {t[row]:g} s does not "
            f"increase (previous {t[row - 1]:g} s)"
        )
    return ReplayTrajectory(
        metadata=metadata,
        times=t.tolist(),
        points=list(zip(*(columns[c].tolist() for c in coords), strict=True)),
        gripper=columns["gripper_v"].tolist() if "gripper_v" in columns else None,
    )
