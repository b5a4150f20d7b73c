"""3-DOF serial planar robot (planar-robot report): appendix FK and J, damped least squares eq.
(4)-(5),
tau = J^T f against Table IV, friction eq. (2) with Table II, the 500 mA limit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from devices.base import DeviceError, NoValidSolutionError
from devices.planar3 import DlsSettings, Planar3R
from devices.registry import load_device

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def dev() -> Planar3R:
    return load_device("planar3")


def rebuilt(dev: Planar3R, dls: DlsSettings) -> Planar3R:
    return Planar3R(
        dev.encoders,
        dev.actuators,
        dev.joint_limits,
        dev.link_lengths,
        dev.workspace_radius,
        dev.friction,
        dls,
    )


def appendix_jacobian(q, l1=0.1, l2=0.1, l3=0.1) -> np.ndarray:
    """Appendix 2, typed in as printed."""
    q1, q2, q3 = q
    s1, s12, s123 = math.sin(q1), math.sin(q1 + q2), math.sin(q1 + q2 + q3)
    c1, c12, c123 = math.cos(q1), math.cos(q1 + q2), math.cos(q1 + q2 + q3)
    return np.array(
        [
            [-l1 * s1 - l2 * s12 - l3 * s123, -l2 * s12 - l3 * s123, -l3 * s123],
            [l1 * c1 + l2 * c12 + l3 * c123, l2 * c12 + l3 * c123, l3 * c123],
        ]
    )


def reachable_targets(dev: Planar3R, n: int, rng, r_max: float = 0.29):
    out = []
    while len(out) < n:
        q = dev.sample_joints(rng, 1, margin=0.0)[0]
        t = dev.tip(q)
        if dev.in_workspace(t) and math.hypot(*t) <= r_max:
            out.append(t)
    return out


# ---- parameters ------------------------------------------------------------------------------


def test_parameters_from_toml(dev):
    assert dev.n_joints == 3 and dev.task_dim == 2
    assert dev.link_lengths == (0.1, 0.1, 0.1)
    for enc, act in zip(dev.encoders, dev.actuators, strict=True):
        assert enc.counts_per_turn == 4096
        assert act.current_limit_a == 0.5  # section II.A: "limited to being below 500 mA"
        assert act.torque_constant_nm_per_a == pytest.approx(1.487)  # Fig. 13
    assert dev.counts_to_joints((2048, 2048 + 1024, 2048 - 512)) == pytest.approx(
        (0.0, math.pi / 2, -math.pi / 4)
    )


# ---- kinematics: appendix 1 and 2 -------------------------------------------------------------


def test_forward_kinematics_appendix_1(dev):
    cases = {
        (0.0, 0.0, 0.0): ((0.1, 0.0), (0.2, 0.0), (0.3, 0.0)),
        (90 * DEG, 0.0, 0.0): ((0.0, 0.1), (0.0, 0.2), (0.0, 0.3)),
        (0.0, 90 * DEG, -90 * DEG): ((0.1, 0.0), (0.1, 0.1), (0.2, 0.1)),
    }
    for q, tips in cases.items():
        np.testing.assert_allclose(dev.link_tips(q), tips, atol=1e-15)
    rng = np.random.default_rng(1)
    for q in dev.sample_joints(rng, 20, margin=0.0):
        tip = dev.tip(tuple(float(x) for x in q))
        assert all(type(x) is float for x in tip)
        assert tip == pytest.approx(dev.link_tips(q)[-1], abs=1e-15)


def test_jacobian_matches_appendix_2_and_finite_differences(dev):
    rng = np.random.default_rng(2)
    for q in [(0.0, 0.0, 0.0), *dev.sample_joints(rng, 30, margin=0.0)]:
        np.testing.assert_allclose(dev.tip_jacobian(q), appendix_jacobian(q), atol=1e-15)
        np.testing.assert_allclose(
            dev.tip_jacobian(q), dev.finite_difference_jacobian(q), atol=1e-9
        )


def test_tau_is_j_transpose_f_by_virtual_work(dev):
    rng = np.random.default_rng(3)
    for q in dev.sample_joints(rng, 20):
        q = tuple(float(x) for x in q)
        f = tuple(float(x) for x in rng.normal(size=2))
        dq = rng.normal(size=3) * 1e-6
        tau = dev.joint_torques(q, f)
        assert all(type(t) is float for t in tau)
        dtip = np.subtract(dev.tip(np.add(q, dq)), dev.tip(np.subtract(q, dq))) / 2
        assert float(np.dot(tau, dq)) == pytest.approx(float(np.dot(f, dtip)), rel=1e-6)


# ---- Table IV and the 500 mA limit ---------------------------------------------------------------

TABLE_IV_MA = {  # |f| (N) -> (motor 1, motor 2, motor 3) currents, mA, q = 0, f orthogonal
    0.0: (0, 0, 0),
    1.0: (202, 134, 67),
    2.0: (403, 269, 134),
    2.5: (504, 336, 168),
    3.0: (605, 403, 202),
}


@pytest.mark.parametrize("force_n", sorted(TABLE_IV_MA))
def test_table_iv_currents(dev, force_n):
    assert dev.force_scale(dev.condition_number((0.0, 0.0, 0.0))) == 1.0  # singular, not faded
    tau = dev.joint_torques((0.0, 0.0, 0.0), (0.0, force_n))
    currents_ma = tuple(round(1000 * abs(i)) for i in dev.currents_for_torques(tau))
    assert currents_ma == TABLE_IV_MA[force_n]


def test_500_ma_limits_the_force_to_about_2_5_n_at_the_straight_arm(dev):
    f_max = dev.max_force_along((0.0, 0.0, 0.0), (0.0, 1.0))
    assert f_max == pytest.approx(0.5 * 1.487 / 0.3)  # motor 1 binds: 2.48 N
    assert round(f_max, 1) == 2.5  # "estimated to be 2.5 N at singularity"
    over = dev.currents_for_torques(dev.joint_torques((0.0, 0.0, 0.0), (0.0, 2.5)))
    assert [abs(i) > 0.5 for i in over] == [True, False, False]  # 504 mA on motor 1 only


# ---- friction, eq. (2) and Table II --------------------------------------------------------


def test_friction_coefficients_are_table_ii(dev):
    c1 = [c / 1e-3 / (180 / math.pi) for c in dev.friction.viscous_a_per_rad_s]
    c2 = [c / 1e-3 for c in dev.friction.coulomb_a]
    assert c1 == pytest.approx([2.7385, 11.2785, 1.0031])
    assert c2 == pytest.approx([14.9386, 36.9792, 15.5751])


def test_friction_model_values_and_signs(dev):
    k_i = 1.487
    qdot = (10 * DEG, -10 * DEG, 0.0)
    tau = dev.friction_torques(qdot)
    # paper units: i [mA] = c1 * qdot [deg/s] + c2 * sign(qdot)
    assert tau[0] == pytest.approx(k_i * (2.7385 * 10 + 14.9386) * 1e-3)
    assert tau[1] == pytest.approx(-k_i * (11.2785 * 10 + 36.9792) * 1e-3)
    assert tau[2] == 0.0  # sign(0) = 0
    for v in (1e-4, 0.1, 2.0):
        plus, minus = dev.friction_torques((v,) * 3), dev.friction_torques((-v,) * 3)
        assert all(p > 0 for p in plus) and minus == pytest.approx(tuple(-p for p in plus))
    # motor 2 has "significantly higher friction" (section III.A)
    slow = dev.friction_torques((5 * DEG,) * 3)
    assert slow[1] > slow[0] and slow[1] > slow[2]


# ---- damped least squares, eq. (4)-(5) ---------------------------------------------------------


def test_dls_step_is_eq4_with_weights(dev):
    weighted = rebuilt(dev, DlsSettings(joint_weights=(1.0, 2.0, 4.0), damping_m=0.02))
    rng = np.random.default_rng(4)
    w_inv = np.diag([1.0, 0.5, 0.25])
    for q in dev.sample_joints(rng, 10):
        dx = rng.normal(size=2) * 0.003  # below d_max: not clamped
        j = appendix_jacobian(q)
        j_star = w_inv @ j.T @ np.linalg.inv(j @ w_inv @ j.T + 0.02**2 * np.eye(2))
        np.testing.assert_allclose(weighted.dls_step(q, dx), j_star @ dx, atol=1e-14)


def test_dls_step_clamps_dx_to_d_max(dev):
    q = dev.home()
    big = (0.5, -0.2)
    unit = np.array(big) / np.hypot(*big)
    np.testing.assert_allclose(
        dev.dls_step(q, big), dev.dls_step(q, unit * dev.dls.max_step_m), atol=1e-15
    )
    # and the task-space motion it asks for never exceeds d_max
    rng = np.random.default_rng(5)
    for q in dev.sample_joints(rng, 50, margin=0.0):
        dx = rng.normal(size=2)
        assert np.linalg.norm(dev.tip_jacobian(q) @ dev.dls_step(q, dx)) <= dev.dls.max_step_m


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0), (1e-4, -1e-4, 0.0), (0.3, 0.0, 1e-5)])
def test_dls_stays_bounded_at_and_near_singularities(dev, q):
    bound = dev.dls.max_step_m / (2 * dev.dls.damping_m * math.sqrt(min(dev.dls.joint_weights)))
    worst = 0.0
    for angle in np.linspace(0, 2 * math.pi, 73):
        dx = (10 * math.cos(angle), 10 * math.sin(angle))
        worst = max(worst, float(np.linalg.norm(dev.dls_step(q, dx))))
    assert worst <= bound
    # the undamped pseudo-inverse would not be: it blows up as the arm straightens
    if q != (0.0, 0.0, 0.0):
        j = appendix_jacobian(q)
        along_arm = np.array([-1.0, 0.0]) * dev.dls.max_step_m
        pinv_step = j.T @ np.linalg.solve(j @ j.T, along_arm)
        assert np.linalg.norm(pinv_step) > 10 * bound


def test_ik_converges_to_reachable_targets(dev):
    rng = np.random.default_rng(6)
    for target in reachable_targets(dev, 150, rng):
        q = dev.inverse(target)
        assert dev.within_joint_limits(q)
        assert math.dist(dev.tip(q), target) <= dev.dls.tolerance_m


def test_ik_tracks_a_linear_path_from_the_current_configuration(dev):
    # the paper's use: via points on a line, each solved from the previous configuration
    q = dev.home()
    start, end = np.array(dev.tip(q)), np.array((0.05, 0.25))
    previous = q
    for s in np.linspace(0.0, 1.0, 41):
        q = dev.inverse(tuple(start + s * (end - start)), seed=previous)
        assert max(abs(a - b) for a, b in zip(q, previous, strict=True)) < 0.2  # continuous
        previous = q
    assert math.dist(dev.tip(q), end) <= dev.dls.tolerance_m


def test_ik_at_the_reach_boundary_stays_bounded_and_reports(dev):
    with pytest.raises(NoValidSolutionError, match="did not reach") as info:
        dev.inverse((0.3, 0.0))  # reachable only with the arm exactly straight
    assert "best residual" in str(info.value)
    q = dev.inverse((0.2999, 0.0))  # just inside: converges, nearly straight
    assert all(abs(x) < 5 * DEG for x in q)


def test_ik_refuses_targets_outside_the_half_disc(dev):
    for target in [(-0.01, 0.1), (0.25, 0.2), (0.0, 0.31), (float("nan"), 0.1)]:
        with pytest.raises(NoValidSolutionError, match="half-disc"):
            dev.inverse(target)
    with pytest.raises(DeviceError, match="2 coordinates"):
        dev.inverse((0.1, 0.1, 0.0))


def test_bad_dls_settings_are_refused():
    with pytest.raises(DeviceError, match="weights"):
        DlsSettings(joint_weights=(1.0, 0.0, 1.0))
    with pytest.raises(DeviceError, match="positive"):
        DlsSettings(damping_m=0.0)
