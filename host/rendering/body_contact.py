"""The contact of a rigid rectangle moving in the plane (pose x, y, alpha) with a 2-D scene:
the wrench (Fx, Fy, Mz) the scene's effects put on it, for the planar-environment paper's
virtual slave (``host.rendering.slave``).

Two kinds of contact points, each rendered by the scene's own point contacts (god-object
proxy, passive spring-damper, predictor-corrector, reset-integrator friction;
``host.rendering.contacts``), so the block feels exactly what a point tool would there:

- The block's four corners. Each corner has its OWN copy of every effect of the scene (an
  effect keeps a proxy and a friction state per point it renders), made by ``copy.deepcopy``
  reusing the read-only load-time data, neither copied nor recomputed: a FEM block's condensed
  tables (``CondensedBlock``) and the package's effects' lookup arrays. A corner at
  r = R(alpha) r_body from the centre is fed its world position p + r and velocity
  v + omega x r; its force F acts on the block there, with the moment r x F about the centre.
  Field effects (a spring, a damping area) act on each corner, i.e. four times.
- The reverse contacts: the corners of the scene's rigid ``box`` effects, pushed out of the
  block. Each corner of every box that lies on no other box of the scene (the salient corners
  of the solid the boxes make together; a corner where two boxes meet is not one) has a point
  contact with the block itself: a ``BoxContact`` of the block's size in the block's frame,
  with that box's stiffness, damping, predictor-corrector and friction. It is fed the corner's
  position in the block's frame and its velocity relative to the block's material there,
  -(v + omega x d) rotated into the block's frame (d = corner - centre); the force that contact
  puts on the corner, rotated back, acts on the block at the corner with the opposite sign
  (moment d x (-F)). So the entrance corner of a hole pressing on the block's side is felt,
  which the block's own corners alone would miss.

Passivity: while a point is in an object its spring is conservative (its potential,
1/2 k |proxy - point|^2, depends on the point's position relative to the object; the force and
the moment r x F are exactly minus that potential's gradient with respect to the pose), its
damping and the predictor-corrector's k dt / 2 only dissipate, and so does friction. A
contact starts with its spring unstretched, where the point comes in, so none creates energy;
one can only lose what it holds, when the point leaves the object other than back through the
face its proxy is on (where two boxes abut, crossing from one into the other). The start-up
rule is each contact's own: a point found inside an object on the first cycle (or after
``reset``) feels nothing from it until it has come out.

Cost: a point farther from a box or disc than the block can have moved since the last cycle
(from the change of its pose, plus 1 mm) cannot touch it, and is not evaluated against it;
its history with it is forgotten (``reset``), which changes nothing since it can only come
back from outside.

The scene's ``max_force_n`` (a limit of the force sent to a device) is not applied: the wrench
is the environment's on the simulated block. A non-finite sum is returned as zero, as the
scene does for a tool. Pure: no I/O, no clock; ``dt`` (s) is passed in, 0 on the first cycle.
"""

from __future__ import annotations

import copy
import math
from array import array
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from host.rendering.contacts import BoxContact, BoxParams, SphereContact
from host.rendering.effect import Effect
from host.rendering.errors import SceneError
from host.rendering.fem import CondensedBlock
from host.rendering.params import require_positive
from host.rendering.scene import Scene, load_scene

Wrench = tuple[float, float, float]

#: added to the broad phase's reach (m): a point is checked against a box or disc while it is
#: this much farther from it than it can have moved in a cycle
_REACH_M = 1e-3
#: the block's corners in its own frame, as multiples of (half length, half width)
_CORNER_SIGNS = ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0))


def _bounds(effect: Effect) -> tuple[float, float, float, float] | None:
    """(x0, y0, x1, y1) outside which a 2-D box or disc puts no force on a point, None for the
    other effects (always evaluated)."""
    if isinstance(effect, BoxContact):
        (x0, y0), (x1, y1) = effect.params.min_m, effect.params.max_m
        return (x0, y0, x1, y1)
    if isinstance(effect, SphereContact):
        (cx, cy), r = effect.params.center_m, effect.params.radius_m
        return (cx - r, cy - r, cx + r, cy + r)
    return None


