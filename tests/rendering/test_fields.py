"""The planar-robot report's fields as effects: spring matrix (7), damping areas (8),
facilitating areas (9), and their sum in a scene (10)."""

from __future__ import annotations

import pytest

from host.rendering.effect import Region
from host.rendering.errors import ParamError
from host.rendering.fields import (
    DampingArea,
    DampingAreaParams,
    FacilitatingArea,
    FacilitatingAreaParams,
    Spring,
    SpringParams,
)
from host.rendering.scene import Scene

DT = 1e-3


def test_spring_matrix_couples_the_axes():
    k = ((300.0, 50.0), (50.0, 200.0))
    s = Spring(SpringParams(anchor_m=(0.1, 0.2), stiffness_matrix_n_per_m=k), 2)
    f = s.force((0.11, 0.2), (0.0, 0.0), DT)  # 10 mm along +x
    assert f == pytest.approx((-3.0, -0.5))
    f = s.force((0.1, 0.19), (0.0, 0.0), DT)  # 10 mm along -y
    assert f == pytest.approx((0.5, 2.0))
    assert s.stiffness_n_per_m == pytest.approx(250.0 + (50.0**2 + 50.0**2) ** 0.5)


def test_spring_refuses_asymmetric_or_negative_matrices():
    with pytest.raises(ParamError, match="symmetric"):
        SpringParams(anchor_m=(0.0, 0.0), stiffness_matrix_n_per_m=((1.0, 2.0), (0.0, 1.0)))
    with pytest.raises(ParamError, match="semi-definite"):
        SpringParams(anchor_m=(0.0, 0.0), stiffness_matrix_n_per_m=((1.0, 3.0), (3.0, 1.0)))


def test_damping_area_hinders_for_positive_k_and_assists_for_negative_k():
    v = (0.1, -0.2)
    hinder = DampingArea(DampingAreaParams(k_damping_ns_per_m=2.0), 2)
    assist = DampingArea(DampingAreaParams(k_damping_ns_per_m=-2.0), 2)
    fh = hinder.force((0.0, 0.0), v, DT)
    fa = assist.force((0.0, 0.0), v, DT)
    assert fh == pytest.approx((-0.2, 0.4))
    assert fh[0] * v[0] + fh[1] * v[1] < 0.0  # takes energy
    assert fa[0] * v[0] + fa[1] * v[1] > 0.0  # gives energy
    assert assist.damping_ns_per_m == 2.0


def test_areas_act_only_inside_their_region():
    area = DampingArea(
        DampingAreaParams(
            k_damping_ns_per_m=1.0, region=Region(min_m=(0.0, 0.0), max_m=(0.1, 0.1))
        ),
        2,
    )
    assert area.force((0.05, 0.05), (1.0, 0.0), DT) == (-1.0, -0.0)
    assert area.force((0.15, 0.05), (1.0, 0.0), DT) == (0.0, 0.0)
    ball = Region(center_m=(0.0, 0.0, 0.0), radius_m=0.01)
    f = FacilitatingArea(FacilitatingAreaParams(force_n=(0.0, 0.0, 1.0), region=ball), 3)
    assert f.force((0.0, 0.0, 0.009), (0.0, 0.0, 0.0), DT) == (0.0, 0.0, 1.0)
    assert f.force((0.0, 0.0, 0.011), (0.0, 0.0, 0.0), DT) == (0.0, 0.0, 0.0)


def test_facilitating_area_pushes_along_its_direction_plus_eq9():
    f = FacilitatingArea(FacilitatingAreaParams(force_n=(0.5, 0.0), gain_ns_per_m=2.0), 2)
    assert f.force((0.0, 0.0), (0.0, 0.0), DT) == pytest.approx((0.5, 0.0))
    # eq. (9): |d . v| along d, whichever way the tool moves along d
    assert f.force((0.0, 0.0), (0.1, 0.3), DT) == pytest.approx((0.5 + 0.2, 0.0))
    assert f.force((0.0, 0.0), (-0.1, 0.3), DT) == pytest.approx((0.5 + 0.2, 0.0))


def test_forces_of_effects_add_up_in_a_scene():
    spring = Spring(SpringParams(anchor_m=(0.0, 0.0), stiffness_n_per_m=100.0), 2)
    damper = DampingArea(DampingAreaParams(k_damping_ns_per_m=3.0), 2)
    push = FacilitatingArea(FacilitatingAreaParams(force_n=(0.0, 0.25)), 2)
    scene = Scene("sum", 2, [spring, damper, push])
    x, v = (0.01, -0.02), (0.1, 0.0)
    parts = [e.force(x, v, DT) for e in (spring, damper, push)]
    total = scene.force(x, v, DT)
    assert total == pytest.approx(tuple(sum(c) for c in zip(*parts, strict=True)))
    assert total == pytest.approx((-1.0 - 0.3, 2.0 + 0.25))
    assert scene.last_force == total
