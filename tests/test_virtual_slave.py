"""The planar-environment paper's virtual slave: a rigid block simulated at the loop's rate in
contact with a scene (free motion, passivity in contact, a tilted peg into the slot, sticking
to the sticky block)."""

from __future__ import annotations

import dataclasses
import itertools
import math

import pytest

from host.rendering import BlockParams, BodyContacts, VirtualSlave
from host.rendering.contacts import BoxContact, BoxParams
from host.rendering.errors import ParamError, SceneError
from host.rendering.scene import Scene, load_scene
from host.rendering.slave import SlaveStep

HOME = (-0.050, 0.210, 0.0)
A, B = 0.021, 0.0105
ZERO = (0.0, 0.0, 0.0)


def slave(scene="peg-in-hole", pose=HOME) -> VirtualSlave:
    """A slave of the paper's block at rest at ``pose`` in ``scene``, after its first cycle."""
    s = VirtualSlave(BlockParams(), scene, pose)
    s.step(ZERO, 0.0)
    return s


def launch(s: VirtualSlave, velocity, dt: float) -> None:
    """Give ``s`` (at rest, out of contact) ``velocity`` by a control impulse M v / dt over
    one cycle (it moves by dt v meanwhile)."""
    m, i = s.block.mass_kg, s.block.inertia_kgm2
    vx, vy, w = velocity
    s.step((m * vx / dt, m * vy / dt, i * w / dt), dt)
    assert s.velocity == pytest.approx(velocity, rel=1e-12, abs=1e-15)


def spring_energy(bc: BodyContacts, pose) -> float:
    """1/2 k |proxy - point|^2 over the contacts in touch, at ``pose`` (where the contacts were
    last evaluated): the block's corners in the scene's boxes, the boxes' corners in the
    block (friction's bristle springs are left out: they only add)."""
    x, y, a = pose
    c, s = math.cos(a), math.sin(a)
    u = 0.0
    for (bx, by), effects in zip(bc.corners_body, bc.corner_effects, strict=True):
        px, py = x + c * bx - s * by, y + s * bx + c * by
        for e in effects:
            p = e.proxy
            if p is not None:
                u += 0.5 * e.params.stiffness_n_per_m * ((p[0] - px) ** 2 + (p[1] - py) ** 2)
    for cx, cy, contact, _name in bc.reverse:
        p = contact.proxy
        if p is not None:
            dx, dy = cx - x, cy - y
            qx, qy = c * dx + s * dy, c * dy - s * dx
            k = contact.params.stiffness_n_per_m
            u += 0.5 * k * ((p[0] - qx) ** 2 + (p[1] - qy) ** 2)
    return u


def energies(s: VirtualSlave, steps: int, dt: float, control=ZERO):
    """Run ``steps`` cycles; per cycle (total energy at its start, kinetic energy after it,
    in contact). The total is kinetic + spring energy at the state the contacts were
    evaluated at (the cycle's start)."""
    out = []
    for _ in range(steps):
        pose, ke = s.pose, s.kinetic_energy()
        r = s.step(control, dt)
        out.append((ke + spring_energy(s.contacts, pose), s.kinetic_energy(), r.in_contact))
    return out


# ---- the block ---------------------------------------------------------------------------


def test_the_block_is_the_papers():
    b = BlockParams()
    assert (b.length_m, b.width_m, b.mass_kg, b.inertia_kgm2) == (0.042, 0.021, 2.0, 0.0016)
    # the paper's inertia is over four times a uniform block's
    assert b.inertia_kgm2 > 4 * b.mass_kg * (b.length_m**2 + b.width_m**2) / 12


@pytest.mark.parametrize("key", ["length_m", "width_m", "mass_kg", "inertia_kgm2"])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_a_bad_block_is_refused(key, bad):
    with pytest.raises(ParamError, match=key) as err:
        BlockParams(**{key: bad})
    assert isinstance(err.value, SceneError) and isinstance(err.value, ValueError)


