"""Twin planar pantograph (planar-environment paper): J_c, redundancy resolved by the least
internal force along
the connecting bar, and the Nicosia observer of eq (3) on simulated plants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import null_space

from devices.base import NoValidSolutionError
from devices.pantograph import FiveBarLinks
from devices.registry import load_device
from devices.twin_pantograph import (
    FiveBarDynamics,
    NicosiaObserver,
    ObserverGains,
    TwinObserver,
    TwinPantograph,
    symmetric_3x3_eigenvalues,
)

ENCODER_RESOLUTION_RAD = math.radians(0.09)  # "a resolution of 0.09 degrees"


@pytest.fixture(scope="module")
def configurations(twin: TwinPantograph) -> np.ndarray:
    return twin.sample_joints(np.random.default_rng(7), 60, margin=0.0)


# ---- parameters and kinematics --------------------------------------------------------------


def test_shipped_parameters(twin: TwinPantograph) -> None:
    assert twin.n_joints == 4 and twin.task_dim == 3
    assert twin.bar_length_m == pytest.approx(0.05)
    for enc in twin.encoders:
        assert abs(enc.units_per_count) == pytest.approx(ENCODER_RESOLUTION_RAD)
    assert twin.within_joint_limits(twin.home())


def test_every_bar_angle_is_reachable_in_the_handle_workspace(twin: TwinPantograph) -> None:
    ws = twin.handle_workspace
    for x in np.linspace(ws.x_left_m, ws.x_right_m, 5):
        for y in np.linspace(ws.y_bottom_m, ws.y_top_m, 5):
            for alpha in np.linspace(-math.pi, math.pi, 24, endpoint=False):
                q = twin.inverse((x, y, alpha))
                assert twin.within_joint_limits(q)
                assert max(twin.pantograph_conditions(q)) < 2.5


def test_forward_inverse_round_trip(twin: TwinPantograph, configurations: np.ndarray) -> None:
    for q in configurations:
        x, y, alpha = twin.tip(q)
        (xa, ya), (xb, yb) = twin.bar_ends(q)
        assert math.hypot(xb - xa, yb - ya) == pytest.approx(twin.bar_length_m, rel=1e-12)
        np.testing.assert_allclose(twin.inverse((x, y, alpha)), q, atol=1e-10)
    for q in (twin.home(), configurations[0]):
        assert all(type(v) is float for v in twin.tip(q))
        assert all(type(v) is float for v in twin.joint_torques(q, np.array([1.0, 2.0, 0.1])))
    with pytest.raises(NoValidSolutionError):
        twin.inverse((0.0, 0.6, 0.0))


def test_tip_jacobian_matches_finite_differences(
    twin: TwinPantograph, configurations: np.ndarray
) -> None:
    worst = 0.0
    for q in configurations:
        diff = twin.tip_jacobian(q) - twin.finite_difference_jacobian(q)
        worst = max(worst, float(np.abs(diff).max()))
    assert worst < 1e-7  # entries up to ~3 rad/rad


def test_jc_is_dq_dx_and_inverts_the_tip_jacobian(
    twin: TwinPantograph, configurations: np.ndarray
) -> None:
    h = 1e-6
    for q in configurations[:20]:
        x = np.array(twin.tip(q))
        jc = twin.jacobian(q)
        assert jc.shape == (4, 3)
        fd = np.column_stack(
            [
                (np.array(twin.inverse(x + h * e)) - np.array(twin.inverse(x - h * e))) / (2 * h)
                for e in np.eye(3)
            ]
        )
        np.testing.assert_allclose(jc, fd, atol=1e-7)
        np.testing.assert_allclose(twin.jacobian_floats(q), jc, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(twin.tip_jacobian(q) @ jc, np.eye(3), atol=1e-12)


def test_condition_number_plain_float_matches_numpy(
    twin: TwinPantograph, configurations: np.ndarray
) -> None:
    scale = np.diag([1.0, 1.0, 2.0 / twin.bar_length_m])
    for q in configurations:
        expected = np.linalg.cond(twin.jacobian(q) @ scale)
        assert twin.condition_number(q) == pytest.approx(expected, rel=1e-9)
    rng = np.random.default_rng(3)
    for _ in range(50):
        a = rng.normal(size=(3, 3))
        s = a @ a.T
        np.testing.assert_allclose(
            symmetric_3x3_eigenvalues(s.tolist()), np.linalg.eigvalsh(s), atol=1e-12
        )


# ---- statics: wrench and the internal force along the bar -----------------------------------


def test_internal_force_torques_span_the_null_space_of_jc_transpose(
    twin: TwinPantograph, configurations: np.ndarray
) -> None:
    for q in configurations[:20]:
        jct = twin.jacobian(q).T
        n = np.array(twin.internal_force_torques(q))
        np.testing.assert_allclose(jct @ n, 0.0, atol=1e-12)
        basis = null_space(jct)
        assert basis.shape == (4, 1)
        assert abs(basis[:, 0] @ n) == pytest.approx(np.linalg.norm(n), rel=1e-9)
        assert twin.bar_internal_force(q, n) == pytest.approx(1.0)  # 1 N of bar tension


def test_torques_reproduce_the_wrench(twin: TwinPantograph, configurations: np.ndarray) -> None:
    rng = np.random.default_rng(11)
    for q in configurations:
        wrench = np.array([*rng.normal(size=2) * 3.0, rng.normal() * 0.1])  # N, N, N*m
        tau = np.array(twin.joint_torques(q, wrench))
        np.testing.assert_allclose(twin.jacobian(q).T @ tau, wrench, atol=1e-12)
        np.testing.assert_allclose(twin.wrench(q, tau), wrench, atol=1e-12)
        # virtual work: tau . dq = F . dX for a small consistent motion
        dx = rng.normal(size=3) * 1e-6
        x = np.array(twin.tip(q))
        dq = (np.array(twin.inverse(x + dx)) - np.array(twin.inverse(x - dx))) / 2
        assert tau @ dq == pytest.approx(wrench @ dx, rel=1e-6)


def test_internal_force_is_zero_and_least(twin: TwinPantograph, configurations: np.ndarray) -> None:
    rng = np.random.default_rng(12)
    for q in configurations:
        wrench = np.array([*rng.normal(size=2) * 3.0, rng.normal() * 0.1])
        tau = np.array(twin.joint_torques(q, wrench))
        assert twin.bar_internal_force(q, tau) == pytest.approx(0.0, abs=1e-12)
        # the general null-space computation lands on the same torques
        np.testing.assert_allclose(
            twin.minimum_internal_force_torques(q, wrench), tau, rtol=1e-9, atol=1e-12
        )
        # the transpose of the tip map d(x, y, alpha)/dq gives them too (mid-point and bar angle
        # weigh both ends alike)
        np.testing.assert_allclose(twin.tip_jacobian(q).T @ wrench, tau, rtol=1e-9, atol=1e-12)
        # two other solutions of the same wrench: minimum-norm torques, and ours plus a stretch
        n = np.array(twin.internal_force_torques(q))
        for other in (
            np.linalg.pinv(twin.jacobian(q).T) @ wrench,
            tau + 2.5 * n,
        ):
            np.testing.assert_allclose(twin.jacobian(q).T @ other, wrench, atol=1e-12)
            internal = twin.bar_internal_force(q, other)
            assert abs(internal) > 1e-6  # these do squeeze or stretch the bar
            # and moving along the null space by the internal force brings it back to ours
            np.testing.assert_allclose(other - internal * n, tau, rtol=1e-9, atol=1e-12)


def test_pure_moment_is_a_couple_across_the_bar(twin: TwinPantograph) -> None:
    q = twin.inverse((-0.05, 0.21, 0.3))
    tau = twin.joint_torques(q, (0.0, 0.0, 0.1))
    (fax, fay), (fbx, fby) = twin.bar_end_forces(q, tau)
    assert (fax + fbx, fay + fby) == pytest.approx((0.0, 0.0), abs=1e-12)
    # each end pushes perpendicular to the bar with M / L = 2 N
    assert math.hypot(fbx, fby) == pytest.approx(0.1 / twin.bar_length_m)
    assert fbx * math.cos(0.3) + fby * math.sin(0.3) == pytest.approx(0.0, abs=1e-12)


# ---- observer on one pantograph ---------------------------------------------------------------


def simulate_pantograph(links, dyn, controller, hand_force, q0, seconds, dt=1e-3, substeps=2):
    """RK4 of D(q) qdd + C(q, qd) qd = tau + J^T F_hand with tau held over each dt; yields
    (t, q, qd, tau) at the control rate."""
    q = np.array(q0, dtype=float)
    qd = np.zeros(2)

    def accel(qv, qdv, tau):
        j = np.array(links.jacobian(*qv))
        d = np.array(dyn.mass_matrix(links, qv))
        c = np.array(dyn.velocity_torques(links, qv, qdv))
        return np.linalg.solve(d, tau + j.T @ hand_force - c)

    h = dt / substeps
    for k in range(round(seconds / dt)):
        t = k * dt
        tau = controller(t, q, qd)
        yield t, q.copy(), qd.copy(), tau
        for _ in range(substeps):
            k1q, k1v = qd, accel(q, qd, tau)
            k2q, k2v = qd + 0.5 * h * k1v, accel(q + 0.5 * h * k1q, qd + 0.5 * h * k1v, tau)
            k3q, k3v = qd + 0.5 * h * k2v, accel(q + 0.5 * h * k2q, qd + 0.5 * h * k2v, tau)
            k4q, k4v = qd + h * k3v, accel(q + h * k3q, qd + h * k3v, tau)
            q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            qd = qd + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)


def test_dynamics_model_is_consistent() -> None:
    """D symmetric positive definite and Ddot - 2C skew (the property eq (3)'s proof uses)."""
    links = FiveBarLinks(0.15, 0.2, 0.2, 0.15, 0.1)
    dyn = FiveBarDynamics(7.6e-4, 0.05, 0.2)
    q, qd, h = np.array(links.inverse(-0.05, 0.22)), np.array([0.7, -1.3]), 1e-6
    d = np.array(dyn.mass_matrix(links, q))
    assert d[0, 1] == d[1, 0] and np.all(np.linalg.eigvalsh(d) > 0)
    ddot = (
        np.array(dyn.mass_matrix(links, q + h * qd)) - np.array(dyn.mass_matrix(links, q - h * qd))
    ) / (2 * h)
    c_qd = np.array(dyn.velocity_torques(links, q, qd))  # C(q, qd) qd
    # Euler-Lagrange: C qd = Ddot qd - 1/2 grad_q (qd^T D qd)
    grad = [
        (
            qd @ np.array(dyn.mass_matrix(links, q + h * e)) @ qd
            - qd @ np.array(dyn.mass_matrix(links, q - h * e)) @ qd
        )
        / (2 * h)
        for e in np.eye(2)
    ]
    np.testing.assert_allclose(c_qd, ddot @ qd - 0.5 * np.array(grad), rtol=1e-5, atol=1e-9)
    # skew Ddot - 2C means qd^T Ddot qd = 2 qd^T C qd (the power balance of eq (1))
    assert qd @ ddot @ qd == pytest.approx(2 * qd @ c_qd, rel=1e-6)


def observer_for(links, dyn, q0, bandwidth_hz=10.0):
    gains = ObserverGains.for_bandwidth(dyn.mass_matrix(links, q0), bandwidth_hz)
    return NicosiaObserver(links, dyn, gains, q0)


def test_observer_converges_to_a_constant_hand_force(twin: TwinPantograph) -> None:
    links, dyn = twin.pantograph_a.links, twin.dynamics
    q_hold = np.array(links.inverse(-0.06, 0.2))
    hand = np.array([1.5, -0.8])  # N

    def hold(t, q, qd):  # a stiff PD servo; the hand pushes the tip off the set point
        return 2.0 * (q_hold - q) - 0.1 * qd

    obs = observer_for(links, dyn, q_hold)
    estimates = []
    for _t, q, _qd, tau in simulate_pantograph(links, dyn, hold, hand, q_hold, 1.0):
        est = obs.step(q, tau, 1e-3)
        j = np.array(links.jacobian(*q))
        estimates.append(np.linalg.solve(j.T, est.hand_torque))  # tau_env = J^T F
    first, last = estimates[5], estimates[-1]
    assert np.linalg.norm(first - hand) > 0.5  # it starts far off ...
    np.testing.assert_allclose(last, hand, atol=1e-3)  # ... and converges within 1 mN


def test_observer_tracks_velocity_and_force_on_a_trajectory(twin: TwinPantograph) -> None:
    """A 30 mm circle at 1.5 Hz: fast enough that the Coriolis and centrifugal torques are
    about 11 % of the hand force, so an observer without C_p would miss by that much."""
    links, dyn = twin.pantograph_a.links, twin.dynamics
    centre, radius, freq = np.array([-0.05, 0.21]), 0.03, 1.5
    hand = np.array([-0.6, 1.0])

    def desired(t):
        w = 2 * math.pi * freq
        p = centre + radius * np.array([math.cos(w * t), math.sin(w * t)])
        v = radius * w * np.array([-math.sin(w * t), math.cos(w * t)])
        q = np.array(links.inverse(*p))
        return q, np.linalg.solve(np.array(links.jacobian(*q)), v)

    def track(t, q, qd):
        qdes, qddes = desired(t)
        return 3.0 * (qdes - q) + 0.15 * (qddes - qd)

    q0, _ = desired(0.0)
    obs = observer_for(links, dyn, q0, bandwidth_hz=25.0)
    vel_err, speeds, force_err = [], [], []
    for t, q, qd, tau in simulate_pantograph(links, dyn, track, hand, q0, 2.0):
        est = obs.step(q, tau, 1e-3)
        if t >= 1.0:  # after the transient
            vel_err.append(np.abs(np.array(est.joint_velocity) - qd).max())
            speeds.append(np.abs(qd).max())
            j = np.array(links.jacobian(*q))
            force_err.append(np.linalg.norm(np.linalg.solve(j.T, est.hand_torque) - hand))
    peak_speed = max(speeds)
    assert peak_speed > 2.0  # rad/s: the device really moves
    assert max(vel_err) < 0.01 * peak_speed
    # the force estimate lags the joint torque J^T F_h as J turns: under 2 % here
    assert max(force_err) < 0.04 * np.linalg.norm(hand)


# ---- the twin: observers combined into the hand wrench ----------------------------------------


def quantised(twin: TwinPantograph, q) -> tuple[float, ...]:
    return twin.counts_to_joints(twin.joints_to_counts(q))


def test_twin_observer_rejects_the_internal_force(twin: TwinPantograph) -> None:
    """Held still against a hand wrench by torques that also stretch the bar by 8 N: each
    pantograph's observer sees the bar force, their combination does not."""
    q_meas = quantised(twin, twin.inverse((-0.04, 0.2, 0.6)))
    hand = np.array([2.0, -1.0, 0.06])
    stretch = 8.0 * np.array(twin.internal_force_torques(q_meas))
    tau = -np.array(twin.joint_torques(q_meas, hand)) + stretch
    obs = TwinObserver(twin, q_meas)
    for _ in range(1500):
        est = obs.step(q_meas, tau, 1e-3)
    np.testing.assert_allclose(est.hand_wrench, hand, atol=1e-6)
    # the bar's 8 N are in each pantograph's hand torque estimate, with the sign of a reaction
    assert twin.bar_internal_force(q_meas, est.hand_torque) == pytest.approx(-8.0, abs=1e-6)
    np.testing.assert_allclose(est.handle_velocity, 0.0, atol=1e-9)


def simulate_twin(twin: TwinPantograph, controller, hand_wrench, x0, seconds, dt=1e-3):
    """RK4 of the coupled plant in handle coordinates, eq (2):
    J_c^T D J_c Xdd = F_h + J_c^T (tau - C qd - D Jc_dot Xd), the bar massless and rigid."""
    dyn = twin.dynamics
    panto = (twin.pantograph_a.links, twin.pantograph_b.links)

    def accel(x, v, tau):
        q = np.array(twin.inverse(x))
        jc = twin.jacobian(q)
        qd = jc @ v
        h = 1e-6
        jc_p = twin.jacobian(twin.inverse(x + h * v))
        jc_m = twin.jacobian(twin.inverse(x - h * v))
        bias_acc = (jc_p - jc_m) @ v / (2 * h)
        d = np.zeros((4, 4))
        c = np.zeros(4)
        for i, links in enumerate(panto):
            s = slice(2 * i, 2 * i + 2)
            d[s, s] = dyn.mass_matrix(links, q[s])
            c[s] = dyn.velocity_torques(links, q[s], qd[s])
        m = jc.T @ d @ jc
        return np.linalg.solve(m, hand_wrench + jc.T @ (tau - c - d @ bias_acc))

    x, v = np.array(x0, dtype=float), np.zeros(3)
    for k in range(round(seconds / dt)):
        t = k * dt
        q = np.array(twin.inverse(x))
        tau = controller(t, x, v)
        yield t, x.copy(), v.copy(), q, twin.jacobian(q) @ v, tau
        k1x, k1v = v, accel(x, v, tau)
        k2x, k2v = v + 0.5 * dt * k1v, accel(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v, tau)
        k3x, k3v = v + 0.5 * dt * k2v, accel(x + 0.5 * dt * k2x, v + 0.5 * dt * k2v, tau)
        k4x, k4v = v + dt * k3v, accel(x + dt * k3x, v + dt * k3v, tau)
        x = x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)


