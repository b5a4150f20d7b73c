"""Pantograph Mk-II device model against the Pantograph Mk-II paper, section III (eqs (1)-(25),
Figs. 5, 6, 8)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from devices.base import NoValidSolutionError
from devices.pantograph import (
    EdgeMeasurements,
    FiveBarLinks,
    Pantograph,
    WorkspaceRectangle,
    calibrate_offsets,
    condition_2x2,
    norm2_2x2,
    rough_offsets,
)
from devices.registry import load_device

#: the paper's P_iso ~ (-12.5, 101.2) mm (section III-D, Fig. 5)
PAPER_ISO_TIP_M = (-12.5e-3, 101.2e-3)
GURLEY_CPR = 65536


@pytest.fixture(scope="module")
def panto() -> Pantograph:
    device = load_device("pantograph")
    assert isinstance(device, Pantograph)
    return device


def workspace_grid(ws: WorkspaceRectangle, n: int = 15):
    for x in np.linspace(ws.x_left_m, ws.x_right_m, n):
        for y in np.linspace(ws.y_bottom_m, ws.y_top_m, n):
            yield float(x), float(y)


def test_shipped_parameters_are_the_papers_in_si(panto: Pantograph) -> None:
    assert panto.links.as_tuple() == pytest.approx((0.063, 0.075, 0.075, 0.063, 0.025))
    assert panto.n_joints == 2 and panto.task_dim == 2
    assert [e.counts_per_turn for e in panto.encoders] == [GURLEY_CPR, GURLEY_CPR]
    # every point of the rectangle is inside the joint limits
    for x, y in workspace_grid(panto.workspace):
        assert panto.within_joint_limits(panto.inverse((x, y)))


def test_forward_inverse_round_trip_over_the_workspace(panto: Pantograph) -> None:
    worst_tip = worst_joint = 0.0
    for x, y in workspace_grid(panto.workspace, 25):
        q = panto.inverse((x, y))
        tip = panto.tip(q)
        worst_tip = max(worst_tip, math.hypot(tip[0] - x, tip[1] - y))
        q_back = panto.inverse(tip)
        worst_joint = max(worst_joint, abs(q_back[0] - q[0]), abs(q_back[1] - q[1]))
    assert worst_tip < 1e-12
    assert worst_joint < 1e-10
    for q in panto.sample_joints(np.random.default_rng(1), 200, margin=0.0):
        assert panto.workspace.contains(*panto.tip(q))


def test_forward_takes_the_largest_y_branch(panto: Pantograph) -> None:
    links = panto.links
    for x, y in workspace_grid(panto.workspace):
        t1, t5 = panto.inverse((x, y))
        solution = panto.forward((t1, t5))
        (x3, y3), (_, yo) = solution.candidates
        assert solution.tip == (x3, y3)
        assert y3 > yo  # the paper's sign choice in eqs (6)-(7) ...
        # ... because x4 < x2 everywhere in the workspace
        assert links.a4 * math.cos(t5) - links.a5 < links.a1 * math.cos(t1)


def test_hot_path_returns_plain_floats(panto: Pantograph) -> None:
    for q in (panto.home(), panto.sample_joints(np.random.default_rng(0), 1)[0]):
        assert all(type(v) is float for v in panto.tip(q))
        assert all(type(v) is float for v in panto.joint_torques(q, np.array([1.0, -2.0])))


def test_analytic_jacobian_matches_finite_differences(panto: Pantograph) -> None:
    worst = 0.0
    for x, y in workspace_grid(panto.workspace):
        q = panto.inverse((x, y))
        diff = panto.tip_jacobian(q) - panto.finite_difference_jacobian(q)
        worst = max(worst, float(np.abs(diff).max()))
        assert np.array_equal(np.array(panto.jacobian_floats(q)), panto.jacobian(q))
    # entries are ~0.05 m/rad; central differences with a 1e-6 rad step agree to ~1e-10
    assert worst < 1e-8


def test_the_printed_sign_of_eq14_would_be_wrong(panto: Pantograph) -> None:
    """The paper prints d(x2)/d(theta1) = +a1 sin(theta1); the correct -a1 sin(theta1) is what
    makes the analytic Jacobian agree with finite differences (previous test). Cross-check:
    the derivative of P2 by finite differences."""
    a1 = panto.links.a1
    t1, h = 0.7, 1e-6
    dx2 = (a1 * math.cos(t1 + h) - a1 * math.cos(t1 - h)) / (2 * h)
    assert dx2 == pytest.approx(-a1 * math.sin(t1), rel=1e-8)


def test_joint_torques_are_jacobian_transpose_and_do_the_same_work(panto: Pantograph) -> None:
    rng = np.random.default_rng(2)
    for q in panto.sample_joints(rng, 50):
        force = rng.normal(size=2)
        tau = np.array(panto.joint_torques(q, force))
        np.testing.assert_allclose(tau, panto.tip_jacobian(q).T @ force, rtol=1e-12, atol=1e-15)
        dq = rng.normal(size=2) * 1e-7
        dx = np.array(panto.tip(q + dq)) - np.array(panto.tip(q))
        assert tau @ dq == pytest.approx(force @ dx, rel=1e-5)  # virtual work


def test_plain_float_condition_and_norm_match_numpy(panto: Pantograph) -> None:
    for q in panto.sample_joints(np.random.default_rng(3), 50):
        j = panto.links.jacobian(*q)
        assert condition_2x2(j) == pytest.approx(np.linalg.cond(np.array(j)), rel=1e-9)
        assert norm2_2x2(j) == pytest.approx(np.linalg.norm(np.array(j), 2), rel=1e-12)
    assert condition_2x2(((1.0, 2.0), (2.0, 4.0))) == math.inf


def test_out_of_reach_is_refused(panto: Pantograph) -> None:
    with pytest.raises(NoValidSolutionError):
        panto.inverse((0.0, 0.2))  # beyond a1 + a2 = 138 mm
    with pytest.raises(NoValidSolutionError):
        panto.tip((0.0, math.pi))  # elbows 151 mm apart > a2 + a3


def test_equation_23_is_isotropic_at_the_papers_point(panto: Pantograph) -> None:
    t1, t5 = panto.isotropic_joints()
    assert t1 == pytest.approx(math.acos(-25 / 126 + 25 * math.sqrt(2) / 42), abs=1e-15)
    assert t5 == pytest.approx(math.pi - t1)
    assert panto.condition_number((t1, t5)) == pytest.approx(1.0, abs=1e-9)
    tip = panto.tip((t1, t5))
    # the paper rounds to (-12.5, 101.2) mm; eq (23) gives (-12.500, 101.262) mm
    distance_mm = 1e3 * math.dist(tip, PAPER_ISO_TIP_M)
    assert distance_mm < 0.1, distance_mm
    # "the two distal links intersect orthogonally at the tip and the end effector is
    # equidistant from the actuated joints"
    a = panto.links
    p2 = np.array([a.a1 * math.cos(t1), a.a1 * math.sin(t1)])
    p4 = np.array([a.a4 * math.cos(t5) - a.a5, a.a4 * math.sin(t5)])
    p3 = np.array(tip)
    assert (p3 - p2) @ (p3 - p4) == pytest.approx(0.0, abs=1e-15)
    assert np.linalg.norm(p3) == pytest.approx(np.linalg.norm(p3 - [-a.a5, 0.0]), rel=1e-12)


def test_numerical_search_finds_the_same_isotropic_point(panto: Pantograph) -> None:
    found = panto.find_isotropic_point()
    assert found.condition == pytest.approx(1.0, abs=1e-6)
    eq23_tip = panto.tip(panto.isotropic_joints())
    assert 1e3 * math.dist(found.tip_m, eq23_tip) < 1e-3  # within a micrometre
    assert 1e3 * math.dist(found.tip_m, PAPER_ISO_TIP_M) < 0.1
    # a wrong linkage would move it: with a5 doubled the isotropic point is elsewhere
    other = Pantograph(
        FiveBarLinks(0.063, 0.075, 0.075, 0.063, 0.050),
        panto.workspace,
        panto.encoders,
        panto.actuators,
        panto.joint_limits,
    )
    assert 1e3 * math.dist(other.find_isotropic_point().tip_m, PAPER_ISO_TIP_M) > 5.0


def test_resolution_at_the_isotropic_point(panto: Pantograph) -> None:
    q_iso = panto.isotropic_joints()
    j = panto.tip_jacobian(q_iso)
    expected = np.linalg.norm(j, 2) * math.sqrt(2) * 2 * math.pi / 2**16  # Fig. 6 caption
    assert panto.resolution(q_iso) == pytest.approx(expected, rel=1e-12)
    assert panto.resolution(q_iso) == pytest.approx(8.51e-6, abs=0.01e-6)
    # Fig. 8: a 50 um move along y near P_iso shows "5 or 6 ticks" on the encoders
    ticks = np.abs(np.linalg.solve(j, [0.0, 50e-6])) / (2 * math.pi / GURLEY_CPR)
    assert np.all((ticks > 5.0) & (ticks < 6.0)), ticks


def test_resolution_map_over_the_workspace(panto: Pantograph) -> None:
    rmap = panto.resolution_map(nx=21, ny=13)
    assert rmap.resolution_m.shape == (13, 21)
    assert rmap.x_m[0] == panto.workspace.x_left_m and rmap.y_m[-1] == panto.workspace.y_top_m
    assert np.all(np.isfinite(rmap.resolution_m))
    # "can resolve displacements of the order of 10 um": 8.5 to 12.1 um over the rectangle
    assert 8.0e-6 < rmap.resolution_m.min() and rmap.resolution_m.max() < 13e-6
    i, j = 6, 10  # grid point (x, y) = (-12.5, 80) mm
    q = panto.inverse((rmap.x_m[j], rmap.y_m[i]))
    assert rmap.resolution_m[i, j] == pytest.approx(panto.resolution(q))
    # beyond the reach the map is NaN
    far = panto.resolution_map(3, 3, WorkspaceRectangle(-0.01, 0.01, 0.15, 0.16))
    assert np.all(np.isnan(far.resolution_m))


# ---- calibration, eq (25) -------------------------------------------------------------------

NOISE_COUNTS = 3
RAD_PER_COUNT = 2 * math.pi / GURLEY_CPR


def reading(panto: Pantograph, tip, rng, offsets, lag=(0.0, 0.0)) -> tuple[int, int]:
    """The counts uncalibrated encoders (zero at power-up) show with the tip at ``tip``:
    theta_true = counts * rad/count + theta0, plus up to NOISE_COUNTS of noise and a ``lag``
    (counts, signed) that imitates the backlash the paper blames for its 6-7 counts."""
    out = []
    for t, off, lag_i in zip(panto.inverse(tip), offsets, lag, strict=True):
        noise = int(rng.integers(-NOISE_COUNTS, NOISE_COUNTS + 1))
        out.append(round(t / RAD_PER_COUNT - lag_i) - off + noise)
    return tuple(out)


def synthetic_edges(
    panto: Pantograph, rng, offsets, backlash_counts: float = 0.0, per_edge: int = 40
) -> EdgeMeasurements:
    """Readings while sliding the tip anticlockwise round the rectangle: bottom edge to the
    right, right edge up, top edge to the left, left edge down. The backlash lag opposes each
    joint's direction of motion."""
    ws = panto.workspace
    along_x = np.linspace(ws.x_left_m, ws.x_right_m, per_edge + 2)[1:-1]
    along_y = np.linspace(ws.y_bottom_m, ws.y_top_m, per_edge + 2)[1:-1]

    def read(points):
        joints = np.array([panto.inverse(p) for p in points])
        direction = np.sign(np.gradient(joints, axis=0))
        return tuple(
            tuple(c * RAD_PER_COUNT for c in reading(panto, p, rng, offsets, backlash_counts * s))
            for p, s in zip(points, direction, strict=True)
        )

    return EdgeMeasurements(
        bottom=read([(x, ws.y_bottom_m) for x in along_x]),
        right=read([(ws.x_right_m, y) for y in along_y]),
        top=read([(x, ws.y_top_m) for x in along_x[::-1]]),
        left=read([(ws.x_left_m, y) for y in along_y[::-1]]),
    )