def test_environments_it_accepts():
    assert VirtualSlave().contacts.scene.effects == ()  # free space
    peg = load_scene("peg-in-hole")
    for env in ("peg-in-hole", peg, peg.source, BodyContacts(peg, 0.042, 0.021)):
        s = VirtualSlave(BlockParams(), env, HOME)
        assert s.contacts.scene.name == "peg-in-hole" and s.pose == HOME
    with pytest.raises(SceneError, match="block"):
        VirtualSlave(BlockParams(), BodyContacts(peg, 0.05, 0.021), HOME)
    with pytest.raises(ParamError, match="pose0"):
        VirtualSlave(BlockParams(), peg, (0.0, math.nan, 0.0))


# ---- free motion -------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [1e-3, 5e-4])
def test_free_motion_keeps_momentum_and_kinetic_energy_exactly(dt):
    s = slave(None, (0.0, 0.0, 0.0))
    launch(s, (0.3, -0.2, 5.0), dt)
    v0, e0 = s.velocity, s.kinetic_energy()
    x0 = s.pose
    n = 2000
    for _ in range(n):
        r = s.step(ZERO, dt)
        assert r.velocity == v0 and r.wrench == ZERO and not r.in_contact
    assert s.kinetic_energy() == e0  # exactly
    m = s.block.mass_kg
    assert (m * s.velocity[0], m * s.velocity[1]) == (m * v0[0], m * v0[1])
    assert s.pose == pytest.approx(tuple(p + n * dt * v for p, v in zip(x0, v0, strict=True)))


def test_a_constant_wrench_gives_f_over_m_and_tau_over_i():
    dt = 1e-3
    s = slave(None, (0.0, 0.0, 0.0))
    f = (0.4, -1.0, 2e-4)
    n = 1000
    for _ in range(n):
        s.step(f, dt)
    m, i = s.block.mass_kg, s.block.inertia_kgm2
    acc = (f[0] / m, f[1] / m, f[2] / i)
    t = n * dt
    assert s.velocity == pytest.approx(tuple(a * t for a in acc), rel=1e-9)
    # semi-implicit Euler: x_n = a dt^2 n (n + 1) / 2, i.e. a t^2 / 2 plus a t dt / 2
    assert s.pose == pytest.approx(tuple(a * dt * dt * n * (n + 1) / 2 for a in acc), rel=1e-9)
    assert s.pose == pytest.approx(tuple(a * t * t / 2 for a in acc), rel=2.0 / n)


def test_a_zero_dt_does_not_move_it_and_a_bad_wrench_is_refused():
    s = slave(None, (0.1, 0.2, 0.3))
    launch(s, (0.1, 0.0, 1.0), 1e-3)
    pose, vel = s.pose, s.velocity
    r = s.step((5.0, 5.0, 1.0), 0.0)
    assert (r.pose, r.velocity) == (pose, vel) == (s.pose, s.velocity)
    for bad in ((math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, -math.inf), (1.0, 2.0)):
        with pytest.raises(ParamError, match="control_wrench"):
            s.step(bad, 1e-3)
    with pytest.raises(ParamError, match="control_wrench"):
        s.step("abc", 1e-3)  # type: ignore[arg-type]
    for bad_dt in (-1e-3, math.nan, math.inf, None):
        with pytest.raises(ParamError, match="dt"):
            s.step(ZERO, bad_dt)
    assert (s.pose, s.velocity) == (pose, vel)  # nothing was integrated


def test_a_refused_wrench_leaves_the_contacts_untouched():
    """Twin slaves pressing on the walls; one is also sent a NaN wrench each cycle."""
    a, b = slave(), slave()
    for _ in range(600):
        ra = a.step((0.0, -3.0, 0.01), 1e-3)
        with pytest.raises(ParamError):
            b.step((math.nan, -3.0, 0.01), 1e-3)
        rb = b.step((0.0, -3.0, 0.01), 1e-3)
        assert ra == rb
    assert a.in_contact


