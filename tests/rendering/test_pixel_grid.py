"""The planar-robot report's pixel-grid environment: six channels per pixel, forces of the
channels add."""

from __future__ import annotations

import numpy as np
import pytest

from host.rendering.errors import ParamError
from host.rendering.pixel_grid import (
    CH_DAMPING,
    CH_DX,
    CH_DY,
    CH_FX,
    CH_FY,
    CH_TYPE,
    PixelArea,
    PixelGrid,
    PixelGridParams,
    PixelType,
)
from host.rendering.scene import load_scene

DT = 1e-3


def small_grid() -> np.ndarray:
    g = np.zeros((4, 3, 6))
    g[1, 2] = (PixelType.SPRING, 0.5, -0.25, 0.0, 0.0, 0.0)
    g[2, 1] = (PixelType.DAMPING, 0.0, 0.0, 2.0, 0.0, 0.0)
    g[3, 0] = (PixelType.FACILITATING, 0.0, 0.0, 0.0, 3.0, 4.0)
    g[0, 0] = (PixelType.SPRING, 1.0, 2.0, 1.0, 0.0, 2.0)  # stacked: every channel at once
    return g


def grid_from(data: np.ndarray) -> PixelGrid:
    return PixelGrid(PixelGridParams(origin_m=(0.1, -0.2), pixel_m=0.01, cells=data.tolist()))


def test_lookup_reads_the_pixel_under_the_tool_and_sums_its_channels():
    g = grid_from(small_grid())
    # pixel (1, 2): x in [0.11, 0.12), y in [-0.18, -0.17)
    assert g.pixel((0.115, -0.175)) == (1, 2)
    assert g.force((0.115, -0.175), (0.3, 0.3), DT) == pytest.approx((0.5, -0.25))
    # damping: -k v
    assert g.force((0.125, -0.185), (0.1, -0.2), DT) == pytest.approx((-0.2, 0.4))
    # facilitating, eq. (9): |d . v| d / |d|, d = (3, 4)
    v = (0.1, 0.0)
    assert g.force((0.135, -0.195), v, DT) == pytest.approx((0.3 * 0.6, 0.3 * 0.8))
    # everything at once: f + (-k v) + |d . v| d / |d|
    assert g.force((0.105, -0.195), (0.1, 0.1), DT) == pytest.approx(
        (1.0 - 0.1 + 0.0, 2.0 - 0.1 + 0.2)
    )
    assert g.channels((0.105, -0.195)) == (1.0, 1.0, 2.0, 1.0, 0.0, 2.0)


def test_outside_the_grid_is_free_space():
    g = grid_from(small_grid())
    for x in ((0.099, -0.19), (0.141, -0.19), (0.12, -0.201), (0.12, -0.17), (float("nan"), 0.0)):
        assert g.force(x, (1.0, 1.0), DT) == (0.0, 0.0)


def test_npy_file_round_trip(tmp_path):
    data = small_grid()
    np.save(tmp_path / "env.npy", data)
    g = PixelGrid(PixelGridParams(origin_m=(0.1, -0.2), pixel_m=0.01, file=tmp_path / "env.npy"))
    assert np.array_equal(g.to_array(), data)
    assert g.force((0.115, -0.175), (0.0, 0.0), DT) == pytest.approx((0.5, -0.25))


def test_bad_grids_are_refused_naming_the_key(tmp_path):
    with pytest.raises(ParamError) as err:
        grid_from(np.zeros((4, 3, 5)))
    assert err.value.key == "cells"
    bad = small_grid()
    bad[0, 0, CH_TYPE] = 9
    with pytest.raises(ParamError, match="type codes"):
        grid_from(bad)
    np.save(tmp_path / "nan.npy", np.full((2, 2, 6), np.nan))
    with pytest.raises(ParamError, match="NaN") as err:
        PixelGrid(PixelGridParams(file=tmp_path / "nan.npy"))
    assert err.value.key == "file"


