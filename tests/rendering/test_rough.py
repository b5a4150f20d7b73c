"""The planar-robot report's rough wall: random stiffness and thickness along the edge, seeded."""

from __future__ import annotations

import pytest

from host.rendering.rough import RoughWall, RoughWallParams

DT = 1e-3


def wall(seed: int, dim: int = 2) -> RoughWall:
    point, normal = ((0.0, 0.1), (0.0, -1.0)) if dim == 2 else ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    return RoughWall(
        RoughWallParams(
            point_m=point,
            normal=normal,
            stiffness_min_n_per_m=800.0,
            stiffness_max_n_per_m=1200.0,
            roughness_m=0.001,
            seed=seed,
        ),
        dim,
    )


def profile(w: RoughWall, n: int = 50) -> list[tuple[float, ...]]:
    return [w.force((0.0005 + 0.001 * i, 0.102), (0.0, 0.0), DT) for i in range(n)]


def test_same_seed_same_wall_other_seed_other_wall():
    assert profile(wall(7)) == profile(wall(7))
    assert profile(wall(7)) != profile(wall(8))


def test_stiffness_and_thickness_vary_along_the_edge_within_bounds():
    w = wall(3)
    forces = [f[1] for f in profile(w)]
    assert len(set(forces)) > 40  # a different cell every millimetre
    for i in range(50):
        x = (0.0005 + 0.001 * i, 0.102)
        k, h = w.cell_stiffness_and_height(x)
        assert 800.0 <= k <= 1200.0 and 0.0 <= h <= 0.001
        # 2 mm behind the base plane, plus the cell's thickness
        assert forces[i] == pytest.approx(-k * (0.002 + h))


def test_outside_every_cell_the_force_is_zero():
    w = wall(3)
    assert w.force((0.01, 0.0985), (0.0, 0.0), DT) == (0.0, 0.0)


def test_rough_wall_in_3d_has_cells_in_both_surface_directions():
    w = wall(5, dim=3)
    a = w.force((0.0005, 0.0005, -0.001), (0.0, 0.0, 0.0), DT)
    b = w.force((0.0005, 0.0015, -0.001), (0.0, 0.0, 0.0), DT)
    c = w.force((0.0015, 0.0005, -0.001), (0.0, 0.0, 0.0), DT)
    assert a[2] > 0 and len({a, b, c}) == 3
