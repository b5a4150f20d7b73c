"""A device family from outside the shipped ones, for the registry's tests: an XY stage of two
prismatic joints (tip = (q0, q1) in m), its file read with a ``devices.DeviceFile`` schema like
a shipped family's."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from devices import DeviceFile, DeviceModel, ForwardSolution, read_device_file
from protocol.schema import Positive


class XYStageFile(DeviceFile, frozen=True, kw_only=True):
    """The stage's file: two [[joints]] and a gain."""

    n_joints = 2

    stage_gain: Positive = 1.0


class XYStage(DeviceModel):
    """Two orthogonal linear axes; the tip is the joint vector."""

    name = "xy_stage"
    n_joints = 2
    task_dim = 2

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> XYStage:
        encoders, actuators, limits = read_device_file(params, XYStageFile).joint_parts()
        return cls(encoders, actuators, limits)

    def forward(self, q: Sequence[float]) -> ForwardSolution:
        tip = (float(q[0]), float(q[1]))
        return ForwardSolution(tip=tip, candidates=(tip,))

    def inverse(self, tip: Sequence[float]) -> tuple[float, ...]:
        return (float(tip[0]), float(tip[1]))

    def tip_jacobian(self, q: Sequence[float]) -> np.ndarray:
        return np.eye(2)


#: a parameter file of this family (``family`` filled in by the tests)
PARAMS_TOML = """\
family = "{family}"
stage_gain = 2.0

[[joints]]
counts_per_turn = 4000
metres_per_turn = 0.01
limits = [-0.1, 0.1]
torque_constant_nm_per_a = 0.05
amplifier_gain_a_per_v = 1.0
current_limit_a = 2.0
torque_limit_nm = 0.1

[[joints]]
counts_per_turn = 4000
metres_per_turn = 0.01
limits = [-0.1, 0.1]
torque_constant_nm_per_a = 0.05
amplifier_gain_a_per_v = 1.0
current_limit_a = 2.0
torque_limit_nm = 0.1
"""


class NotAFamily:
    """No ``from_params``: refused by ``register_family`` and by the entry-point loader."""
