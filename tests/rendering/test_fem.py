"""The planar-environment paper's deformable block: condensed linear FEM with precomputed
responses."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from host.rendering.fem import (
    SAMPLES_PER_CELL,
    FemBlock,
    FemBlockParams,
    assemble_stiffness,
    block_mesh,
    cst_stiffness,
    probe_weights,
)
from host.rendering.scene import load_scene

DT = 1e-3
STILL = (0.0, 0.0)
PARAMS = FemBlockParams(
    origin_m=(0.0, 0.0),
    width_m=0.08,
    height_m=0.03,
    thickness_m=0.02,
    youngs_modulus_pa=30e3,
    poisson_ratio=0.4,
    cells_x=8,
    cells_y=4,
)


def press(block: FemBlock, x: float, depth: float, face: str = "top") -> tuple[float, float]:
    """Reset, come in through ``face`` and press ``depth`` (m) in at coordinate ``x`` along it."""
    block.reset()
    p = block.params
    top = p.origin_m[1] + p.height_m
    if face == "top":
        block.force((x, top + 0.01), STILL, DT)
        return block.force((x, top - depth), STILL, DT)
    left = p.origin_m[0]
    block.force((left - 0.01, x), STILL, DT)
    return block.force((left + depth, x), STILL, DT)


@pytest.fixture(scope="module")
def block() -> FemBlock:
    return FemBlock(PARAMS)


def test_triangle_stiffness_is_symmetric_with_three_rigid_body_modes():
    ke = cst_stiffness(np.array([[0.0, 0.0], [0.01, 0.0], [0.0, 0.01]]), 1e5, 0.3, 0.01)
    assert np.allclose(ke, ke.T)
    eig = np.linalg.eigvalsh(ke)
    assert np.sum(np.abs(eig) < 1e-9 * eig.max()) == 3 and eig.min() > -1e-9 * eig.max()


def test_force_grows_linearly_with_indentation_and_pushes_out(block):
    f1 = press(block, 0.04, 0.001)
    f2 = press(block, 0.04, 0.002)
    f4 = press(block, 0.04, 0.004)
    assert f1[0] == 0.0 and f1[1] > 0.0
    assert f2[1] == pytest.approx(2 * f1[1]) and f4[1] == pytest.approx(4 * f1[1])
    assert 100.0 < f1[1] / 0.001 < 2000.0  # a soft block: N/m


def test_block_is_symmetric_about_its_middle(block):
    for dx in (0.0, 0.003, 0.0137, 0.03):
        assert press(block, 0.04 - dx, 0.002)[1] == pytest.approx(press(block, 0.04 + dx, 0.002)[1])
    left = press(block, 0.017, 0.002, face="left")
    block.reset()
    block.force((0.09, 0.017), STILL, DT)
    right = block.force((0.08 - 0.002, 0.017), STILL, DT)
    assert right[0] == pytest.approx(-left[0]) and left[0] < 0.0  # pushed back out


def test_condensed_response_matches_a_direct_uncondensed_solve(block):
    """Solve the full mesh (interior nodes kept) for the same probe load: same stiffness."""
    p = PARAMS
    mesh = block_mesh(p.origin_m, p.width_m, p.height_m, p.cells_x, p.cells_y)
    k = assemble_stiffness(mesh, p.youngs_modulus_pa, p.poisson_ratio, p.thickness_m)
    free = np.array(
        [d for n in range(len(mesh.nodes)) if not mesh.fixed[n] for d in (2 * n, 2 * n + 1)]
    )
    top = mesh.faces[0]
    step = PARAMS.width_m / PARAMS.cells_x / SAMPLES_PER_CELL
    for x, on_sample in ((0.04, True), (0.025, True), (10 * step, True), (11.5 * step, False)):
        w = probe_weights(top.along, x, p.probe_radius("top"))
        load = np.zeros(k.shape[0])
        load[list(top.dofs)] = -w  # 1 N down, spread like the probe
        u = np.zeros(k.shape[0])
        u[free] = np.linalg.solve(k[np.ix_(free, free)], load[free])
        expected = -1.0 / float(w @ u[list(top.dofs)])  # N/m
        # the condensed compliance, exactly
        assert 1.0 / block.condensed.compliance_at(0, x) == pytest.approx(expected, rel=1e-9)
        # the per-cycle table: exact on its samples, interpolated between them
        rendered = press(block, x, 0.001)[1] / 0.001
        assert rendered == pytest.approx(expected, rel=1e-9 if on_sample else 5e-3)


def test_deformed_outline_meets_the_tool(block):
    press(block, 0.04, 0.002)
    pos, u = block.boundary_displacements()
    top = np.isclose(pos[:, 1], 0.03)
    w = probe_weights(pos[top, 0], 0.04, PARAMS.probe_radius("top"))
    assert float(w @ u[top, 1]) == pytest.approx(-0.002)
    block.reset()
    assert not block.boundary_displacements()[1].any()


def test_contact_ends_when_the_tool_leaves_and_the_base_is_not_a_face(block):
    press(block, 0.04, 0.002)
    assert block.contact_face == "top"
    assert block.force((0.04, 0.0301), STILL, DT) == (0.0, 0.0) and block.contact_face is None
    block.reset()
    block.force((0.04, -0.01), STILL, DT)  # from below, through the clamped base
    assert block.force((0.04, 0.005), STILL, DT) == (0.0, 0.0)


def test_damping_in_contact_never_pulls(block):
    p = dataclasses.replace(PARAMS, damping_ns_per_m=5.0)
    b = FemBlock(p)
    b.force((0.04, 0.04), STILL, DT)
    still = b.force((0.04, 0.029), STILL, DT)[1]
    assert b.force((0.04, 0.029), (0.0, -0.1), DT)[1] == pytest.approx(still + 0.5)
    assert b.force((0.04, 0.029), (0.0, 10.0), DT) == (0.0, 0.0)


def test_shipped_planar_block_scene():
    scene = load_scene("planar-block", dim=2)
    assert scene.force((-0.05, 0.21), STILL, DT) == (0.0, 0.0)  # home, 10 mm above the top
    f = scene.force((-0.05, 0.199), STILL, DT)
    assert f[0] == pytest.approx(0.0, abs=1e-12) and 0.2 < f[1] < 1.0  # ~430 N/m x 1 mm


def test_a_tool_inside_on_the_first_cycle_feels_nothing_until_it_comes_out(block):
    block.reset()
    assert block.force((0.04, 0.025), STILL, DT) == (0.0, 0.0)
    assert block.force((0.04, 0.02), STILL, DT) == (0.0, 0.0)
    block.force((0.04, 0.035), STILL, DT)  # out through the top
    assert block.force((0.04, 0.025), STILL, DT)[1] > 0.0
