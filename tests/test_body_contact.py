"""The contact of the virtual slave's rigid rectangle with a 2-D scene (corners and reverse
contacts), and the FEM block's adhesion."""

from __future__ import annotations

import dataclasses
import math
import random

import pytest

from host.rendering import body_contact
from host.rendering.body_contact import BodyContacts, salient_box_corners
from host.rendering.contacts import BoxContact, BoxParams
from host.rendering.errors import ParamError, SceneError
from host.rendering.fem import FemBlock, FemBlockParams
from host.rendering.scene import Scene, load_scene
from host.rendering.stability import check_stability

A, B = 0.021, 0.0105  # the slave's half length and half width (m)
DT = 1e-3
STILL = (0.0, 0.0, 0.0)
K = 1000.0  # the peg-in-hole walls' stiffness (N/m)


def peg() -> BodyContacts:
    return BodyContacts("peg-in-hole", 2 * A, 2 * B)


def corner_world(pose, bx, by):
    x, y, a = pose
    c, s = math.cos(a), math.sin(a)
    return x + c * bx - s * by, y + s * bx + c * by


def approach(bc: BodyContacts, start, end, steps: int = 10):
    """Move the block in a straight line (pose) from ``start`` to ``end`` at the speed that
    takes, then hold it still at ``end``: the wrench there, at rest."""
    v = tuple((e - s) / (steps * DT) for s, e in zip(start, end, strict=True))
    bc.wrench(start, v, 0.0)
    for i in range(1, steps + 1):
        pose = tuple(s + (e - s) * i / steps for s, e in zip(start, end, strict=True))
        bc.wrench(pose, v, DT)
    return bc.wrench(end, STILL, DT)


# ---- construction ------------------------------------------------------------------------


def test_each_corner_has_its_own_effects_and_the_fem_tables_are_reused():
    scene = load_scene("sticky-block")
    bc = BodyContacts(scene, 2 * A, 2 * B)
    (original,) = scene.effects
    copies = [effects[0] for effects in bc.corner_effects]
    assert len(copies) == 4 and len({id(e) for e in copies}) == 4 and original not in copies
    assert all(isinstance(e, FemBlock) and e.name == "sticky block" for e in copies)
    assert all(e.condensed is original.condensed for e in copies)  # the same tables, not recomputed
    # state is per point: pressing with one corner leaves the other copies (and the scene) alone
    bc.wrench((-0.05, 0.205, 0.3), STILL, 0.0)
    bc.wrench((-0.05, 0.199, 0.3), (0.0, -3.0, 0.0), DT)  # the lowest corner goes in
    faces = [e.contact_face for e in copies]
    assert faces.count("top") == 1 and original.contact_face is None


def test_the_salient_corners_of_the_slot_have_reverse_contacts():
    corners = {(x, y): box.name for x, y, box in salient_box_corners(load_scene("peg-in-hole"))}
    assert corners == {
        (-0.140, 0.140): "left wall",
        (-0.140, 0.190): "left wall",
        (-0.073, 0.190): "left wall",  # the slot's entrance corners
        (-0.027, 0.190): "right wall",
        (0.040, 0.140): "right wall",
        (0.040, 0.190): "right wall",
    }  # where the walls meet the back wall is no corner of the solid they make
    bc = peg()
    assert len(bc.reverse) == 6
    left = next(c for x, y, c, _ in bc.reverse if (x, y) == (-0.073, 0.190))
    walls = load_scene("peg-in-hole").effects[0].params
    assert left.params.stiffness_n_per_m == walls.stiffness_n_per_m
    assert left.params.damping_ns_per_m == walls.damping_ns_per_m
    assert left.params.predictor_corrector and left.params.friction == walls.friction
    assert left.params.min_m == (-A, -B) and left.params.max_m == (A, B)


def test_a_3d_scene_or_a_bad_size_is_refused():
    with pytest.raises(SceneError, match="2-D"):
        BodyContacts(load_scene("wall"), 2 * A, 2 * B)
    with pytest.raises(ParamError, match="length_m"):
        BodyContacts("peg-in-hole", 0.0, 2 * B)
    with pytest.raises(ParamError, match="width_m"):
        BodyContacts("peg-in-hole", 2 * A, math.nan)
    with pytest.raises(SceneError, match="Scene"):
        BodyContacts(42, 2 * A, 2 * B)  # type: ignore[arg-type]


# ---- the wrench's directions -------------------------------------------------------------


