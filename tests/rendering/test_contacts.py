"""Contacts behind a god-object proxy: plane wall (SPBS paper, 4.3), sphere, box
(planar-environment paper)."""

from __future__ import annotations

import math

import pytest

from host.rendering.contacts import (
    BoxContact,
    BoxParams,
    PlaneParams,
    PlaneWall,
    SphereContact,
    SphereParams,
)
from host.rendering.friction import ContactFriction
from host.rendering.scene import load_scene

STILL3 = (0.0, 0.0, 0.0)
DT = 1e-3


def seed_wall(**kw) -> PlaneWall:
    p = dict(point_m=(0.0, 0.0, 0.020), normal=(0.0, 0.0, -1.0), stiffness_n_per_m=1000.0)
    p.update(kw)
    return PlaneWall(PlaneParams(**p), 3)


def test_wall_force_is_k_times_depth_and_zero_outside():
    wall = seed_wall()
    assert wall.force((0.35, 0.0, 0.0), STILL3, DT) == (0.0, 0.0, 0.0)
    assert wall.force((0.35, 0.0, 0.0199), STILL3, DT) == (0.0, 0.0, 0.0)
    fx, fy, fz = wall.force((0.35, 0.0, 0.023), STILL3, DT)
    assert (fx, fy) == (0.0, 0.0)
    assert fz == pytest.approx(-1000.0 * 0.003)
    assert wall.proxy == pytest.approx((0.35, 0.0, 0.020))
    assert wall.force((0.35, 0.0, 0.019), STILL3, DT) == (0.0, 0.0, 0.0)
    assert wall.proxy is None


def test_shipped_wall_scene_is_the_seed_wall():
    scene = load_scene("wall", dim=3)
    assert scene.force((0.35, 0.0, 0.0), STILL3, DT) == (0.0, 0.0, 0.0)
    f = scene.force((0.35, 0.01, 0.025), STILL3, DT)
    assert f[:2] == (0.0, 0.0) and f[2] == pytest.approx(-5.0)


def test_damping_opposes_entry_and_never_pulls_into_the_wall():
    wall = seed_wall(damping_ns_per_m=2.0)
    wall.force((0.35, 0.0, 0.0), STILL3, DT)  # come from home
    x = (0.35, 0.0, 0.021)  # 1 mm deep: spring 1 N towards -z
    assert wall.force(x, (0.0, 0.0, 0.1), DT)[2] == pytest.approx(-(1.0 + 2.0 * 0.1))
    assert wall.force(x, (0.0, 0.0, -0.1), DT)[2] == pytest.approx(-(1.0 - 2.0 * 0.1))
    # withdrawing fast: the damper would pull the tool in; the normal force stops at zero
    assert wall.force(x, (0.0, 0.0, -10.0), DT) == (0.0, 0.0, 0.0)
    # damping acts only in contact
    assert seed_wall(damping_ns_per_m=2.0).force((0.35, 0.0, 0.0), (0.0, 0.0, 5.0), DT) == (
        0.0,
        0.0,
        0.0,
    )


def test_predictor_corrector_evaluates_the_spring_half_a_period_ahead():
    plain = seed_wall()
    pc = seed_wall(predictor_corrector=True)
    x, v, dt = (0.0, 0.0, 0.022), (0.0, 0.0, 0.05), 2e-3
    for wall in (plain, pc):
        wall.force((0.0, 0.0, 0.0), STILL3, dt)
    # depth predicted at x + v dt / 2
    expected = -1000.0 * (0.002 + 0.05 * dt / 2)
    assert plain.force(x, v, dt)[2] == pytest.approx(-2.0)
    assert pc.force(x, v, dt)[2] == pytest.approx(expected)


def test_thin_plate_proxy_is_not_passed_by_a_large_step():
    plate = seed_wall(thickness_m=0.002)
    assert plate.force((0.0, 0.0, 0.0), STILL3, DT) == (0.0, 0.0, 0.0)
    # one cycle from 20 mm in front to 30 mm behind a 2 mm plate
    f = plate.force((0.0, 0.0, 0.050), STILL3, DT)
    assert f[2] == pytest.approx(-1000.0 * 0.030)
    assert plate.proxy == pytest.approx((0.0, 0.0, 0.020))
    # coming back out the front releases it
    assert plate.force((0.0, 0.0, 0.010), STILL3, DT) == (0.0, 0.0, 0.0)
    # a plain penalty wall would see the tool behind the plate and push nothing: check the
    # geometry really is behind the plate
    fresh = seed_wall(thickness_m=0.002)
    assert fresh.force((0.0, 0.0, 0.050), STILL3, DT) == (0.0, 0.0, 0.0)


def test_plate_is_touched_from_behind_through_its_back_face():
    plate = seed_wall(thickness_m=0.002)
    plate.force((0.0, 0.0, 0.030), STILL3, DT)  # behind (z > 0.022)
    f = plate.force((0.0, 0.0, 0.0215), STILL3, DT)
    assert f[2] == pytest.approx(+1000.0 * 0.0005)


def test_sphere_force_is_radial_k_times_depth():
    s = SphereContact(
        SphereParams(center_m=(0.0, 0.0, 0.0), radius_m=0.01, stiffness_n_per_m=500.0), 3
    )
    assert s.force((0.0, 0.0, 0.02), STILL3, DT) == (0.0, 0.0, 0.0)
    f = s.force((0.0, 0.0, 0.008), STILL3, DT)
    assert f == pytest.approx((0.0, 0.0, 500.0 * 0.002))
    assert s.proxy == pytest.approx((0.0, 0.0, 0.01))