def test_editor_areas_rasterise_per_the_seed():
    areas = (
        PixelArea(
            kind="spring",
            min_m=(0.0, 0.0),
            max_m=(0.02, 0.02),
            anchor_m=(0.01, 0.01),
            stiffness_matrix_n_per_m=((100.0, 0.0), (0.0, 200.0)),
        ),
        PixelArea(kind="damping", min_m=(0.0, 0.0), max_m=(0.02, 0.02), k_damping_ns_per_m=-1.0),
        PixelArea(
            kind="rigid_wall",
            min_m=(0.03, 0.0),
            max_m=(0.04, 0.02),
            normal=(-1.0, 0.0),
            stiffness_n_per_m=1000.0,
        ),
    )
    g = PixelGrid(PixelGridParams(origin_m=(0.0, 0.0), pixel_m=0.001, size=(50, 30), areas=areas))
    # spring pixel centre (0.0155, 0.0045): f = -K (c - anchor); assisting damping +v
    f = g.force((0.0151, 0.0041), (0.1, 0.0), DT)
    assert f == pytest.approx((-100.0 * 0.0055 + 0.1, 200.0 * 0.0055))
    c = g.channels((0.0151, 0.0041))
    assert c[CH_TYPE] == PixelType.DAMPING  # the last area drawn names the pixel
    assert c[CH_DAMPING] == -1.0 and c[CH_DX] == c[CH_DY] == 0.0
    # wall: face at x = 0.03, pushing -x by k times the depth of the pixel centre
    assert g.force((0.0352, 0.01), (0.0, 0.0), DT) == pytest.approx((-1000.0 * 0.0055, 0.0))
    assert g.channels((0.0352, 0.01))[CH_TYPE] == PixelType.RIGID_WALL
    assert g.force((0.0299, 0.01), (0.0, 0.0), DT) == (0.0, 0.0)
    assert g.stiffness_n_per_m == pytest.approx(1000.0)
    assert g.damping_ns_per_m == pytest.approx(1.0)


def test_rough_wall_area_varies_along_the_edge_and_is_seeded():
    def grid(seed):
        area = PixelArea(
            kind="rough_wall",
            min_m=(0.0, 0.01),
            max_m=(0.05, 0.02),
            normal=(0.0, -1.0),
            stiffness_min_n_per_m=500.0,
            stiffness_max_n_per_m=1500.0,
            roughness_m=0.002,
        )
        return PixelGrid(
            PixelGridParams(
                origin_m=(0.0, 0.0), pixel_m=0.001, size=(50, 30), seed=seed, areas=(area,)
            )
        )

    row = [grid(1).force((0.0005 + 0.001 * i, 0.0155), (0.0, 0.0), DT)[1] for i in range(50)]
    assert row == [
        grid(1).force((0.0005 + 0.001 * i, 0.0155), (0.0, 0.0), DT)[1] for i in range(50)
    ]
    assert row != [
        grid(2).force((0.0005 + 0.001 * i, 0.0155), (0.0, 0.0), DT)[1] for i in range(50)
    ]
    assert len(set(row)) > 40 and all(f <= 0.0 for f in row)
    # 5.5 mm behind the face, less a recess of at most 2 mm, at 500..1500 N/m
    assert all(-1500.0 * 0.0055 <= f <= -500.0 * 0.0035 for f in row)


def test_shipped_pixel_grid_is_the_seeds_300_by_600_by_6():
    scene = load_scene("pixel-grid", dim=2)
    grid = scene.effect("environment")
    assert grid.shape == (300, 600, 6)
    # the rigid wall ahead of home, and the seed's spring reaching 3 N along y at its edge
    # (pixel centres: x 0.2555 is 5.5 mm behind the wall's face at x = 0.25)
    assert scene.force((0.2556, 0.0), (0.0, 0.0), DT) == pytest.approx((-1200.0 * 0.0055, 0.0))
    fy = scene.force((0.1502, -0.0855), (0.0, 0.0), DT)[1]
    assert fy == pytest.approx(-(50.0 * 0.0005 + 200.0 * 0.0145))
    assert abs(fy) == pytest.approx(3.0, abs=0.1)
    assert scene.force((0.2, 0.0), (0.1, 0.0), DT) == (0.0, 0.0)  # home is free space
    assert grid.channels((0.2556, 0.0))[CH_FX] < 0.0 and grid.channels((0.2556, 0.0))[CH_FY] == 0