def test_pressed_down_onto_the_entrance_the_force_is_up():
    bc = peg()
    # over the left wall's top, 1 mm in: both bottom corners press, nothing else touches
    w = approach(bc, (-0.100, 0.2015, 0.0), (-0.100, 0.190 + B - 0.001, 0.0))
    assert w[0] == pytest.approx(0.0, abs=1e-12)
    assert w[1] == pytest.approx(2 * K * 0.001, rel=1e-9)  # +y, k d at each corner
    assert w[2] == pytest.approx(0.0, abs=1e-12)  # symmetric: no moment
    assert bc.in_contact and bc.touching == ("left wall",)
    # leaving: nothing
    assert bc.wrench((-0.100, 0.2100, 0.0), (0.0, 0.1, 0.0), DT) == (0.0, 0.0, 0.0)
    assert not bc.in_contact and bc.touching == ()


@pytest.mark.parametrize("tilt", [0.3, -0.3])
def test_an_off_centre_corner_contact_turns_the_block_back(tilt):
    bc = peg()
    # the lowest corner (bottom-left for a positive tilt) presses 1 mm into the right wall
    bx = -A if tilt > 0 else A
    x = 0.005
    cx, cy = corner_world((x, 0.0, tilt), bx, -B)  # its offset from the centre
    end = (x, 0.190 - 0.001 - cy, tilt)
    w = approach(bc, (x, end[1] + 0.003, tilt), end)
    assert w[0] == pytest.approx(0.0, abs=1e-12) and w[1] == pytest.approx(K * 0.001)
    assert w[2] == pytest.approx((cx - x) * w[1])  # r x F about the centre
    assert math.copysign(1.0, w[2]) == -math.copysign(1.0, tilt)  # turns the block back flat
    assert bc.touching == ("right wall",)


def test_the_entrance_corner_pressing_on_the_block_side_is_felt():
    """The block tilted into the slot: its left end's face rests on the entrance corner
    (-0.073, 0.190); none of its own corners touches anything."""
    bc = peg()
    tilt = 0.3
    c, s = math.cos(tilt), math.sin(tilt)
    end = (-0.055, 0.199, tilt)
    start = (end[0] + 0.003 * c, end[1] + 0.003 * s, tilt)  # 3 mm back along its length
    w = approach(bc, start, end)
    dx, dy = -0.073 - end[0], 0.190 - end[1]
    depth = A - abs(c * dx + s * dy)  # of the corner behind the block's left face
    assert 0.0005 < depth < 0.002
    assert all(e.proxy is None for effects in bc.corner_effects for e in effects)
    assert bc.touching == ("left wall",)
    # pushed along its own +x (out of the corner), k depth; the moment d x F
    assert w[0] == pytest.approx(K * depth * c, rel=1e-9)
    assert w[1] == pytest.approx(K * depth * s, rel=1e-9)
    assert w[2] == pytest.approx(dx * w[1] - dy * w[0], rel=1e-9) and w[2] > 0.0

    # and that moment is minus the gradient of the spring energy 1/2 k depth^2 in alpha
    def energy(a: float) -> float:
        return 0.5 * K * (A - abs(math.cos(a) * dx + math.sin(a) * dy)) ** 2

    h = 1e-6
    assert w[2] == pytest.approx(-(energy(tilt + h) - energy(tilt - h)) / (2 * h), rel=1e-5)


def test_a_post_narrower_than_the_block_is_felt_through_its_corners_only():
    post = BoxContact(BoxParams((-0.010, 0.0), (0.010, 0.100), K), 2, "post")
    bc = BodyContacts(Scene("post", 2, [post]), 2 * A, 2 * B)
    end = (0.004, 0.100 + B - 0.001, 0.0)  # off centre: the post is left of the middle
    w = approach(bc, (end[0], end[1] + 0.003, 0.0), end)
    assert all(e.proxy is None for effects in bc.corner_effects for e in effects)
    assert w[0] == pytest.approx(0.0, abs=1e-12) and w[1] == pytest.approx(2 * K * 0.001)
    # reactions at x = -0.010 and +0.010 about the centre at 0.004
    assert w[2] == pytest.approx(K * 0.001 * ((-0.010 - 0.004) + (0.010 - 0.004)))
    assert w[2] < 0.0 and bc.touching == ("post",)


def _energy_forward(tilt: float) -> float:
    """1/2 k d^2 of the lowest corner of the block at the pose below, in the right wall."""
    bx = -A if tilt > 0 else A
    _cx, cy = corner_world((0.005, 0.1995, tilt), bx, -B)
    return 0.5 * K * max(0.0, 0.190 - cy) ** 2