def test_the_step_reports_pose_velocity_wrench_and_what_touches():
    s = slave(pose=(-0.100, 0.2015, 0.0))  # over the left wall's top, 1 mm above
    for _ in range(300):
        r = s.step((0.0, -2.0, 0.0), 1e-3)
    assert isinstance(r, SlaveStep) and r.in_contact and r.touching == ("left wall",)
    assert (r.pose, r.velocity, r.wrench) == (s.pose, s.velocity, s.wrench)
    assert r.wrench[1] > 0.0  # the wall holds it up
    assert s.touching == r.touching and s.in_contact


def test_reset_puts_it_at_rest_and_forgets_the_contacts():
    s = slave(pose=(-0.100, 0.2015, 0.0))
    for _ in range(300):
        s.step((0.0, -2.0, 0.0), 1e-3)
    s.reset((-0.100, 0.195, 0.0))  # its bottom corners 5.5 mm inside the left wall
    assert s.pose == (-0.100, 0.195, 0.0) and s.velocity == ZERO and s.kinetic_energy() == 0.0
    for dt in (0.0, 1e-3, 1e-3):  # found inside: nothing until it has come out
        assert s.step(ZERO, dt).wrench == ZERO
    s.reset()
    assert s.pose == (-0.100, 0.2015, 0.0)


# ---- passivity ---------------------------------------------------------------------------

#: symplectic Euler's energy oscillates by O(omega dt) of the energy in a contact while it
#: lasts (about 0.1 % here); what it ends a bounce with is not above what it started with
IN_CONTACT_TOLERANCE = 2e-3

THROWS = [  # x0 (m), tilt (rad), speed (m/s), direction of flight (rad from +x)
    (-0.100, 0.0, 0.3, -math.pi / 2),  # flat onto the left wall's top
    (-0.074, 0.0, 0.6, -math.pi / 3),  # onto the entrance corner
    (-0.050, 0.3, 0.3, -math.pi / 2),  # tilted into the slot
    (-0.050, -0.5, 0.6, -2 * math.pi / 3),
    (-0.027, 1.0, 0.1, -math.pi / 2),  # on its corner, at the right entrance corner
    (-0.027, 0.785, 0.6, -math.pi / 3),
    (0.000, -0.5, 0.3, -2 * math.pi / 3),
]


@pytest.mark.parametrize("dt", [1e-3, 2e-3])
@pytest.mark.parametrize("x0, tilt, speed, direction", THROWS)
def test_thrown_onto_the_walls_it_never_gains_energy(dt, x0, tilt, speed, direction):
    s = slave(pose=(x0, 0.228, tilt))
    launch(s, (speed * math.cos(direction), speed * math.sin(direction), 0.0), dt)
    e0 = s.kinetic_energy()
    run = energies(s, int(0.5 / dt), dt)
    assert any(c for _, _, c in run), "it never touched"
    assert max(e for e, _, _ in run) <= e0 * (1.0 + IN_CONTACT_TOLERANCE)
    before, touching = e0, False
    for _total, ke, contact in run:
        if contact:
            touching = True
        elif touching:  # a bounce ended
            assert ke <= before
            before, touching = ke, False
    assert s.kinetic_energy() <= e0


def closed_slot(damped: bool) -> Scene:
    """The peg-in-hole walls with a lid 10 mm above the entrance (the block stays in);
    undamped: no damping, no predictor-corrector, no friction."""
    walls = load_scene("peg-in-hole").effects
    if not damped:
        walls = [
            BoxContact(
                dataclasses.replace(
                    e.params, damping_ns_per_m=0.0, predictor_corrector=False, friction=None
                ),
                2,
                e.name,
            )
            for e in walls
        ]
    lid = BoxContact(BoxParams((-0.140, 0.200), (0.040, 0.230), 1000.0), 2, "lid")
    return Scene("closed slot", 2, [*walls, lid])


