"""The null device: no kinematics to speak of, for measuring the framework's own cost apart
from a device's (``python -m bench loop``, the null row).

Four linear joints, like four slides on capstan drums; the first three joints' coordinates
are the tip (x, y, z) in metres, the fourth is a spare axis that the tip does not see (a
tool roll, say), so that every sample and every command carries four channels, as with the
SPBS. Hence

- forward kinematics: tip = (q0, q1, q2), one solution, anywhere inside the joint limits;
- the tip Jacobian is [I | 0] (3 x 4), never singular, condition number 1;
- the torque map: tau = J^T F = (Fx, Fy, Fz, 0), in N (the joints are linear);
- inverse kinematics: q = (x, y, z, 0).

The parameter file (``devices/params/null.toml``) gives the four joints (encoders, motors,
limits) and the emulator's ``[plant]``; the family has no other keys.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from devices.base import DeviceModel, ForwardSolution, NoValidSolutionError
from devices.params_common import DeviceFile, read_device_file
from protocol.schema import invalid

_JACOBIAN = np.hstack([np.eye(3), np.zeros((3, 1))])
_JACOBIAN.flags.writeable = False


class NullFile(DeviceFile, frozen=True, kw_only=True):
    """A null-device parameter file: four linear joints, no other keys."""

    n_joints = 4

    def __post_init__(self) -> None:
        super().__post_init__()
        for i, joint in enumerate(self.joints):
            if joint.metres_per_turn is None:
                raise invalid(
                    f"joints[{i}].metres_per_turn",
                    "is missing: the null device's joints are linear (their coordinates are "
                    "the tip, in metres)",
                )


class NullDevice(DeviceModel):
    """Identity kinematics on four linear joints; see the module docstring."""

    name = "null"
    n_joints = 4
    task_dim = 3

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> NullDevice:
        """Build from a parameter table (see ``params/null.toml``): the four ``[[joints]]``,
        each linear (``metres_per_turn``); a DeviceError names the key."""
        encoders, actuators, limits = read_device_file(params, NullFile).joint_parts()
        return cls(encoders, actuators, limits)

    # ---- kinematics -----------------------------------------------------------------------

    def tip(self, q: Sequence[float]) -> tuple[float, float, float]:
        return (q[0], q[1], q[2])

    def forward(self, q: Sequence[float]) -> ForwardSolution:
        tip = (float(q[0]), float(q[1]), float(q[2]))
        return ForwardSolution(tip, candidates=(tip,))

    def inverse(self, tip: Sequence[float]) -> tuple[float, float, float, float]:
        """(x, y, z, 0); NoValidSolutionError when that lies outside the joint limits."""
        if len(tip) != self.task_dim:
            raise NoValidSolutionError(
                f"{self.name}: the tip has {self.task_dim} coordinates, got {len(tip)}"
            )
        q = (float(tip[0]), float(tip[1]), float(tip[2]), 0.0)
        if not self.within_joint_limits(q):
            raise NoValidSolutionError(
                f"{self.name}: tip {tip[0]:.6g}, {tip[1]:.6g}, {tip[2]:.6g} m is outside the "
                "joint limits"
            )
        return q

    def tip_jacobian(self, q: Sequence[float]) -> np.ndarray:
        return _JACOBIAN.copy()

    def condition_number(self, q: Sequence[float]) -> float:
        return 1.0

    def joint_torques(self, q: Sequence[float], force: Sequence[float]) -> tuple[float, ...]:
        """tau = J^T F = (Fx, Fy, Fz, 0), N on each linear joint; no fade-out (never
        singular)."""
        return (force[0], force[1], force[2], 0.0)