def test_twin_observer_on_a_trajectory_with_coarse_encoders(twin: TwinPantograph) -> None:
    """Handle moved along a circle while turning, by an impedance controller whose torques
    go through ``joint_torques``; a constant hand wrench acts; the observer only sees the
    0.09 deg encoder counts and the torques."""
    centre, radius, freq = np.array([-0.05, 0.21]), 0.025, 0.4
    hand = np.array([1.2, -0.7, 0.03])
    stiffness = np.array([400.0, 400.0, 1.0])  # N/m, N/m, N*m/rad
    damping = np.array([20.0, 20.0, 0.05])

    def desired(t):
        w = 2 * math.pi * freq
        x = np.array(
            [
                *(centre + radius * np.array([math.cos(w * t), math.sin(w * t)])),
                0.8 * math.sin(w * t),
            ]
        )
        v = np.array(
            [-radius * w * math.sin(w * t), radius * w * math.cos(w * t), 0.8 * w * math.cos(w * t)]
        )
        return x, v

    def impedance(t, x, v):
        xd, vd = desired(t)
        q = twin.inverse(x)
        return np.array(twin.joint_torques(q, stiffness * (xd - x) + damping * (vd - v)))

    x0, _ = desired(0.0)
    obs = TwinObserver(twin, quantised(twin, twin.inverse(x0)))
    vel_err, speeds, wrenches = [], [], []
    for t, _x, v, q, _qd, tau in simulate_twin(twin, impedance, hand, x0, 2.5):
        est = obs.step(quantised(twin, q), tau, 1e-3)
        if t >= 1.0:
            vel_err.append(np.array(est.handle_velocity) - v)
            speeds.append(v)
            wrenches.append(est.hand_wrench)
    vel_err, speeds, wrenches = map(np.array, (vel_err, speeds, wrenches))
    rms_err = np.sqrt((vel_err**2).mean(axis=0))
    rms_speed = np.sqrt((speeds**2).mean(axis=0))
    print("handle velocity rms error / rms speed", rms_err / rms_speed)
    print("hand wrench mean", wrenches.mean(axis=0), "std", wrenches.std(axis=0))
    assert np.all(rms_err < 0.2 * rms_speed)
    np.testing.assert_allclose(wrenches.mean(axis=0), hand, rtol=0.03)


def test_the_handle_velocity_is_the_tip_jacobian_in_plain_floats() -> None:
    """What the observer in the loop uses every cycle: ``tip_jacobian(q) @ qdot``."""
    twin = load_device("twin_pantograph")
    rng = np.random.default_rng(11)
    for q in twin.sample_joints(rng, 30):
        qdot = rng.normal(size=4)
        got = twin.handle_velocity(q, qdot)
        assert all(isinstance(v, float) for v in got)
        np.testing.assert_allclose(got, twin.tip_jacobian(q) @ qdot, atol=1e-12)
