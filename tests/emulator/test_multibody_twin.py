"""The twin planar pantograph (planar-environment paper) as a MuJoCo multibody: its kinematics
against the host's independent model (tip and J_c), the loop closures under full torques and
under the host's redundancy resolution, internal-force torques, energy. Manual clock."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.linalg import null_space

from das_emulator.plant.closure import assemble, tip_jacobian
from das_emulator.plant.multibody import MultibodyPlant
from das_emulator.plant.operator import IdleOperator, make_operator
from das_emulator.plant.params import PlantParams, load_plant_params
from devices.twin_pantograph import TwinPantograph

#: the emulator's kinematics period: torques are set and the plant advanced on this grid (s)
GRID_S = 1.0e-3
#: the closure the plant must keep (m)
CLOSURE_M = 1.0e-4
#: configurations of the independence test
N_SAMPLES = 300
#: task-space steps from home to each sample (a continuous, consistent assembly path)
PATH_STEPS = 10


@pytest.fixture(scope="module")
def params(twin: TwinPantograph) -> PlantParams:
    return load_plant_params(twin)


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def torque_limits(twin: TwinPantograph) -> np.ndarray:
    return np.array([a.torque_limit_nm for a in twin.actuators])


def frictionless(plant: MultibodyPlant) -> MultibodyPlant:
    plant.model.dof_damping[:] = 0.0
    plant.model.dof_frictionloss[:] = 0.0
    return plant


def host_bar_length_m(twin: TwinPantograph, plant: MultibodyPlant) -> float:
    """The distance of the bar ends by the host's kinematics at the plant's encoders."""
    (xa, ya), (xb, yb) = twin.bar_ends(plant.joint_positions)
    return math.hypot(xb - xa, yb - ya)


def task_rows(model: mujoco.MjModel, data: mujoco.MjData, site: int) -> np.ndarray:
    """d(x, y, rz of the tip site)/d qvel, 3 x nv."""
    jp = np.zeros((3, model.nv))
    jr = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jp, jr, site)
    return np.vstack([jp[0], jp[1], jr[2]])


def free_motions(plant: MultibodyPlant, site: int) -> np.ndarray:
    """Z = dqvel/dX (nv x 3): the mechanism's three consistent motions (the null space of
    the loops' Jacobian), parametrised by the tip's task velocity. MuJoCo's own."""
    m, d = plant.model, plant.data
    basis = null_space(plant.loops.jacobian(m, d), rcond=1e-9)
    assert basis.shape[1] == 3  # 3 DOF: four actuated joints, redundant
    return basis @ np.linalg.inv(task_rows(m, d, site) @ basis)


# ---- independence: the host's kinematics against MuJoCo's ------------------------------------


