"""Interface (impedance) control of a device whose dynamics and hand force are known: the
planar-environment paper, "Interface Control", on the handle dynamics of eq (2),

    M_c(q) Xdd + C_c Xd = F_h + u.

To make the device move like a target tool of (diagonal) inertia M_t under the hand force
and a command f, M_t Xdd = F_h + f, the controller applies

    u = M_c M_t^-1 (F_h + f) - F_h,

with F_h the observer's estimate of the hand force (the paper: "a measure of the hand force
... is required and is provided by the force/velocity observer"). The velocity-product terms
C_c Xd are left out: at the experiments' handle speeds (up to 0.2 m/s and 2 rad/s) they stay
below 0.07 N over the twin pantograph's workspace.
A model error Delta M = M_device - M_c makes the device feel like M_t + Delta M (the
observer then reads Delta M Xdd as hand force): the perceived mass is only as good as the
dynamic model. A pure core: plain floats in and out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from protocol.errors import ConfigurationError

Matrix3 = Sequence[Sequence[float]]


@dataclass(frozen=True, slots=True)
class TargetDynamics:
    """The perceived tool: ``mass_kg`` along x and y, ``inertia_kgm2`` about the handle."""

    mass_kg: float
    inertia_kgm2: float

    def __post_init__(self) -> None:
        _positive("mass_kg", self.mass_kg)
        _positive("inertia_kgm2", self.inertia_kgm2)

    @property
    def diagonal(self) -> tuple[float, float, float]:
        return (self.mass_kg, self.mass_kg, self.inertia_kgm2)


def _positive(name: str, value: object) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
        raise ConfigurationError(f"target {name} must be a positive number, got {value!r}")


def interface_wrench(
    m_c: Matrix3, target: TargetDynamics, hand: Sequence[float], command: Sequence[float]
) -> tuple[float, float, float]:
    """u = M_c M_t^-1 (F_h + f) - F_h (N, N, N*m) for the device inertia ``m_c`` (3x3),
    the hand force ``hand`` and the command ``command`` (both (Fx, Fy, Mz))."""
    mx, my, mi = target.diagonal
    ax = (hand[0] + command[0]) / mx
    ay = (hand[1] + command[1]) / my
    aw = (hand[2] + command[2]) / mi
    r0, r1, r2 = m_c
    return (
        r0[0] * ax + r0[1] * ay + r0[2] * aw - hand[0],
        r1[0] * ax + r1[1] * ay + r1[2] * aw - hand[1],
        r2[0] * ax + r2[1] * ay + r2[2] * aw - hand[2],
    )
