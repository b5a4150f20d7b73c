"""SPBS device model against the SPBS paper: Table 1 (J, w, tau), Table 4 (tip round trips through
the encoders), FK of IK, the selection rule, the Jacobians and the static map.

``pytest tests/devices/test_spbs.py -q -s`` prints how close each table figure comes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from devices import DeviceError, NoValidSolutionError, load_device
from devices.spbs import (
    SPBS,
    euler_rate_matrix,
    fixed_angles_from_rotation,
    joint_angles_from_orientation,
    meets_selection_rule,
    orientation_candidates,
    rotation_from_fixed_angles,
)

# ---- Table 1 of the SPBS paper (section 2.3)
# ------------------------------------------------------
TABLE1_THETA_DEG = (40.39, 8.42, 9.43)
TABLE1_R_M = (0.0748, 0.0250, -0.00797)
TABLE1_F_N = (0.0, -813.981, 0.0)
TABLE1_W_NM = (-6.49, 0.0, -60.88)
TABLE1_TAU_NM = (-33.636, 1.813, 44.873)
TABLE1_J = (
    (1.208, 1.028, 1.000),
    (2.152, -1.025, -0.224),
    (0.673, 0.810, -0.597),
)
#: Table 4 of the SPBS paper (section 4.2): measured y-z (m) on the device, and the paper's
#: calculated
TABLE4_MEASURED_YZ = (
    (0.050, 0.000),
    (0.050, -0.050),
    (-0.050, -0.050),
    (-0.050, 0.050),
    (0.050, 0.050),
)
TABLE4_PAPER_CALCULATED_YZ = (
    (0.050, 0.000),
    (0.050, -0.049),
    (-0.049, -0.049),
    (-0.049, 0.051),
    (0.050, 0.051),
)
HANDLE_LENGTH_M = 0.35


@pytest.fixture(scope="module")
def spbs() -> SPBS:
    device = load_device("spbs")
    assert isinstance(device, SPBS)
    return device


def table1_q() -> tuple[float, float, float, float]:
    return (*(math.radians(x) for x in TABLE1_THETA_DEG), 0.0)


def rel_err(got: float, want: float) -> float:
    return abs(got - want) / abs(want)


# ---- Table 1 --------------------------------------------------------------------------------


def test_table1_jacobian_to_three_decimals(spbs):
    j = spbs.jacobian(table1_q())
    print("\nTable 1 J (computed):\n", np.array2string(j, precision=5))
    print("max |J - Table 1| =", float(np.abs(j - np.array(TABLE1_J)).max()))
    assert np.array_equal(np.round(j, 3), np.array(TABLE1_J))


def test_table1_moment_and_torques_within_half_percent(spbs):
    load = spbs.torques_for_force_at(table1_q(), TABLE1_R_M, TABLE1_F_N)
    print()
    for k, (got, want) in enumerate(zip(load.moment_nm, TABLE1_W_NM, strict=True)):
        print(f"w[{k}] = {got:+.4f} N*m, Table 1 {want:+.2f}")
        if want == 0.0:
            assert abs(got) < 1e-9
        else:
            assert rel_err(got, want) < 0.005
    for k, (got, want) in enumerate(zip(load.torques[:3], TABLE1_TAU_NM, strict=True)):
        print(f"tau[{k}] = {got:+.4f} N*m, Table 1 {want:+.3f} ({100 * rel_err(got, want):.3f} %)")
        assert rel_err(got, want) < 0.005
    assert load.force_scale == 1.0
    # the linear force along the handle is "solved separately" (section 2.3): F . h
    h = spbs.handle_axis(table1_q())
    assert load.handle_force_n == pytest.approx(float(np.dot(h, TABLE1_F_N)))
    assert load.torques[3] == pytest.approx(load.handle_force_n)


def test_table1_r_lies_on_the_handle_axis(spbs):
    """Confirms the handle axis h_p = (1,1,1)/sqrt3 in the platform frame (module docstring)."""
    h = np.array(spbs.handle_axis(table1_q()))
    r = np.array(TABLE1_R_M)
    angle = math.acos(float(np.dot(h, r)) / float(np.linalg.norm(r)))
    print(f"\nangle between Table 1's r and the handle axis: {angle:.2e} rad")
    assert angle < 2e-4
    assert np.allclose(spbs.handle_axis_platform, np.full(3, 1 / math.sqrt(3)))


# ---- forward and inverse kinematics ------------------------------------------------------------


def test_home_points_the_tool_along_plus_x(spbs):
    assert np.allclose(spbs.tip(spbs.home()), (HANDLE_LENGTH_M, 0.0, 0.0), atol=1e-15)
    assert spbs.condition_number(spbs.home()) == pytest.approx(2.0)


def test_candidates_all_satisfy_the_constraint_equations(spbs):
    """Each candidate Q is a rotation with w_i . v_i = 0 (eqs (7), (11)-(13))."""
    rng = np.random.default_rng(1)
    for q in spbs.sample_joints(rng, 30):
        cands = orientation_candidates(*q[:3])
        assert len(cands) == 8
        for c in cands:
            m = np.array(c)
            assert np.allclose(m @ m.T, np.eye(3), atol=1e-12)
            assert np.linalg.det(m) == pytest.approx(1.0)
            for i in range(3):
                c_eta, s_eta = math.cos(2 * math.pi * i / 3), math.sin(2 * math.pi * i / 3)
                t = q[i]
                w = np.array([-math.sin(t), c_eta * math.cos(t), s_eta * math.cos(t)])  # eq (3)
                assert abs(float(w @ m[:, i])) < 1e-12
        # the 8 are distinct
        flat = np.array([np.ravel(c) for c in cands])
        dists = np.linalg.norm(flat[:, None, :] - flat[None, :, :], axis=2)
        assert (dists + np.eye(8)).min() > 1e-6


def test_selection_rule_picks_exactly_one_candidate(spbs):
    rng = np.random.default_rng(2)
    for q in spbs.sample_joints(rng, 50):
        cands = orientation_candidates(*q[:3])
        chosen = [c for c in cands if meets_selection_rule(c)]
        assert len(chosen) == 1
        assert np.allclose(chosen[0], spbs.platform_orientation(q), atol=0)
        sol = spbs.forward(q)
        assert sol.rotation == spbs.platform_orientation(q)
        assert len(sol.candidates) == 8


def test_table1_selected_candidate_is_the_only_one_with_table1_jacobian(spbs):
    """The other assembly mode gives another J: the rule is what makes Table 1 come out."""
    q = table1_q()
    cands = orientation_candidates(*q[:3])
    chosen = spbs.platform_orientation(q)
    others = [c for c in cands if not np.allclose(np.abs(c), np.abs(chosen))]
    assert len(others) == 4
    # J of an orientation: rows (w_i x v_i) / ((u_i x w_i) . v_i)
    for c in others:
        m = np.array(c)
        rows = []
        for i in range(3):
            eta = 2 * math.pi * i / 3
            t = q[i]
            w = np.array([-math.sin(t), math.cos(eta) * math.cos(t), math.sin(eta) * math.cos(t)])
            u = np.array([0.0, -math.sin(eta), math.cos(eta)])
            rows.append(np.cross(w, m[:, i]) / float(np.cross(u, w) @ m[:, i]))
        assert np.abs(np.array(rows) - np.array(TABLE1_J)).max() > 0.05


def test_fk_of_ik_is_identity_over_the_workspace(spbs):
    rng = np.random.default_rng(3)
    worst_q = worst_tip = 0.0
    for q in spbs.sample_joints(rng, 300, margin=0.0):
        rotation = spbs.platform_orientation(q)
        theta = joint_angles_from_orientation(rotation)  # eqs (8)-(10)
        worst_q = max(worst_q, float(np.abs(np.array(theta) - q[:3]).max()))
        back = spbs.inverse(spbs.tip(q), roll=spbs.handle_roll(q))
        worst_tip = max(worst_tip, float(np.abs(np.array(back) - q).max()))
        # and the other way: FK(IK(tip)) = tip, with the default roll where it is in limits
        tip = spbs.tip(q)
        try:
            q0 = spbs.inverse(tip)
        except NoValidSolutionError:
            continue
        assert np.allclose(spbs.tip(q0), tip, atol=1e-12)
    print(f"\nFK/IK round trip: worst joint error {worst_q:.1e} rad, via tip {worst_tip:.1e}")
    assert worst_q < 1e-12
    assert worst_tip < 1e-10


def test_table4_points_round_trip_through_the_encoders(spbs):
    """Tip at each Table 4 point -> IK -> counts -> joints -> FK, within one count's worth.

    One count's worth of distance: the largest tip displacement a joint-count vector of unit
    norm causes, ||J_tip diag(units per count)||_2 (quantisation leaves at most half a count per
    joint, so a norm of at most 1 over the four joints)."""
    upc = np.array([enc.units_per_count for enc in spbs.encoders])
    print()
    for k, ((y, z), paper) in enumerate(
        zip(TABLE4_MEASURED_YZ, TABLE4_PAPER_CALCULATED_YZ, strict=True), start=1
    ):
        x = math.sqrt(HANDLE_LENGTH_M**2 - y * y - z * z)
        q = spbs.inverse((x, y, z))
        counts = spbs.joints_to_counts(q)
        back = spbs.tip(spbs.counts_to_joints(counts))
        err = float(np.linalg.norm(np.array(back) - (x, y, z)))
        one_count = float(np.linalg.norm(spbs.tip_jacobian(q) @ np.diag(upc), 2))
        print(
            f"point {k}: tip ({x:.4f}, {y:+.3f}, {z:+.3f}) counts {counts} -> y-z "
            f"({back[1]:+.5f}, {back[2]:+.5f}) (paper's model {paper}); error {err * 1e6:.1f} um, "
            f"one count {one_count * 1e6:.1f} um"
        )
        assert err <= one_count
        assert spbs.within_joint_limits(q)


# ---- Jacobians ----------------------------------------------------------------------------------


def test_tip_jacobian_matches_finite_differences(spbs):
    rng = np.random.default_rng(4)
    for q in spbs.sample_joints(rng, 40):
        analytic = spbs.tip_jacobian(q)
        numeric = spbs.finite_difference_jacobian(q, step=1e-6)
        assert analytic.shape == (3, 4)
        assert np.allclose(analytic, numeric, atol=1e-8)


def test_paper_jacobian_maps_platform_rates_to_joint_rates(spbs):
    """theta_dot = J omega (eq (29)) and = J R phi_dot (eq (35)), against finite differences of
    the inverse kinematics along a fixed-angle trajectory."""
    rng = np.random.default_rng(5)
    h = 1e-7
    for q in spbs.sample_joints(rng, 20):
        angles = fixed_angles_from_rotation(spbs.platform_orientation(q))
        phi = np.array([angles.phi1, angles.phi2, angles.phi3])
        phi_dot = rng.normal(size=3)
        plus = joint_angles_from_orientation(rotation_from_fixed_angles(*(phi + h * phi_dot)))
        minus = joint_angles_from_orientation(rotation_from_fixed_angles(*(phi - h * phi_dot)))
        theta_dot = (np.array(plus) - np.array(minus)) / (2 * h)
        assert np.allclose(spbs.joint_rates(q, phi_dot), theta_dot, atol=1e-6)
        omega = euler_rate_matrix(angles) @ phi_dot
        assert np.allclose(spbs.jacobian(q) @ omega, theta_dot, atol=1e-6)
        assert np.allclose(spbs.jacobian_floats(q), spbs.jacobian(q), atol=1e-12)


def test_plain_condition_number_matches_numpy(spbs):
    rng = np.random.default_rng(6)
    for q in spbs.sample_joints(rng, 50, margin=0.0):
        assert spbs.condition_floats(q) == pytest.approx(spbs.condition_number(q), rel=1e-9)


# ---- statics --------------------------------------------------------------------------------


def test_torque_map_is_virtual_work_consistent(spbs):
    """tau = J_tip^T F (eqs (37)-(39) with the handle force apart), and torques_for_force_at at
    the tip agrees with the hot path."""
    rng = np.random.default_rng(7)
    for q in spbs.sample_joints(rng, 50):
        force = rng.normal(scale=5.0, size=3)
        tau = np.array(spbs.joint_torques(q, force))
        assert np.allclose(tau, spbs.tip_jacobian(q).T @ force, atol=1e-12)
        load = spbs.torques_for_force_at(q, spbs.tip(q), force)
        assert np.allclose(load.torques, tau, atol=1e-12)
        # power balance: F . tip_dot = tau . q_dot for any joint rates
        q_dot = rng.normal(size=4)
        tip_dot = spbs.tip_jacobian(q) @ q_dot
        assert float(force @ tip_dot) == pytest.approx(float(tau @ q_dot), abs=1e-10)


def test_a_force_along_the_handle_loads_only_the_prismatic_joint(spbs):
    q = table1_q()
    h = np.array(spbs.handle_axis(q))
    tau = spbs.joint_torques(q, 3.0 * h)
    assert np.allclose(tau[:3], 0.0, atol=1e-12)
    assert tau[3] == pytest.approx(3.0)


def test_torques_fade_out_and_stay_bounded_near_a_singularity(spbs):
    """Walk from home towards the serial singularity at theta = (26.56, 0, -26.56) deg (leg 1's
    v1 turns onto u1, where the rule's region ends): the condition number grows without bound,
    the torques stay bounded and go to zero, and beyond the region FK raises."""
    direction = np.array([1.0, 0.0, -1.0]) / math.sqrt(2.0)
    force = (0.0, 0.0, 10.0)
    lever = HANDLE_LENGTH_M + spbs.joint_limits[3][1]
    bound = spbs.condition_limit * lever * float(np.linalg.norm(force))
    conds, norms = [], []
    s = 0.0
    while True:
        q = (*(s * direction), 0.0)
        try:
            c = spbs.condition_floats(q)
        except NoValidSolutionError:
            break
        tau = spbs.joint_torques(q, force)
        assert all(math.isfinite(t) for t in tau)
        norms.append(float(np.linalg.norm(tau[:3])))
        conds.append(c)
        assert norms[-1] <= bound
        if c >= spbs.condition_limit:
            assert tau == (0.0, 0.0, 0.0, 0.0)
        s += 2e-4
    assert max(conds) > spbs.condition_limit
    faded = [n for n, c in zip(norms, conds, strict=True) if c > spbs.condition_fade_start]
    assert faded and faded[-1] == 0.0
    assert 0.4 < s < 0.8  # the boundary is where it was found (26.56 deg along the diagonal)
    with pytest.raises(NoValidSolutionError, match="v1x > 0"):
        spbs.tip((*(s * direction), 0.0))


# ---- errors ---------------------------------------------------------------------------------


def test_no_valid_solution_is_a_clear_error(spbs):
    with pytest.raises(NoValidSolutionError) as info:
        spbs.forward((0.6, 0.0, -0.6, 0.0))  # beyond the singularity of the previous test
    message = str(info.value)
    assert "v1x > 0, v2x > 0, v3x > 0, v1z < 0" in message
    assert "34.377" in message  # the angles, in degrees


def test_ik_refuses_unreachable_targets(spbs):
    with pytest.raises(NoValidSolutionError, match="v1x > 0"):
        spbs.inverse((0.0, 0.35, 0.0))  # handle at 90 deg: leg 1 beyond its singularity
    with pytest.raises(NoValidSolutionError):
        spbs.inverse((0.0, 0.0, 0.0))
    with pytest.raises(NoValidSolutionError, match="v1x > 0"):
        joint_angles_from_orientation(np.diag([1.0, -1.0, -1.0]))
    with pytest.raises(NoValidSolutionError, match="joint limits"):
        spbs.inverse((0.5, 0.0, 0.0))  # d = 0.15 m, beyond the slide's travel


def test_bad_parameters_are_device_errors():
    from devices.registry import read_params

    params = read_params("spbs")
    with pytest.raises(DeviceError, match=r"^handle_length_m must be a number > 0, got -1\.0$"):
        SPBS.from_params({**params, "handle_length_m": -1.0})
    joints = [dict(j) for j in params["joints"]]
    del joints[3]["metres_per_turn"]
    with pytest.raises(DeviceError, match=r"^joints\[3\]\.metres_per_turn is missing"):
        SPBS.from_params({**params, "joints": joints})
    with pytest.raises(DeviceError, match=r"^joints must be 4 \[\[joints\]\] tables, got 3$"):
        SPBS.from_params({**params, "joints": params["joints"][:3]})
    with pytest.raises(DeviceError, match="condition_fade_start < condition_limit, got 600"):
        SPBS.from_params({**params, "singularity": {"condition_fade_start": 600.0}})


def test_counts_round_trip_and_actuator_constants(spbs):
    rng = np.random.default_rng(8)
    for q in spbs.sample_joints(rng, 20):
        counts = spbs.joints_to_counts(q)
        back = spbs.counts_to_joints(counts)
        for enc, a, b in zip(spbs.encoders, q, back, strict=True):
            assert abs(a - b) <= 0.5 * abs(enc.units_per_count) + 1e-15
        assert spbs.joints_to_counts(back) == counts
    assert spbs.encoders[0].units_per_count == pytest.approx(2 * math.pi / 2000 / 10.0)
    for act in spbs.actuators:
        assert act.torque_constant_nm_per_a == pytest.approx(0.0194)
        assert act.torque_limit_nm == pytest.approx(0.100)
        assert act.current_limit_a == pytest.approx(0.100 / 0.0194, rel=1e-4)