def test_tip_and_jacobian_agree_with_the_hosts_independent_model(twin, params):
    """Random handle poses over the whole handle workspace and every bar angle, joints from the
    host's ``inverse``, assembled in MuJoCo along a consistent path from home (a straight line
    in joint space is not one: the bar would have to stretch). Tolerances: ``assemble`` closes
    every loop to 1e-10 m per component, which gives the tip to about that (cond J_c <= 2.1
    there): 1e-9 m; the angle by the bar ends' errors over L/2 = 25 mm: 4e-8 rad; J_c relative
    1e-7 (observed < 1e-9); MuJoCo's dX/dq_a, through a pseudo-inverse of the passive
    constraint Jacobian, as a left inverse of the host's J_c to 1e-6 (observed ~1e-8)."""
    plant = MultibodyPlant(twin, params)
    m, d, loops = plant.model, plant.data, plant.loops
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip")
    box = twin.handle_workspace
    rng = np.random.default_rng(11)
    home = np.array(twin.tip(twin.home()))
    worst = {"xy": 0.0, "angle": 0.0, "jc": 0.0, "left": 0.0, "host": 0.0}
    alphas = []
    for _ in range(N_SAMPLES):
        x = np.array(
            (
                rng.uniform(box.x_left_m, box.x_right_m),
                rng.uniform(box.y_bottom_m, box.y_top_m),
                rng.uniform(-math.pi, math.pi),
            )
        )
        step = x - home
        step[2] = wrap(step[2])
        d.qpos[:] = plant.home_qpos
        for k in range(1, PATH_STEPS + 1):
            assemble(m, d, loops, twin.inverse(home + step * (k / PATH_STEPS)))
        q = twin.inverse(x)
        assert np.allclose(plant.joint_positions, q, rtol=0.0, atol=1e-15)
        host, mj = twin.tip(q), plant.tip()
        worst["xy"] = max(worst["xy"], abs(host[0] - mj[0]), abs(host[1] - mj[1]))
        worst["angle"] = max(worst["angle"], abs(wrap(host[2] - mj[2])))
        alphas.append(mj[2])

        jc_host = twin.jacobian(q)
        jc_mj = free_motions(plant, site)[loops.actuated_dof]
        worst["jc"] = max(worst["jc"], np.max(np.abs(jc_mj - jc_host)) / np.max(np.abs(jc_host)))
        jp, jr = tip_jacobian(m, d, loops, site)
        dx_dq = np.vstack([jp[0], jp[1], jr[2]])
        worst["left"] = max(worst["left"], np.max(np.abs(dx_dq @ jc_host - np.eye(3))))
        identity = twin.tip_jacobian(q) @ jc_host
        worst["host"] = max(worst["host"], np.max(np.abs(identity - np.eye(3))))
    assert worst["xy"] < 1e-9, worst
    assert worst["angle"] < 4e-8, worst
    assert worst["jc"] < 1e-7, worst
    assert worst["left"] < 1e-6, worst
    assert worst["host"] < 1e-12, worst
    assert min(alphas) < -3.0 and max(alphas) > 3.0  # the bar went all the way round


def test_the_model_reads_the_masses_of_the_parameter_file(twin, params):
    """The observer's lumped masses ([dynamics]) are the multibody's: proximal inertia (link
    plus rotor armature), distal links of twice the elbow mass, bar and handle of
    2 (tip mass - 2 elbow mass); and so is the handle's task-space inertia M_c = J_c^T D J_c
    of eq (2), within 1 % (the bearings are small spheres, not points)."""
    plant = MultibodyPlant(twin, params)
    m = plant.model
    dyn = twin.params["dynamics"]
    for name, axis in (("a_a1", 0), ("a_a4", 1), ("b_a1", 2), ("b_a4", 3)):
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        com = np.linalg.norm(m.body_ipos[body])
        about_axis = m.body_inertia[body][2] + m.body_mass[body] * com**2
        armature = m.dof_armature[plant.loops.actuated_dof[axis]]
        assert armature == pytest.approx(1.0e-5)
        assert about_axis + armature == pytest.approx(dyn["proximal_inertia_kgm2"], rel=1e-12)
    for name in ("a_a2", "a_a3", "b_a2", "b_a3"):
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        assert m.body_mass[body] == pytest.approx(2.0 * dyn["elbow_mass_kg"], abs=1e-5)
    bar = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "bar")
    linkage = 2.0 * (dyn["tip_mass_kg"] - 2.0 * dyn["elbow_mass_kg"])
    assert m.body_mass[bar] == pytest.approx(linkage, abs=1e-5)
    np.testing.assert_allclose(
        np.diag(plant.task_inertia()), np.diag(twin.task_inertia(twin.home())), rtol=0.01
    )


# ---- loop closure ----------------------------------------------------------------------------


