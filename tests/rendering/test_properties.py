"""Property tests: random tool motion never gives NaN or infinite forces; contacts only push;
saturation keeps direction."""

from __future__ import annotations

import functools
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from host.rendering.contacts import (
    BoxContact,
    BoxParams,
    PlaneParams,
    PlaneWall,
    SphereContact,
    SphereParams,
)
from host.rendering.friction import ContactFriction, DryFriction, DryFrictionParams
from host.rendering.scene import Scene, available_scenes, load_scene
from host.rendering.vec import saturate

coord = st.floats(min_value=-0.5, max_value=0.5, allow_nan=False, allow_infinity=False)
speed = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False, allow_infinity=False)
period = st.one_of(st.just(0.0), st.floats(min_value=1e-5, max_value=0.05))


def motion(dim: int):
    step = st.tuples(st.tuples(*[coord] * dim), st.tuples(*[speed] * dim), period)
    return st.lists(step, min_size=1, max_size=25)


@functools.cache
def shipped(name: str) -> Scene:
    return load_scene(name)


FRICTION = ContactFriction(
    static_coefficient=0.8, coulomb_coefficient=0.5, stiffness_n_per_m=900.0, damping_ns_per_m=1.0
)


def extra_scene(dim: int) -> Scene:
    z = (0.0,) * dim
    effects = [
        PlaneWall(
            PlaneParams(
                point_m=z,
                normal=(0.0,) * (dim - 1) + (1.0,),
                stiffness_n_per_m=800.0,
                damping_ns_per_m=1.0,
                thickness_m=0.003,
                predictor_corrector=True,
                friction=FRICTION,
            ),
            dim,
        ),
        SphereContact(
            SphereParams(
                center_m=(0.1,) * dim,
                radius_m=0.02,
                stiffness_n_per_m=500.0,
                damping_ns_per_m=0.5,
                friction=FRICTION,
            ),
            dim,
        ),
        BoxContact(
            BoxParams(
                min_m=(-0.2,) * dim,
                max_m=(-0.1,) * dim,
                stiffness_n_per_m=700.0,
                damping_ns_per_m=0.5,
                friction=FRICTION,
            ),
            dim,
        ),
        DryFriction(
            DryFrictionParams(
                static_force_n=1.0,
                coulomb_force_n=0.5,
                stiffness_n_per_m=1000.0,
                damping_ns_per_m=0.5,
            ),
            dim,
        ),
    ]
    return Scene(f"extra-{dim}d", dim, effects)


EXTRA = {2: extra_scene(2), 3: extra_scene(3)}


def run(scene: Scene, steps) -> None:
    scene.reset()
    for x, v, dt in steps:
        f = scene.force(x, v, dt)
        assert len(f) == scene.dim
        assert all(math.isfinite(c) for c in f), (scene.name, x, v, dt, f)


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_shipped_scenes_never_give_non_finite_forces(data):
    for name in available_scenes():
        scene = shipped(name)
        run(scene, data.draw(motion(scene.dim), label=name))


@settings(max_examples=60, deadline=None)
@given(steps2=motion(2), steps3=motion(3))
def test_contacts_with_friction_never_give_non_finite_forces(steps2, steps3):
    run(EXTRA[2], steps2)
    run(EXTRA[3], steps3)


@settings(max_examples=60, deadline=None)
@given(steps=motion(3))
def test_the_seed_wall_only_ever_pushes_the_tool_back_out(steps):
    scene = shipped("wall")
    scene.reset()
    for x, v, dt in steps:
        fx, fy, fz = scene.force(x, v, dt)
        assert fx == 0.0 and fy == 0.0 and fz <= 0.0
        if x[2] < 0.020:
            assert fz == 0.0


@given(
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=2, max_size=3),
    st.floats(min_value=1e-3, max_value=1e3),
)
def test_saturate_bounds_the_norm_and_keeps_the_direction(force, limit):
    out = saturate(force, limit)
    assert len(out) == len(force) and all(math.isfinite(c) for c in out)
    size = math.hypot(*out)
    assert size <= limit * (1.0 + 1e-12)
    norm = math.hypot(*force)
    if math.isfinite(norm):  # one factor for every component: the direction is kept
        factor = min(1.0, limit / norm) if norm > 0.0 else 1.0
        for o, f in zip(out, force, strict=True):
            assert math.isclose(o, f * factor, rel_tol=1e-9, abs_tol=1e-300)
    else:
        assert out == (0.0,) * len(force)


def test_nan_input_gives_zero_force_everywhere():
    for name in available_scenes():
        scene = shipped(name)
        nan = (math.nan,) * scene.dim
        assert scene.force(nan, nan, 1e-3) == (0.0,) * scene.dim