@pytest.mark.parametrize("dt, velocity", [(1e-3, (0.08, 0.0, 0.3)), (2e-3, (-0.09, 0.003, 0.4))])
def test_without_damping_or_friction_the_energy_stays_bounded(dt, velocity):
    """Rattling in the closed slot for 10 s, dozens of bounces: no growth."""
    s = slave(closed_slot(damped=False), (-0.050, 0.186, 0.0))
    launch(s, velocity, dt)
    e0 = s.kinetic_energy()
    run = energies(s, int(10.0 / dt), dt)
    bounces = sum(1 for a, b in itertools.pairwise(run) if b[2] and not a[2])
    assert bounces >= 20
    quarter = len(run) // 4
    first = max(e for e, _, _ in run[:quarter])
    last = max(e for e, _, _ in run[-quarter:])
    assert max(e for e, _, _ in run) <= e0 * 1.05  # the in-contact oscillation only
    assert last <= first  # no growth


# ---- peg in hole -------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [1e-3, 2e-3])
@pytest.mark.parametrize("tilt", [0.2, -0.2])
def test_a_tilted_block_enters_the_slot(dt, tilt):
    """A teleoperation-like controller: a spring-damper coupling holds x and the tilt while
    2 N pushes down; after 1 s the tilt's target is 0. The block goes in tilted, its lower
    corner first, and ends flat on the back wall."""
    s = slave(pose=(-0.050, 0.212, tilt))
    entered = None
    touched: set[str] = set()
    for i in range(int(4.0 / dt)):
        (x, _y, a), (vx, _vy, w) = s.pose, s.velocity
        target = tilt if i * dt < 1.0 else 0.0
        r = s.step((-200.0 * (x + 0.050) - 20.0 * vx, -2.0, -0.05 * (a - target) - 0.004 * w), dt)
        touched |= set(r.touching)
        low = r.pose[1] - (A * abs(math.sin(r.pose[2])) + B * math.cos(r.pose[2]))
        if entered is None and low < 0.185:  # its lowest corner 5 mm into the slot
            entered = r.pose[2]
    assert entered == pytest.approx(tilt, abs=0.02)  # went in tilted
    x, y, a = s.pose
    assert abs(a) < 0.01 and abs(x + 0.050) < 0.002  # flat, in the middle
    assert 0.1825 - 0.0015 < y < 0.1825  # resting on the back wall (2 N on 2 corners)
    assert s.touching == ("back wall",) and touched == {"left wall", "right wall", "back wall"}


# ---- sticky block ------------------------------------------------------------------------


def test_pressed_into_the_sticky_block_and_pulled_away_it_is_held_then_released():
    """A coupling spring (200 N/m) pulls the slave, tilted so that one corner presses, down
    into the sticky block and back up, twice: held (force towards the block) until the pull
    exceeds 1.5 N, then let go; pressed again, it sticks again."""
    dt, tilt = 1e-3, 0.15
    s = slave("sticky-block", (-0.050, 0.200, tilt))
    down = [0.200 - 0.012 * i / 1000 for i in range(1000)]  # the coupling's other end (m)
    up = [0.188 + 0.030 * i / 3000 for i in range(3000)]
    path = (down + up) * 2
    log = []
    for target in path:
        (x, y, a), (vx, vy, w) = s.pose, s.velocity
        control = (
            -200.0 * (x + 0.050) - 20.0 * vx,
            200.0 * (target - y) - 20.0 * vy,
            -0.5 * (a - tilt) - 0.02 * w,
        )
        r = s.step(control, dt)
        log.append((target, r.wrench[1], r.in_contact))
    episodes = []  # (start, end) of each contact
    for i in range(1, len(log)):
        if log[i][2] and not log[i - 1][2]:
            episodes.append([i, None])
        elif log[i - 1][2] and not log[i][2]:
            episodes[-1][1] = i
    assert len(episodes) == 2  # pressed twice, let go twice
    for start, end in episodes:
        assert end is not None
        pulls = [-fy for _, fy, _ in log[start:end] if fy < 0.0]
        assert pulls, "never held"
        assert max(pulls) <= 1.5 and max(pulls) > 1.45  # held up to the pull-off force
        assert log[end - 1][0] > 0.200  # held well after the surface (0.1985 for this tilt)
        assert all(fy == 0.0 for _, fy, c in log[end : end + 200])  # then let go