def test_small_sphere_is_not_jumped_through_and_the_proxy_stays_on_the_surface():
    s = SphereContact(
        SphereParams(center_m=(0.0, 0.0, 0.0), radius_m=0.005, stiffness_n_per_m=500.0), 3
    )
    s.force((0.0, 0.0, 0.02), STILL3, DT)
    f = s.force((0.0, 0.0, -0.02), STILL3, DT)  # straight through in one step
    assert f[2] > 0.0  # still held on the side it came from
    assert s.proxy[2] == pytest.approx(0.005)
    # slide round: the proxy stays on the sphere and on the tool's side
    for k in range(1, 40):
        a = 0.02 * k
        tool = (0.004 * math.sin(a), 0.0, 0.004 * math.cos(a) - 0.003)
        s.force(tool, STILL3, DT)
        if s.proxy is not None:
            assert math.dist(s.proxy, (0.0, 0.0, 0.0)) == pytest.approx(0.005)


def test_box_holds_a_tool_that_jumps_through_and_slides_off_an_edge():
    box = BoxContact(
        BoxParams(min_m=(0.0, 0.0, 0.0), max_m=(0.1, 0.1, 0.002), stiffness_n_per_m=1000.0), 3
    )
    box.force((0.05, 0.05, 0.01), STILL3, DT)
    f = box.force((0.05, 0.05, -0.03), STILL3, DT)  # through a 2 mm plate
    assert f == pytest.approx((0.0, 0.0, 1000.0 * 0.032))
    # slide under the top face past the edge, out of the box: released
    assert box.force((0.09, 0.05, -0.001), STILL3, DT)[2] > 0.0
    assert box.force((0.12, 0.05, -0.001), STILL3, DT) == (0.0, 0.0, 0.0)


def test_box_in_2d_is_a_rectangle():
    box = BoxContact(BoxParams(min_m=(0.0, 0.0), max_m=(0.1, 0.05), stiffness_n_per_m=200.0), 2)
    box.force((-0.01, 0.02), (0.0, 0.0), DT)
    assert box.force((0.003, 0.02), (0.0, 0.0), DT) == pytest.approx((-200.0 * 0.003, 0.0))


def test_contact_friction_sticks_then_slides_at_mu_times_normal_force():
    fr = ContactFriction(static_coefficient=0.6, coulomb_coefficient=0.4, stiffness_n_per_m=800.0)
    floor = PlaneWall(
        PlaneParams(point_m=(0.0, 0.0), normal=(0.0, 1.0), stiffness_n_per_m=1000.0, friction=fr),
        2,
    )
    floor.force((0.0, 0.01), (0.0, 0.0), DT)
    x = 0.0
    forces = []
    for _ in range(400):  # pressed 5 mm in (5 N), dragged 4 mm along +x at 10 mm/s
        x += 0.01 * DT
        forces.append(floor.force((x, -0.005), (0.01, 0.0), DT))
    assert all(f[1] == pytest.approx(5.0) for f in forces)
    tangential = [f[0] for f in forces]
    assert all(t <= 0.0 for t in tangential)  # friction opposes the motion
    assert min(tangential) >= -0.6 * 5.0 - 1e-9  # never above the breakaway force
    assert min(tangential) < -0.59 * 5.0  # ... but it reaches it before slipping
    assert tangential[-1] == pytest.approx(-0.4 * 5.0)  # sliding: Coulomb force


@pytest.mark.parametrize(
    ("make", "expected_fz"),
    [
        (seed_wall, -1000.0 * 0.005),
        (lambda: seed_wall(thickness_m=0.01), -1000.0 * 0.005),
        (  # surface at z = 0.01 on the axis
            lambda: SphereContact(
                SphereParams(center_m=(0.0, 0.0, 0.05), radius_m=0.04, stiffness_n_per_m=500.0), 3
            ),
            -500.0 * 0.015,
        ),
        (
            lambda: BoxContact(
                BoxParams(min_m=(-0.1, -0.1, 0.02), max_m=(0.1, 0.1, 0.2), stiffness_n_per_m=500.0),
                3,
            ),
            -500.0 * 0.005,
        ),
    ],
)
def test_a_tool_inside_on_the_first_cycle_feels_nothing_until_it_comes_out(make, expected_fz):
    effect = make()
    inside = (0.0, 0.0, 0.025)
    for _ in range(3):
        assert effect.force(inside, (0.0, 0.0, 0.01), DT) == (0.0, 0.0, 0.0)
    effect.force((0.0, 0.0, 0.0), STILL3, DT)  # out
    assert effect.force(inside, STILL3, DT) == pytest.approx((0.0, 0.0, expected_fz))
    effect.reset()  # reset forgets: inside again is a fresh start
    assert effect.force(inside, STILL3, DT) == (0.0, 0.0, 0.0)


def test_hiphad_home_inside_the_seed_wall_gets_no_kick():
    scene = load_scene("wall")
    home = (0.1, 0.1, 0.1)  # HIPHAD's home, 80 mm behind the wall's surface
    assert scene.force(home, STILL3, DT) == (0.0, 0.0, 0.0)
    assert scene.force((0.1, 0.1, 0.09), STILL3, DT) == (0.0, 0.0, 0.0)
