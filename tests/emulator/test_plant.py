"""The emulated mechanism and the operator's hand: energy, stops, J^T F, the wall-push of seed
000 section 4.3, independence from the advance() rate, replayed trajectories. Manual clock."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
import pytest

from das_emulator.plant.mechanism import Plant
from das_emulator.plant.operator import (
    HoldOperator,
    IdleOperator,
    OperatorSpecError,
    ReplayOperator,
    WallPushOperator,
    make_operator,
)
from das_emulator.plant.params import (
    DEFAULT_JOINT_DYNAMICS,
    PlantParamsError,
    WallPushProfile,
    load_plant_params,
    plant_params_from_dict,
)
from devices.base import ActuatorSpec, DeviceModel, EncoderSpec, ForwardSolution
from devices.registry import FAMILIES, load_device
from protocol.errors import ConfigurationError

# ---- a tiny device: a planar two-link arm -----------------------------------------------------

ARM_L1_M = 0.10
ARM_L2_M = 0.08


class FakeArm(DeviceModel):
    """A planar 2R arm, tip (x, y) in metres; enough to check the plant against DeviceModel."""

    name = "fake_arm"
    n_joints = 2
    task_dim = 2

    def __init__(self, gain_a_per_v: float = 1.0, current_limit_a: float = 2.0) -> None:
        act = ActuatorSpec(0.02, gain_a_per_v, current_limit_a, 0.02 * current_limit_a)
        super().__init__(
            [EncoderSpec(2000), EncoderSpec(2000, transmission=5.0)],
            [act, act],
            [(-1.0, 1.0), (0.3, 2.5)],
        )

    def tip(self, q: Sequence[float]) -> tuple[float, float]:
        a, b = q[0], q[0] + q[1]
        return (
            ARM_L1_M * math.cos(a) + ARM_L2_M * math.cos(b),
            ARM_L1_M * math.sin(a) + ARM_L2_M * math.sin(b),
        )

    def forward(self, q: Sequence[float]) -> ForwardSolution:
        return ForwardSolution(tip=self.tip(q))

    def inverse(self, tip: Sequence[float]) -> tuple[float, ...]:
        raise NotImplementedError

    def tip_jacobian(self, q: Sequence[float]) -> np.ndarray:
        a, b = q[0], q[0] + q[1]
        return np.array(
            [
                [-ARM_L1_M * math.sin(a) - ARM_L2_M * math.sin(b), -ARM_L2_M * math.sin(b)],
                [ARM_L1_M * math.cos(a) + ARM_L2_M * math.cos(b), ARM_L2_M * math.cos(b)],
            ]
        )


def arm_params(viscous: float = 1e-3, coulomb: float = 2e-3, **tables):
    joint = {"inertia": 1e-3, "viscous": viscous, "coulomb": coulomb, "coulomb_velocity": 5e-3}
    data = {"joints": [joint, joint], **tables}
    return plant_params_from_dict(data, FakeArm(), "<test>")


def run(plant: Plant, until_s: float, every_s: float) -> None:
    t = plant.time_s
    while t < until_s - 1e-12:
        t = min(t + every_s, until_s)
        plant.advance(t)


# ---- energy and stops -----------------------------------------------------------------------


@pytest.mark.parametrize(("viscous", "coulomb"), [(0.0, 0.0), (1e-3, 2e-3)])
def test_energy_never_grows_without_torque_or_hand_even_through_the_stops(viscous, coulomb):
    plant = Plant(
        FakeArm(),
        arm_params(viscous, coulomb),
        IdleOperator(),
        initial_joints=(0.0, 1.0),
        initial_velocities=(4.0, -6.0),  # both joints run into a stop within a second
        start_s=0.0,
    )
    e0 = plant.energy_j()
    energies = [e0]
    hit = [False, False]
    lo_hi = plant.device.joint_limits
    for k in range(1, 20001):
        plant.advance(k * 1e-4)
        energies.append(plant.energy_j())
        for j, (lo, hi) in enumerate(lo_hi):
            q = plant.joint_positions[j]
            hit[j] = hit[j] or not lo <= q <= hi
    assert all(hit), "the test should drive both joints into their stops"
    # never grows, step after step, including the steps that enter and leave a stop
    for before, after in itertools.pairwise(energies):
        assert after <= before * (1 + 1e-12) + 1e-15
    assert energies[-1] < 0.9 * e0
    for q, (lo, hi) in zip(plant.joint_positions, lo_hi, strict=True):
        assert lo - 0.05 <= q <= hi + 0.05


def test_a_stop_holds_a_steady_torque_with_a_small_penetration():
    params = arm_params()
    plant = Plant(FakeArm(), params, IdleOperator(), initial_joints=(0.9, 1.0), start_s=0.0)
    plant.set_joint_torques((0.05, 0.0))
    run(plant, 2.0, 1e-3)
    k_stop = params.stops.stiffness(params.joints[0].inertia)
    penetration = plant.joint_positions[0] - 1.0
    assert penetration == pytest.approx((0.05 - 2e-3) / k_stop, rel=0.05)
    assert abs(plant.joint_velocities[0]) < 1e-3


def test_coulomb_friction_holds_the_joint_below_its_breakaway_torque():
    plant = Plant(FakeArm(), arm_params(viscous=0.0, coulomb=2e-3), IdleOperator(), start_s=0.0)
    q0 = plant.joint_positions
    plant.set_joint_torques((1e-3, -1e-3))  # half the Coulomb level: only the tanh creep
    run(plant, 1.0, 1e-3)
    for a, b in zip(plant.joint_positions, q0, strict=True):
        assert abs(a - b) < 5e-3


# ---- the hand: tau = J^T F ------------------------------------------------------------------


def test_hold_resists_a_motor_torque_through_the_jacobian_transpose():
    device = FakeArm()
    plant = Plant(device, arm_params(coulomb=0.0), HoldOperator(), start_s=0.0)
    start_tip = plant.tip()
    tau = (0.02, -0.01)
    plant.set_joint_torques(tau)
    run(plant, 3.0, 1e-3)
    # static equilibrium: J^T F_hand + tau = 0
    jt_f = device.tip_jacobian(plant.joint_positions).T @ np.array(plant.hand_force)
    assert jt_f == pytest.approx([-t for t in tau], abs=1e-5)
    # and the hand is a spring: F = K (x_hold - x)
    k = plant.params.hand.stiffness[0]
    moved = np.subtract(start_tip, plant.tip())
    assert np.array(plant.hand_force) == pytest.approx(k * moved, abs=2e-3)


def test_idle_operator_exerts_no_force_and_zero_torque_keeps_still():
    plant = Plant(FakeArm(), arm_params(), make_operator("idle", 2, WallPushProfile(1)))
    plant.advance(0.0)
    q0 = plant.joint_positions
    run(plant, 1.0, 1e-3)
    assert plant.joint_positions == q0
    assert plant.hand_force == (0.0, 0.0)


def test_the_hand_force_saturates_at_its_maximum():
    params = arm_params(hand={"max_force_n": 0.5, "stiffness": 300.0})
    plant = Plant(FakeArm(), params, HoldOperator(), start_s=0.0)
    plant.set_joint_torques((0.1, 0.0))  # 0.1 N*m over ~0.15 m wants ~0.7 N
    run(plant, 0.5, 1e-3)
    assert math.hypot(*plant.hand_force) == pytest.approx(0.5)


# ---- the default operator: the wall push of the SPBS paper, section 4.3
# ---------------------------


def test_wall_push_profile_is_smooth_and_periodic():
    profile = WallPushProfile(axis=2, wall_m=0.020)
    op = WallPushOperator(profile)
    op.start((0.35, 0.0, 0.0))
    assert op.target(0.0) == (0.35, 0.0, 0.0)
    deepest = profile.dwell_s + profile.approach_s + profile.hold_s / 2
    assert op.target(deepest) == pytest.approx((0.35, 0.0, 0.025))
    assert op.target(deepest + profile.period_s) == pytest.approx((0.35, 0.0, 0.025))
    ts = np.linspace(0.0, 2 * profile.period_s, 20001)
    z = np.array([op.target(t)[2] for t in ts])
    assert np.max(np.abs(np.diff(z))) < 1e-4  # no jumps
    assert z.max() == pytest.approx(0.025)


def test_spbs_wall_push_reaches_the_wall_at_20_mm_with_no_motor_torque():
    device = load_device("spbs")
    plant = Plant(device, load_plant_params(device), None, start_s=0.0)
    plant.operator = make_operator("wall-push", 3, plant.params.wall_push)
    plant.operator.start(plant.tip())
    assert plant.tip()[2] == pytest.approx(0.0, abs=1e-9)
    reached_at = None
    t = 0.0
    while t < 4.0:
        t += 1e-3
        plant.advance(t)
        z = plant.tip()[2]
        if reached_at is None and z >= 0.020:
            reached_at = t
    assert reached_at is not None and reached_at < 2.5
    # ... and it came back toward home at the end of the cycle
    assert plant.tip()[2] < 0.002


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_device_family_has_plant_parameters_and_pushes_toward_its_wall(family):
    device = load_device(family)
    assert "plant" in device.params  # the one parameter file carries the plant section
    params = load_plant_params(device)
    assert params.source.endswith(f"{family}.toml [plant]")
    op = WallPushOperator(params.wall_push)
    plant = Plant(device, params, op, start_s=0.0)
    axis = params.wall_push.axis
    start = plant.tip()[axis]
    run(plant, 2.0, 1e-3)  # mid-hold
    q = plant.joint_positions
    assert all(math.isfinite(x) for x in q)
    assert device.within_joint_limits(q)
    moved = plant.tip()[axis] - start
    assert moved == pytest.approx(op.wall_m + 0.005 - start, rel=0.2)


# ---- fixed sub-steps: independence from the advance() rate ------------------------------------


@pytest.mark.parametrize("every_s", [1e-4, 1e-3, 7.3e-3, 50e-3])
def test_advance_interval_does_not_change_the_trajectory(every_s):
    device = load_device("spbs")
    params = load_plant_params(device)

    def trajectory(interval: float) -> tuple[float, ...]:
        plant = Plant(device, params, WallPushOperator(params.wall_push), start_s=0.0)
        plant.set_joint_torques((0.02, -0.01, 0.0, 0.1))
        run(plant, 1.6, interval)
        return plant.joint_positions + plant.joint_velocities

    reference = trajectory(1e-3)
    assert trajectory(every_s) == pytest.approx(reference, abs=1e-9)


def test_halving_the_sub_step_gives_the_same_trajectory_within_tolerance():
    device = load_device("spbs")
    base = load_plant_params(device)

    def tip_path(step_s: float) -> np.ndarray:
        params = plant_params_from_dict(
            {
                "joints": [
                    {
                        "inertia": j.inertia,
                        "viscous": j.viscous,
                        "coulomb": j.coulomb,
                        "coulomb_velocity": j.coulomb_velocity,
                    }
                    for j in base.joints
                ],
                "wall_push": {"axis": 2, "wall_m": 0.020},
                "hand": {"stiffness": 300.0, "damping": 8.0},
                "integration": {"step_s": step_s},
            },
            device,
        )
        plant = Plant(device, params, WallPushOperator(params.wall_push), start_s=0.0)
        out = []
        for k in range(1, 31):
            plant.advance(k * 0.1)
            out.append(plant.tip())
        return np.array(out)

    a, b = tip_path(1e-4), tip_path(2e-4)
    assert np.max(np.abs(a - b)) < 2e-4  # m, over a 25 mm stroke


def test_a_long_gap_is_capped_and_the_clock_keeps_wall_time():
    plant = Plant(FakeArm(), arm_params(), HoldOperator(), start_s=0.0)
    steps = plant.advance(10.0)
    cap = plant.params.integration.max_catch_up_s
    assert steps * plant.step_s == pytest.approx(cap)
    assert plant.skipped_s == pytest.approx(10.0 - cap)
    assert plant.time_s == pytest.approx(10.0)
    assert plant.advance(float("nan")) == 0
    assert plant.advance(5.0) == 0  # time never runs back


# ---- the replay operator ----------------------------------------------------------------------


def write(tmp_path, text: str, name: str = "traj.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_replay_interpolates_and_loops(tmp_path):
    path = write(
        tmp_path,
        "# a square-ish path\nt,tip_x,tip_y\n1.0,0.10,0.00\n2.0,0.12,0.00\n\n3.0,0.10,0.00\n",
    )
    op = make_operator(f"replay:{path}", 2, WallPushProfile(1))
    assert isinstance(op, ReplayOperator)
    op.start((0.0, 0.0))
    assert op.target(0.0) == pytest.approx((0.10, 0.0))
    assert op.target(0.5) == pytest.approx((0.11, 0.0))
    assert op.target(1.0) == pytest.approx((0.12, 0.0))
    assert op.target(2.5) == pytest.approx((0.11, 0.0))  # looped with period 2 s
    assert op.gripper_v(0.5) is None


def test_replay_holds_z_at_the_start_tip_and_reads_the_gripper(tmp_path):
    path = write(tmp_path, "t,tip_x,tip_y,gripper_v\n0,0.3,0.0,1.0\n1,0.3,0.01,3.0\n")
    op = make_operator(f"replay:{path}", 3, WallPushProfile(2))
    op.start((0.35, 0.0, 0.004))
    assert op.target(0.5) == pytest.approx((0.3, 0.005, 0.004))
    assert op.gripper_v(0.5) == pytest.approx(2.0)


def test_replay_drives_the_plant_along_the_file(tmp_path):
    device = FakeArm()
    plant = Plant(device, arm_params(coulomb=0.0), None, start_s=0.0)
    x0, y0 = plant.tip()
    path = write(tmp_path, f"t,tip_x,tip_y\n0,{x0},{y0}\n1,{x0},{y0 + 0.02}\n2,{x0},{y0}\n")
    plant.operator = make_operator(f"replay:{path}", 2, plant.params.wall_push)
    plant.operator.start((x0, y0))
    run(plant, 1.0, 1e-3)
    assert plant.tip()[1] == pytest.approx(y0 + 0.02, abs=2e-3)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", r"traj\.csv: not a recording \(CSV expected.*no header line"),
        ("t,x,y\n0,1,2\n", r"traj\.csv': no column tip_x, tip_y; the header must name"),
        ("t,tip_x,tip_y\n0,0.1,0.2\n", "at least two rows"),
        ("t,tip_x,tip_y\n0,0.1,0.2\n1,0.1\n", r"traj\.csv line 3: 2 values, expected 3"),
        ("t,tip_x,tip_y\n0,0.1,0.2\n1,abc,0.2\n", r"traj\.csv line 3: 'abc' is not a number"),
        (
            "t,tip_x,tip_y\n0,0.1,0.2\n0,0.1,0.2\n",
            r"traj\.csv', data row 2: t = 0 s does not increase \(previous 0 s\)",
        ),
        ("t,tip_x,tip_y\n0,0.1,nan\n1,0.1,0.2\n", r"traj\.csv', data row 1: tip_y must be finite"),
        ("t,tip_x,tip_x,tip_y\n0,0.1,0.1,0.2\n1,0.1,0.1,0.2\n", r"traj\.csv line 1: repeated"),
    ],
)
def test_bad_replay_files_name_the_file_and_where(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(OperatorSpecError, match=message):
        make_operator(f"replay:{path}", 2, WallPushProfile(1))


def _recording(path, device: str | None, task_dim: int = 3):
    """A short host recording (runtime.recording), of ``device`` when given."""
    from runtime.recording import RECORD_COLUMNS, write_recording

    n = 11
    columns = {c: np.full(n, np.nan) for c in RECORD_COLUMNS}
    columns["t"] = np.linspace(0.0, 1.0, n)
    columns["tip_x"] = np.full(n, 0.35)
    columns["tip_y"] = np.linspace(0.0, 0.01, n)
    columns["tip_z"] = np.linspace(0.0, 0.02, n) if task_dim == 3 else np.full(n, np.nan)
    write_recording(path, columns, {} if device is None else {"device": device})
    return columns


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_replay_reads_both_recording_formats(tmp_path, suffix):
    path = tmp_path / f"push{suffix}"
    _recording(path, "spbs")
    op = make_operator(f"replay:{path}", 3, WallPushProfile(2), device="spbs")
    assert isinstance(op, ReplayOperator) and op.metadata["device"] == "spbs"
    op.start((0.35, 0.0, 0.0))
    assert op.target(0.5) == pytest.approx((0.35, 0.005, 0.01))


def test_replay_refuses_a_recording_of_another_device(tmp_path):
    path = tmp_path / "panto.npz"
    _recording(path, "pantograph", task_dim=2)
    with pytest.raises(OperatorSpecError) as info:
        make_operator(f"replay:{path}", 3, WallPushProfile(2), device="spbs")
    message = str(info.value)
    assert "panto.npz" in message and "'pantograph'" in message and "'spbs'" in message
    assert isinstance(info.value, ConfigurationError)
    # the right device replays it; no device given: no check (as before)
    make_operator(f"replay:{path}", 2, WallPushProfile(1), device="pantograph")
    make_operator(f"replay:{path}", 2, WallPushProfile(1))


def test_replay_accepts_a_recording_that_names_no_device(tmp_path):
    path = tmp_path / "anon.npz"
    _recording(path, None)
    op = make_operator(f"replay:{path}", 3, WallPushProfile(2), device="spbs")
    assert op.metadata.get("device") is None
    hand = write(tmp_path, "t,tip_x,tip_y\n0,0.1,0.2\n1,0.1,0.3\n")
    make_operator(f"replay:{hand}", 2, WallPushProfile(1), device="pantograph")


def test_the_board_passes_its_device_to_the_replay(tmp_path):
    from das_emulator.board import Board

    path = tmp_path / "planar.npz"
    _recording(path, "planar3", task_dim=2)
    with pytest.raises(
        OperatorSpecError, match=r"device 'planar3', but the emulated device is 'spbs'"
    ):
        Board("spbs", f"replay:{path}", start_s=0.0)
    board = Board("planar3", f"replay:{path}", start_s=0.0)
    assert isinstance(board.operator, ReplayOperator)


def test_a_garbage_replay_file_is_a_one_line_error(tmp_path):
    path = tmp_path / "garbage.npz"
    np.savez(path, x=np.array([{"evil": 1}], dtype=object))
    with pytest.raises(OperatorSpecError) as info:
        make_operator(f"replay:{path}", 3, WallPushProfile(2))
    assert "not a recording" in str(info.value) and "pickle" not in str(info.value)
    binary = tmp_path / "garbage.csv"
    binary.write_bytes(b"\x00\xff\xfe binary")
    with pytest.raises(OperatorSpecError, match="binary file") as info:
        make_operator(f"replay:{binary}", 3, WallPushProfile(2))
    assert str(info.value).isprintable()


def test_a_host_recording_replays_whatever_else_it_holds(tmp_path):
    # extra columns are ignored, NaN is fine where unused, a planar run's tip_z is dropped
    path = write(tmp_path, "# format: x\nt,count0,tip_x,tip_y,tip_z,q3\n"
                 "0,1,0.1,0.2,0,nan\n1,2,0.1,0.3,0,nan\n")  # fmt: skip
    op = make_operator(f"replay:{path}", 2, WallPushProfile(1))
    assert op.target(0.5) == pytest.approx((0.1, 0.25))


def test_bad_operator_specs_are_clear_value_errors(tmp_path):
    with pytest.raises(ValueError, match=r"unknown operator 'push'; choose one of idle, hold"):
        make_operator("push", 3, WallPushProfile(2))
    with pytest.raises(ValueError, match="replay needs a file"):
        make_operator("replay:", 3, WallPushProfile(2))
    missing = tmp_path / "nope.csv"
    with pytest.raises(ValueError, match=r"nope\.csv' does not exist"):
        make_operator(f"replay:{missing}", 3, WallPushProfile(2))


# ---- parameter files ------------------------------------------------------------------------


def test_plant_parameter_errors_name_the_file(tmp_path):
    device = FakeArm()
    bad = write(tmp_path, "[hand\n", "bad.toml")
    with pytest.raises(PlantParamsError, match=r"bad\.toml: not valid TOML"):
        load_plant_params(device, bad)
    short = write(tmp_path, "[[joints]]\ninertia = 1e-3\n", "short.toml")
    with pytest.raises(PlantParamsError, match=r"short\.toml: \[\[joints\]\] needs 2 entries"):
        load_plant_params(device, short)
    negative = write(tmp_path, "[revolute]\ninertia = -1.0\n", "neg.toml")
    with pytest.raises(
        PlantParamsError, match=r"neg\.toml: revolute\.inertia must be a number > 0, got -1\.0$"
    ):
        load_plant_params(device, negative)
    with pytest.raises(PlantParamsError, match="does not exist"):
        load_plant_params(device, tmp_path / "missing.toml")


def test_the_plant_section_names_the_key_the_bound_and_the_value():
    device = FakeArm()
    cases = [
        ({"hand": {"stifness": 1.0}}, r"hand\.stifness is not a known key; known: stiffness, "),
        ({"hand": {"max_force_n": -1.0}}, r"hand\.max_force_n must be a number > 0, got -1\.0$"),
        ({"hand": {"damping": [1.0, "x"]}}, r"hand\.damping\[1\] must be a number, got 'x'$"),
        ({"stops": {"frequency_hz": True}}, r"stops\.frequency_hz must be a number, got true$"),
        ({"integration": {"step_s": 2e-3}}, r"integration\.step_s 0\.002 s is too coarse"),
        ({"revolute": {"armature": 1e-6, "rotor_inertia_kgm2": 1e-6}}, r"revolute\.armature and "),
        ({"wall_push": {"axis": 2}}, r"wall_push\.axis must be a task axis index 0\.\.1, got 2$"),
        ({"bogus": {}}, r": bogus is not a known key; known: integration, stops, hand, "),
    ]
    for data, message in cases:
        with pytest.raises(PlantParamsError, match=r"^<t>: " + message.lstrip(": ")):
            plant_params_from_dict(data, device, "<t>")


def test_an_unknown_device_gets_the_default_parameters():
    device = FakeArm()
    params = load_plant_params(device)
    assert len(params.joints) == 2
    assert params.joints[0].inertia == DEFAULT_JOINT_DYNAMICS["revolute"]["inertia"]
    assert params.wall_push.axis == 1  # planar: the second axis
    assert params.hand.stiffness == (300.0, 300.0)
