"""The planar-environment paper's virtual slave: a rigid rectangular block simulated by the host
at the loop's rate, moving in the plane in contact with an environment, to which a
teleoperation controller applies a control wrench each cycle and from which it reads back the
environment's wrench and the block's state.

The block (``BlockParams``): the paper's 4.2 cm x 2.1 cm, 2 kg, 0.0016 kg m^2. That moment of
inertia is the paper's value, kept as the default although it is larger than a uniform block's
m (a^2 + b^2) / 12 = 3.7e-4 kg m^2 for these sides (the paper does not say why; a block with
its mass towards its ends, or the inertia of what it stands for, would have more).

State: the pose (x, y, alpha) (m, m, rad; alpha from the scene's x axis to the block's length,
counter-clockwise, not wrapped) and the velocity (vx, vy, omega) (m/s, m/s, rad/s), plain
floats. Each cycle ``VirtualSlave.step(control_wrench, dt)``:

1. the environment's wrench on the block (Fx, Fy, Mz about its centre;
   ``host.rendering.body_contact``) is evaluated at the current pose and velocity (the
   contacts' predictor-corrector already evaluates their springs half a step ahead);
2. a fixed-step semi-implicit (symplectic) Euler step with the control wrench added:
   v += dt M^-1 (control + environment), then pose += dt v.

``dt`` = 0 (the first cycle) evaluates the environment (its contacts start from there) and
does not move the block. A non-finite control wrench (or ``dt``) is refused with a ParamError
before anything changes. With neither control nor contact the velocity does not change at all,
so momentum and kinetic energy are conserved exactly; the environment's springs are
conservative and its damping and friction dissipative (``host.rendering.body_contact``).

Pure: no I/O, no clock, no numpy in the step (it runs every cycle of a 1-2 kHz loop).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from host.rendering.body_contact import BodyContacts, Wrench
from host.rendering.errors import ParamError, SceneError
from host.rendering.params import require_positive
from host.rendering.scene import Scene

Pose = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class BlockParams:
    """The virtual slave's rigid block; defaults are the planar-environment paper's."""

    length_m: float = 0.042  # along the block's own x axis (m)
    width_m: float = 0.021  # along its y axis (m)
    mass_kg: float = 2.0  # M (kg)
    inertia_kgm2: float = 0.0016  # I about the centre (kg m^2): the paper's, see the module

    def __post_init__(self) -> None:
        require_positive(self, "length_m", "width_m", "mass_kg", "inertia_kgm2")


class SlaveStep(NamedTuple):
    """What one ``VirtualSlave.step`` did: the state after it, and the environment's wrench
    applied over it (evaluated at the state before it)."""

    pose: Pose  # (x, y, alpha) after the step (m, m, rad)
    velocity: Pose  # (vx, vy, omega) after the step (m/s, m/s, rad/s)
    wrench: Wrench  # the environment's (Fx, Fy, Mz) on the block (N, N, N m about its centre)
    in_contact: bool  # some effect put a force on the block
    touching: tuple[str, ...]  # the names of those effects, in the scene's order


def _finite3(key: str, values: Any, what: str) -> Pose:
    """``values`` as three finite floats, or ParamError naming ``key``."""
    try:
        a, b, c = values
        out = (float(a), float(b), float(c))
    except (TypeError, ValueError):
        raise ParamError(key, f"must be 3 numbers ({what}), got {values!r}") from None
    if not (math.isfinite(out[0]) and math.isfinite(out[1]) and math.isfinite(out[2])):
        raise ParamError(key, f"must be 3 finite numbers ({what}), got {values!r}")
    return out


class VirtualSlave:
    """The block ``block`` (None: ``BlockParams()``) in ``environment`` (a ``BodyContacts``
    of the block's size, or a 2-D ``Scene``, shipped scene name or .toml path to build one
    from; None: free space), starting at rest at ``pose0`` (x, y, alpha)."""

    def __init__(
        self,
        block: BlockParams | None = None,
        environment: BodyContacts | Scene | str | Path | None = None,
        pose0: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        block = BlockParams() if block is None else block
        if not isinstance(block, BlockParams):
            raise SceneError(f"block must be a BlockParams, got {type(block).__name__}")
        if environment is None:
            environment = Scene("free space", 2, [])
        if not isinstance(environment, BodyContacts):
            environment = BodyContacts(environment, block.length_m, block.width_m)
        elif (environment.length_m, environment.width_m) != (block.length_m, block.width_m):
            raise SceneError(
                f"the body contacts are for a {environment.length_m} m x "
                f"{environment.width_m} m block, the slave is {block.length_m} m x "
                f"{block.width_m} m"
            )
        self.block = block
        self.contacts = environment
        self._inv_m = 1.0 / block.mass_kg
        self._inv_i = 1.0 / block.inertia_kgm2
        self.pose0 = _finite3("pose0", pose0, "x, y in m, alpha in rad")
        self.reset()

    def reset(self, pose: Sequence[float] | None = None) -> None:
        """At rest at ``pose`` (default ``pose0``), the contacts' history forgotten (a corner
        found inside an object feels nothing from it until it has come out)."""
        x, y, a = self.pose0 if pose is None else _finite3("pose", pose, "x, y in m, alpha in rad")
        self._x, self._y, self._a = x, y, a
        self._vx = self._vy = self._w = 0.0
        self.contacts.reset()
        self.wrench: Wrench = (0.0, 0.0, 0.0)

    @property
    def pose(self) -> Pose:
        """(x, y, alpha) (m, m, rad)."""
        return (self._x, self._y, self._a)

    @property
    def velocity(self) -> Pose:
        """(vx, vy, omega) (m/s, m/s, rad/s)."""
        return (self._vx, self._vy, self._w)

    @property
    def in_contact(self) -> bool:
        return self.contacts.in_contact

    @property
    def touching(self) -> tuple[str, ...]:
        return self.contacts.touching

    def kinetic_energy(self) -> float:
        """1/2 M (vx^2 + vy^2) + 1/2 I omega^2 (J)."""
        b = self.block
        return 0.5 * (
            b.mass_kg * (self._vx * self._vx + self._vy * self._vy)
            + b.inertia_kgm2 * self._w * self._w
        )

    def step(self, control_wrench: Sequence[float], dt: float) -> SlaveStep:
        """Apply ``control_wrench`` (Fx, Fy, Mz: N, N, N m about the centre) for ``dt`` (s)."""
        try:
            cx, cy, cm = control_wrench
            ok = math.isfinite(cx) and math.isfinite(cy) and math.isfinite(cm)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ParamError(
                "control_wrench",
                f"must be 3 finite numbers (Fx, Fy in N, Mz in N m), got {control_wrench!r}; "
                "not applied",
            )
        try:
            ok = 0.0 <= dt < math.inf
        except TypeError:
            ok = False
        if not ok:
            raise ParamError("dt", f"must be finite and >= 0 s, got {dt!r}; not applied")
        vx, vy, w = self._vx, self._vy, self._w
        ex, ey, em = env = self.contacts.wrench((self._x, self._y, self._a), (vx, vy, w), dt)
        self.wrench = env
        if dt > 0.0:
            vx += dt * (cx + ex) * self._inv_m
            vy += dt * (cy + ey) * self._inv_m
            w += dt * (cm + em) * self._inv_i
            self._vx, self._vy, self._w = vx, vy, w
            self._x += dt * vx
            self._y += dt * vy
            self._a += dt * w
        contacts = self.contacts
        return SlaveStep(
            (self._x, self._y, self._a), (vx, vy, w), env, contacts.in_contact, contacts.touching
        )

    def __repr__(self) -> str:
        x, y, a = self.pose
        return f"VirtualSlave({self.contacts.scene.name!r}, pose=({x:.6g}, {y:.6g}, {a:.6g}))"
