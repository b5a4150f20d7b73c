"""What the control loop publishes for everything off the hot path: one ``CycleRecord`` per
cycle for the recorder, and a ``LoopSnapshot`` a few tens of times a second for the dashboard
and the final report. The loop only appends tuples and swaps a reference; readers never block
it.

The record columns and their units are the recording format's (``runtime.recording``, README
"Recordings"): fixed whatever the device, unused ones NaN. They are re-exported here for the
code that knows them from this module.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

# re-exported: the format's columns and units, in the order the controller's rows have
from runtime.recording import RECORD_COLUMNS as RECORD_COLUMNS
from runtime.recording import RECORD_UNITS as RECORD_UNITS


@dataclass(frozen=True, slots=True)
class Percentiles:
    """Round-trip or period statistics in microseconds."""

    p50: float = float("nan")
    p99: float = float("nan")
    p999: float = float("nan")
    max: float = float("nan")

    def as_dict(self) -> dict[str, float]:
        return {"p50": self.p50, "p99": self.p99, "p999": self.p999, "max": self.max}


@dataclass(frozen=True, slots=True)
class LoopSnapshot:
    """The loop's state as the dashboard shows it. Forces in N, torques in N*m (or N for a
    prismatic joint), positions in m, times in s unless the name says otherwise."""

    elapsed_s: float = 0.0
    duration_s: float | None = None
    cycles: int = 0
    rate_hz: float = 0.0
    rtt_us: Percentiles = field(default_factory=Percentiles)
    period_us: Percentiles = field(default_factory=Percentiles)
    lost: int = 0
    late: int = 0
    duplicates: int = 0
    reordered: int = 0
    resends: int = 0
    #: the set rate of a fixed-rate run (Hz); None: free-running
    rate_set_hz: float | None = None
    #: cycles of a fixed-rate run whose reply came after the next command's deadline
    overruns: int = 0
    #: the absolute period error of a fixed-rate run (|command period - 1 / rate_set_hz|)
    period_error_us: Percentiles = field(default_factory=Percentiles)
    tip: tuple[float, ...] = ()
    #: joint coordinates (rad, or m for a prismatic joint), for drawing the mechanism
    q: tuple[float, ...] = ()
    force: tuple[float, ...] = ()
    torques: tuple[float, ...] = ()
    torque_limits: tuple[float, ...] = ()
    #: per joint: "N*m" for a revolute joint, "N" for a prismatic one
    joint_units: tuple[str, ...] = ()
    #: per motor, motor side (N*m): ``torque_limits`` are these through the transmission
    motor_torque_limits: tuple[float, ...] = ()
    clamped: bool = False
    fault: str | None = None
    transport: str = "udp"
    device: str = ""
    scene: str = ""
    #: bumped each time a scene is applied to the running loop (``HapticDevice.set_scene``)
    scene_version: int = 0
    #: the whole task vector (the twin pantograph's x, y (m) and alpha (rad))
    pose: tuple[float, ...] = ()
    #: a hand-force observer's estimates (NaN without one): the hand's wrench on the handle
    #: (N, N, N*m) and the handle's velocity (m/s, m/s, rad/s)
    hand: tuple[float, ...] = ()
    handle_velocity: tuple[float, ...] = ()
    #: the control law (``direct``, ``impedance``, ``two-channel``, ``four-channel``)
    controller: str = "direct"
    #: a law's slave pose (m, m, rad) and environment wrench f_e (N, N, N*m); () for direct
    slave: tuple[float, ...] = ()
    #: what the live view draws beside the device, each {"kind", "points" (m), "label", ...}:
    #: a controller's slave block, say
    objects: tuple[dict[str, Any], ...] = ()