def test_the_moment_is_minus_the_spring_energy_gradient():
    """Conservative springs: the wrench is -grad U with respect to the pose (no damping, no
    friction; the contacts' proxies follow)."""
    walls = [
        BoxContact(dataclasses.replace(e.params, damping_ns_per_m=0.0, friction=None), 2, e.name)
        for e in load_scene("peg-in-hole").effects
    ]
    for tilt in (0.3, -0.2):
        bc = BodyContacts(Scene("walls", 2, walls), 2 * A, 2 * B)
        pose = (0.005, 0.1995, tilt)
        approach(bc, (0.005, 0.210, tilt), pose)
        h = 1e-6
        got = bc.wrench(pose, STILL, DT)
        bc.wrench((0.005, 0.1995, tilt + h), STILL, DT)
        bc.wrench((0.005, 0.1995, tilt - h), STILL, DT)
        expected = -(_energy_forward(tilt + h) - _energy_forward(tilt - h)) / (2 * h)
        assert got[2] == pytest.approx(expected, rel=1e-5)


def test_the_broad_phase_changes_nothing(monkeypatch):
    """Random motions through the slot: the wrench is the same with every point checked
    against every box each cycle."""
    runs = []
    for reach in (body_contact._REACH_M, math.inf):
        monkeypatch.setattr(body_contact, "_REACH_M", reach)
        bc = peg()
        rng = random.Random(7)  # the same motions both times
        out = []
        for _ in range(20):
            bc.reset()
            pose = [rng.uniform(-0.09, -0.01), rng.uniform(0.175, 0.215), rng.uniform(-1, 1)]
            for i in range(150):
                v = (rng.gauss(0, 0.2), rng.gauss(0, 0.2), rng.gauss(0, 3.0))
                out.append((*bc.wrench(tuple(pose), v, DT if i else 0.0), bc.touching))
                pose = [p + DT * q for p, q in zip(pose, v, strict=True)]
        runs.append(out)
    assert runs[0] == runs[1]
    assert sum(1 for w in runs[0] if w[3]) > 100  # the motions did touch


def test_a_corner_inside_at_the_start_feels_nothing_until_it_has_come_out():
    bc = peg()
    inside = (-0.100, 0.195, 0.0)  # bottom corners 5.5 mm into the left wall
    assert bc.wrench(inside, STILL, 0.0) == (0.0, 0.0, 0.0)
    assert bc.wrench(inside, (0.0, -0.1, 0.0), DT) == (0.0, 0.0, 0.0)
    bc.wrench((-0.100, 0.2010, 0.0), STILL, DT)  # out
    assert bc.wrench((-0.100, 0.2000, 0.0), STILL, DT)[1] > 0.0  # and in again: felt


# ---- FEM adhesion ------------------------------------------------------------------------

GEL = FemBlockParams(
    origin_m=(0.0, 0.0),
    width_m=0.08,
    height_m=0.03,
    thickness_m=0.02,
    youngs_modulus_pa=30e3,
    poisson_ratio=0.45,
    cells_x=8,
    cells_y=4,
    damping_ns_per_m=0.5,
)
TOP = 0.03
U = 0.04
P2 = (0.0, 0.0)


def q_at(block: FemBlock, u: float) -> float:
    """q(u) (m/N) on the top face from the block's own table (linear interpolation)."""
    u0, step, q = block.condensed.tables[0]
    s = (u - u0) / step
    j = min(int(s), len(q) - 2)
    return q[j] + (s - j) * (q[j + 1] - q[j])


def test_adhesion_holds_the_tool_until_the_pull_exceeds_the_pull_off_force():
    block = FemBlock(dataclasses.replace(GEL, pull_off_force_n=1.5))
    block.force((U, TOP + 0.01), P2, 0.0)
    assert block.force((U, TOP - 0.002), P2, DT)[1] > 0.0  # pressed: pushed out
    q = q_at(block, U)
    held = []
    for i in range(1, 400):
        d = -1e-5 * i  # pulled out past the surface, 10 um a cycle
        f = block.force((U, TOP + (-d)), (0.0, 0.01), DT)
        if f == (0.0, 0.0):
            break
        assert f[0] == 0.0 and f[1] == pytest.approx(d / q, rel=1e-9)  # towards the block
        held.append(-f[1])
    assert held and max(held) <= 1.5 < max(held) + 1e-5 / q  # held up to 1.5 N, no more
    assert -d / q > 1.5 and block.contact_face is None
    # no adhesion until pressed again: coming back near the surface is not held
    assert block.force((U, TOP + 0.0005), P2, DT) == (0.0, 0.0)
    assert block.force((U, TOP + 0.0001), (0.0, 0.01), DT) == (0.0, 0.0)
    # pressed again: sticks again
    assert block.force((U, TOP - 0.001), P2, DT)[1] > 0.0
    f = block.force((U, TOP + 0.001), P2, DT)
    assert f[1] == pytest.approx(-0.001 / q) and f[1] < 0.0