def test_loops_stay_closed_under_full_random_torques_and_the_wall_push(twin, params):
    """10 s, every motor at its torque limit in random directions switched every 0.5 s (net
    wrenches and internal forces at once), the wall-push hand on the handle."""
    operator = make_operator("wall-push", 3, params.wall_push)
    plant = MultibodyPlant(twin, params, operator, start_s=0.0)
    limits = torque_limits(twin)
    rng = np.random.default_rng(5)
    closure = bar = 0.0
    for k in range(round(10.0 / GRID_S)):
        if k % round(0.5 / GRID_S) == 0:
            plant.set_joint_torques(limits * rng.choice((-1.0, 1.0), size=4))
        plant.advance((k + 1) * GRID_S)
        closure = max(closure, plant.closure_error_m())
        bar = max(bar, abs(host_bar_length_m(twin, plant) - twin.bar_length_m))
    assert closure < CLOSURE_M
    assert bar < CLOSURE_M


@pytest.mark.parametrize(
    ("operator", "wrench"),
    [
        ("idle", (1.0, 0.0, 0.0)),  # free: the handle runs into the joint stops
        ("idle", (0.0, 2.0, 0.0)),
        ("idle", (0.0, 0.0, 0.01)),  # free: the bar spins up to ~40 rad/s
        ("wall-push", (1.0, 1.0, 0.05)),
    ],
)
def test_the_bar_keeps_its_length_under_the_hosts_least_internal_force_torques(
    twin, params, operator, wrench
):
    """The host's redundancy resolution (``joint_torques``: zero internal force along the bar)
    for a net wrench, recomputed from the encoders every millisecond, for 1 s. The per-joint
    plant, whose four joints move independently, stretched the 50 mm bar to 278 mm here."""
    plant = MultibodyPlant(twin, params, make_operator(operator, 3, params.wall_push), start_s=0.0)
    start = np.array(plant.tip())
    closure = bar = 0.0
    for k in range(round(1.0 / GRID_S)):
        plant.set_joint_torques(twin.joint_torques(plant.joint_positions, wrench))
        plant.advance((k + 1) * GRID_S)
        closure = max(closure, plant.closure_error_m())
        bar = max(bar, abs(host_bar_length_m(twin, plant) - twin.bar_length_m))
    assert closure < CLOSURE_M
    assert bar < CLOSURE_M
    if operator == "idle":  # the wrench did move the handle
        moved = np.array(plant.tip()) - start
        assert math.hypot(moved[0], moved[1]) > 0.01 or abs(wrap(moved[2])) > 0.5


# ---- internal force --------------------------------------------------------------------------


def null_space_torques(twin: TwinPantograph, tension: bool) -> np.ndarray:
    """tau with J_c^T tau = 0 (the host's J_c at home), scaled to the torque limits, pulling
    the bar ends apart (tension) or pushing them together."""
    q = twin.home()
    n = null_space(twin.jacobian(q).T)[:, 0]
    n *= np.min(torque_limits(twin) / np.abs(n))
    if (twin.bar_internal_force(q, n) > 0.0) != tension:
        n = -n
    return n


def run_fixed_torques(twin, params, tau, seconds: float) -> tuple[np.ndarray, MultibodyPlant]:
    """Fixed torques, no hand, no friction: the tip's displacement from home every ms."""
    plant = frictionless(MultibodyPlant(twin, params, IdleOperator(), start_s=0.0))
    start = np.array(plant.tip())
    plant.set_joint_torques(tau)
    moved = []
    for k in range(round(seconds / GRID_S)):
        plant.advance((k + 1) * GRID_S)
        x = np.array(plant.tip()) - start
        moved.append((math.hypot(x[0], x[1]), abs(wrap(x[2]))))
    return np.array(moved), plant


def test_internal_force_torques_in_tension_do_not_move_the_handle(twin, params):
    """Null-space torques at the torque limits (1.8 N of tension in the bar) for 1 s: the
    handle stays within 0.1 mm, the bar's angle within 0.1 mm at its ends (4 mrad); observed
    ~1 um and ~2 urad. A net force of 1 N (the host's joint_torques) moves it clearly."""
    tau = null_space_torques(twin, tension=True)
    assert np.max(np.abs(twin.jacobian(twin.home()).T @ tau)) < 1e-12
    moved, plant = run_fixed_torques(twin, params, tau, 1.0)
    assert np.max(moved[:, 0]) < CLOSURE_M
    assert np.max(moved[:, 1]) < CLOSURE_M / (0.5 * twin.bar_length_m)
    assert plant.closure_error_m() < 1e-6

    pushed, _ = run_fixed_torques(twin, params, twin.joint_torques(twin.home(), (1.0, 0, 0)), 1.0)
    assert np.max(pushed[:, 0]) > 0.01