@pytest.mark.parametrize(
    ("true_offsets", "backlash_counts"),
    [((18_000, -9_500), 0.0), ((-31_000, 4_321), 0.0), ((18_000, -9_500), 4.0)],
)
def test_calibration_recovers_the_encoder_offsets_within_7_counts(
    panto: Pantograph, true_offsets: tuple[int, int], backlash_counts: float
) -> None:
    """theta_true = theta_measured + theta0, theta0 = true_offsets counts."""
    rng = np.random.default_rng(25)
    ws = panto.workspace
    # first manoeuvre: the user holds the tip roughly (within a millimetre) in the corner
    corner = (ws.x_left_m + 0.6e-3, ws.y_bottom_m + 0.8e-3)
    corner_reading = [c * RAD_PER_COUNT for c in reading(panto, corner, rng, true_offsets)]
    start = rough_offsets(panto.links, ws, corner_reading)
    start_error = np.array(start) / RAD_PER_COUNT - true_offsets
    assert np.abs(start_error).max() > 20  # the rough start is not already the answer

    result = calibrate_offsets(
        panto.links, ws, synthetic_edges(panto, rng, true_offsets, backlash_counts), start
    )
    error_counts = np.array(result.offsets_rad) / RAD_PER_COUNT - true_offsets
    assert result.converged and result.n_points == 160
    print(f"offset error {error_counts} counts, start error {start_error} counts")
    assert np.abs(error_counts).max() <= 7, error_counts  # the paper's 6-7 counts
    assert result.rms_residual_m < 50e-6

    # the calibrated model turns raw counts into the true tip
    calibrated = panto.with_offsets(result.offsets_rad)
    for tip in [(-0.03, 0.07), (0.01, 0.1), ws.centre]:
        raw = reading(panto, tip, np.random.default_rng(0), true_offsets)
        seen = calibrated.tip(calibrated.counts_to_joints(raw))
        assert math.dist(seen, tip) < 0.1e-3