def copy_effect(effect: Effect) -> Effect:
    """A copy of ``effect`` with its own state (proxy, friction, contact face) that reuses
    the read-only load-time data: a FEM block's ``CondensedBlock`` and, for the package's
    own effects, their lookup arrays."""
    memo: dict[int, object] = {}
    ours = type(effect).__module__.startswith("host.rendering.")
    for value in vars(effect).values():
        if isinstance(value, CondensedBlock) or (ours and isinstance(value, array | np.ndarray)):
            memo[id(value)] = value
    return copy.deepcopy(effect, memo)


def salient_box_corners(scene: Scene) -> list[tuple[float, float, BoxContact]]:
    """The corners (x, y) of the scene's rigid boxes that lie on no other box (closed), each
    with its box."""
    boxes = [e for e in scene.effects if isinstance(e, BoxContact)]
    found = []
    for box in boxes:
        (x0, y0), (x1, y1) = box.params.min_m, box.params.max_m
        for cx, cy in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
            if any(
                o is not box
                and o.params.min_m[0] <= cx <= o.params.max_m[0]
                and o.params.min_m[1] <= cy <= o.params.max_m[1]
                for o in boxes
            ):
                continue
            found.append((cx, cy, box))
    return found


class BodyContacts:
    """The wrench of a 2-D scene on a rigid rectangle ``length_m`` (along its own x axis) by
    ``width_m`` (along its y axis), centred on its pose.

    ``scene`` is a 2-D ``Scene`` (its effects are copied, never used nor changed), or the name
    of a shipped scene or the path of a .toml file. ``wrench(pose, velocity, dt)`` returns
    (Fx, Fy, Mz) (N, N, N m, the moment about the block's centre) and leaves which effects
    touch in ``touching`` and ``in_contact``.
    """

    def __init__(self, scene: Scene | str | Path, length_m: float, width_m: float) -> None:
        if isinstance(scene, str | Path):
            scene = load_scene(scene, dim=2)
        if not isinstance(scene, Scene):
            raise SceneError(
                f"body contacts need a Scene, a scene name or a .toml path, got "
                f"{type(scene).__name__}"
            )
        if scene.dim != 2:
            raise SceneError(f"scene {scene.name!r} is {scene.dim}-D; a planar block needs 2-D")
        self.length_m = length_m
        self.width_m = width_m
        require_positive(self, "length_m", "width_m")
        self.scene = scene
        a, b = 0.5 * length_m, 0.5 * width_m
        self.corners_body: tuple[tuple[float, float], ...] = tuple(
            (sx * a, sy * b) for sx, sy in _CORNER_SIGNS
        )
        names = tuple(e.name for e in scene.effects)
        self.effect_names = names
        index = {id(e): i for i, e in enumerate(scene.effects)}
        #: per corner, its own copies of the scene's effects (in scene order)
        self.corner_effects: tuple[tuple[Effect, ...], ...] = tuple(
            tuple(copy_effect(e) for e in scene.effects) for _ in self.corners_body
        )
        # per corner: (x, y in the block's frame, ((effect, bit, bounds or None, slot), ...))
        slot = 0
        corner_loop = []
        for (bx, by), effects in zip(self.corners_body, self.corner_effects, strict=True):
            entries = []
            for i, e in enumerate(effects):
                entries.append((e, 1 << i, _bounds(e), slot))
                slot += 1
            corner_loop.append((bx, by, tuple(entries)))
        self._corner_loop = tuple(corner_loop)
        reverse = []
        loop = []
        for cx, cy, box in salient_box_corners(scene):
            p = box.params
            contact = BoxContact(
                BoxParams(
                    min_m=(-a, -b),
                    max_m=(a, b),
                    stiffness_n_per_m=p.stiffness_n_per_m,
                    damping_ns_per_m=p.damping_ns_per_m,
                    predictor_corrector=p.predictor_corrector,
                    friction=p.friction,
                ),
                2,
                box.name,
            )
            reverse.append((cx, cy, contact, box.name))
            loop.append((cx, cy, contact, 1 << index[id(box)], slot))
            slot += 1
        #: the reverse contacts: (corner x, corner y, the block's contact, the box's name)
        self.reverse: tuple[tuple[float, float, BoxContact, str], ...] = tuple(reverse)
        self._reverse_loop = tuple(loop)
        self._radius = math.hypot(a, b)  # the corners' distance from the centre
        self._live = [False] * slot  # per point and effect: called last cycle (not skipped)
        self._last_pose: tuple[float, float, float] | None = None
        self._mask = 0
        self._touching_cache: dict[int, tuple[str, ...]] = {0: ()}
        self.last_wrench: Wrench = (0.0, 0.0, 0.0)

    def reset(self) -> None:
        """Forget every point's motion history (proxies, friction): before a new run."""
        for effects in self.corner_effects:
            for e in effects:
                e.reset()
        for _cx, _cy, contact, _name in self.reverse:
            contact.reset()
        self._live = [False] * len(self._live)
        self._last_pose = None
        self._mask = 0
        self.last_wrench = (0.0, 0.0, 0.0)

    @property
    def in_contact(self) -> bool:
        """True when some effect put a force on the block at the last ``wrench``."""
        return self._mask != 0

    @property
    def touching(self) -> tuple[str, ...]:
        """The names of the effects that put a force on the block at the last ``wrench``, in
        the scene's order."""
        mask = self._mask
        names = self._touching_cache.get(mask)
        if names is None:
            names = tuple(n for i, n in enumerate(self.effect_names) if mask >> i & 1)
            self._touching_cache[mask] = names
        return names

    def wrench(self, pose: Sequence[float], velocity: Sequence[float], dt: float) -> Wrench:
        """(Fx, Fy, Mz) on the block (N, N, N m about its centre) at ``pose`` (x, y, alpha:
        m, m, rad) moving at ``velocity`` (vx, vy, omega: m/s, m/s, rad/s); ``dt`` (s) is the
        cycle period, 0 on the first cycle."""
        x, y, alpha = pose
        vx, vy, w = velocity
        c = math.cos(alpha)
        s = math.sin(alpha)
        radius = self._radius
        # broad phase: how far a point can have moved since the last cycle (from the pose's
        # change), plus 1 mm; a box or disc farther than that from a point was out of reach
        # of it last cycle and is now, so it is skipped, its history with that point
        # forgotten (reset: a point can only come back to it from outside)
        last = self._last_pose
        self._last_pose = (x, y, alpha)
        if last is None:
            reach = math.inf
        else:
            moved = abs(x - last[0]) + abs(y - last[1]) + 2.0 * radius * abs(alpha - last[2])
            reach = moved + _REACH_M
        live = self._live
        fx = fy = mz = 0.0
        mask = 0
        for bx, by, effects in self._corner_loop:
            rx = c * bx - s * by
            ry = s * bx + c * by
            px = x + rx
            py = y + ry
            at = moving = None
            for e, bit, bounds, k in effects:
                if bounds is not None and (
                    px < bounds[0] - reach
                    or px > bounds[2] + reach
                    or py < bounds[1] - reach
                    or py > bounds[3] + reach
                ):
                    if live[k]:
                        e.reset()
                        live[k] = False
                    continue
                live[k] = True
                if at is None:
                    at = (px, py)
                    moving = (vx - w * ry, vy + w * rx)
                f0, f1 = e.force(at, moving, dt)  # type: ignore[arg-type]  # set with at
                if f0 or f1:
                    fx += f0
                    fy += f1
                    mz += rx * f1 - ry * f0
                    mask |= bit
        near = radius + reach
        near2 = near * near
        for cx, cy, contact, bit, k in self._reverse_loop:
            dx = cx - x
            dy = cy - y
            if dx * dx + dy * dy > near2:
                if live[k]:
                    contact.reset()
                    live[k] = False
                continue
            live[k] = True
            # the corner relative to the block, and its velocity relative to the block's
            # material there, -(v + omega x d), both in the block's frame
            ux = -(vx - w * dy)
            uy = -(vy + w * dx)
            g0, g1 = contact.force(
                (c * dx + s * dy, c * dy - s * dx), (c * ux + s * uy, c * uy - s * ux), dt
            )
            if g0 or g1:
                gx = c * g0 - s * g1  # the force on the corner, in the world frame
                gy = s * g0 + c * g1
                fx -= gx
                fy -= gy
                mz -= dx * gy - dy * gx
                mask |= bit
        if not math.isfinite(fx + fy + mz):
            fx = fy = mz = 0.0
            mask = 0
        self._mask = mask
        out = (fx, fy, mz)
        self.last_wrench = out
        return out

    def __repr__(self) -> str:
        return (
            f"BodyContacts({self.scene.name!r}, {self.length_m} m x {self.width_m} m, "
            f"{len(self.reverse)} reverse contacts)"
        )