def test_internal_force_torques_in_compression_buckle_the_bar_at_the_predicted_rate(twin, params):
    """Pushing the bar ends together with fixed joint torques is an unstable equilibrium (a
    strut under a preload): fixed torques tau give the task-space stiffness
    K = -d(J_c^T tau)/dX, negative for the bar's rotation, and the angle grows as exp(l t)
    with l^2 = -min eig(M_X^-1 K), M_X the task-space inertia. The handle holds still at
    first (the torques are exactly in the null space), then turns at the predicted rate: the
    motion is the mechanism's, not the closure's softness nor an error of J_c."""
    tau = null_space_torques(twin, tension=False)
    moved, plant = run_fixed_torques(twin, params, tau, 0.5)
    assert np.max(moved[: round(0.2 / GRID_S), 0]) < CLOSURE_M
    assert np.max(moved[: round(0.2 / GRID_S), 1]) < CLOSURE_M / (0.5 * twin.bar_length_m)

    x0 = np.array(twin.tip(twin.home()))
    h = 1e-6
    stiffness = np.zeros((3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        plus = twin.jacobian(twin.inverse(x0 + e)).T @ tau
        minus = twin.jacobian(twin.inverse(x0 - e)).T @ tau
        stiffness[:, j] = -(plus - minus) / (2.0 * h)
    home = MultibodyPlant(twin, params)
    m, d = home.model, home.data
    mujoco.mj_forward(m, d)
    z = free_motions(home, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip"))
    mass = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, mass)
    eig = np.linalg.eigvals(np.linalg.solve(z.T @ mass @ z, stiffness)).real
    rate = math.sqrt(-min(eig))  # ~20.5 /s

    t1, t2 = round(0.25 / GRID_S), round(0.45 / GRID_S)
    observed = math.log(moved[t2 - 1, 1] / moved[t1 - 1, 1]) / (0.45 - 0.25)
    assert observed == pytest.approx(rate, rel=0.03)
    assert plant.closure_error_m() < 1e-6


# ---- energy ----------------------------------------------------------------------------------


@pytest.mark.parametrize("task_velocity", [(0.0, 0.0, 2.0), (0.005, 0.003, 0.5)])
def test_energy_is_kept_without_current_hand_or_friction(twin, params, task_velocity):
    """A consistent start velocity (J_c times a task velocity: the four joint velocities of a
    redundant device are not independent), 5 s of free motion clear of the stops: the total
    energy drifts by less than 1 % (observed ~5e-5)."""
    qd = twin.jacobian(twin.home()) @ np.array(task_velocity)
    plant = frictionless(
        MultibodyPlant(twin, params, IdleOperator(), initial_velocities=qd, start_s=0.0)
    )
    m, d = plant.model, plant.data
    assert np.max(np.abs(plant.loops.jacobian(m, d) @ d.qvel)) < 1e-12
    lo = np.array([a for a, _ in twin.joint_limits])
    hi = np.array([b for _, b in twin.joint_limits])
    e0 = plant.energy_j()
    assert e0 > 0.0
    drift = 0.0
    for k in range(round(5.0 / GRID_S)):
        plant.advance((k + 1) * GRID_S)
        q = np.array(plant.joint_positions)
        assert np.all(q > lo + math.radians(2.0)) and np.all(q < hi - math.radians(2.0))
        drift = max(drift, abs(plant.energy_j() - e0) / e0)
    assert drift < 0.01
    assert plant.closure_error_m() < 1e-6