def test_adhesion_on_a_side_face_pulls_sideways():
    block = FemBlock(dataclasses.replace(GEL, pull_off_force_n=1.0))
    block.force((-0.01, 0.015), P2, 0.0)
    assert block.force((0.001, 0.015), P2, DT)[0] < 0.0  # pressed into the left face
    f = block.force((-0.0005, 0.015), P2, DT)  # pulled 0.5 mm out to the left
    assert f[0] > 0.0 and f[1] == 0.0  # pulled back to the right, into the block


def test_damping_never_pulls_while_the_surface_sticks():
    block = FemBlock(dataclasses.replace(GEL, pull_off_force_n=1.5, damping_ns_per_m=5.0))
    block.force((U, TOP + 0.01), P2, 0.0)
    block.force((U, TOP - 0.001), P2, DT)
    out = (U, TOP + 0.0005)
    spring = block.force(out, P2, DT)[1]
    assert spring == pytest.approx(-0.0005 / q_at(block, U))
    assert block.force(out, (0.0, 0.2), DT)[1] == spring  # moving out: no extra pull
    assert block.force(out, (0.0, -0.1), DT)[1] == pytest.approx(spring + 0.5)  # back in


def test_adhesion_leaves_the_stiffness_the_guard_reads_unchanged():
    plain, sticky = FemBlock(GEL), FemBlock(dataclasses.replace(GEL, pull_off_force_n=1.5))
    assert sticky.stiffness_n_per_m == plain.stiffness_n_per_m
    assert sticky.damping_ns_per_m == plain.damping_ns_per_m
    scene = load_scene("sticky-block")
    assert check_stability(scene, 500.0, mode="refuse").passive
    assert check_stability(scene, 100.0).passive


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_a_bad_pull_off_force_is_refused(bad):
    with pytest.raises(ParamError, match="pull_off_force_n"):
        dataclasses.replace(GEL, pull_off_force_n=bad)


def _law_without_adhesion(block: FemBlock, face, x, v):
    """The FEM block's force law before adhesion, written out: (new face, force)."""
    p = block.params
    x0, y0 = p.origin_m
    x1, y1 = x0 + p.width_m, y0 + p.height_m
    px, py = x
    if face == 0:
        depth, u, lo, hi = y1 - py, px, x0, x1
    elif face == 1:
        depth, u, lo, hi = px - x0, py, y0, y1
    else:
        depth, u, lo, hi = x1 - px, py, y0, y1
    if depth <= 0.0 or not lo <= u <= hi:
        return None, (0.0, 0.0)
    u0, step, q = block.condensed.tables[face]
    s = (u - u0) * (1.0 / step)
    last = len(q) - 2
    if s <= 0.0:
        j, s = 0, 0.0
    else:
        j = int(s)
        if j > last:
            j, s = last, 1.0
        else:
            s -= j
    f = depth / (q[j] + s * (q[j + 1] - q[j]))
    nx, ny = block.condensed.mesh.faces[face].normal
    fn = f - p.damping_ns_per_m * (v[0] * nx + v[1] * ny)
    return face, ((0.0, 0.0) if fn <= 0.0 else (fn * nx, fn * ny))


def test_no_pull_off_force_is_the_block_as_before():
    """pull_off_force_n = 0 (the default): the same forces as the law without adhesion, on
    random prods from above and the sides (entries found by the block itself)."""
    assert GEL.pull_off_force_n == 0.0
    block = FemBlock(GEL)
    rng = random.Random(3)
    touched = 0
    for _ in range(60):
        block.reset()
        x = [rng.uniform(-0.01, 0.09), rng.uniform(0.0, 0.04)]
        for i in range(120):
            x = [x[0] + rng.gauss(0, 0.002), x[1] + rng.gauss(0, 0.002)]
            v = (rng.gauss(0, 0.05), rng.gauss(0, 0.05))
            face_before = None if block.contact_face is None else _FACES[block.contact_face]
            f = block.force(tuple(x), v, DT if i else 0.0)
            if face_before is None:  # an entry (or none) this cycle: the block decides
                face_before = None if block.contact_face is None else _FACES[block.contact_face]
                if face_before is None:
                    assert f == (0.0, 0.0)
                    continue
            face_after, expected = _law_without_adhesion(block, face_before, x, v)
            assert f == expected
            assert (block.contact_face is None) == (face_after is None)
            touched += f != (0.0, 0.0)
    assert touched > 200


_FACES = {"top": 0, "left": 1, "right": 2}
