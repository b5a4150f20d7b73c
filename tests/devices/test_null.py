"""The null device (devices/null.py): identity kinematics on four linear joints, the first
three of which are the tip; what ``bench loop``'s null row runs with the null scene."""

from __future__ import annotations

import math

import numpy as np
import pytest

from das_emulator.board import Board
from devices import DeviceError, NoValidSolutionError, family_class, known_families, load_device
from devices.null import NullDevice
from devices.registry import PARAMS_DIR
from host.controller import Controller
from host.cycle import Sample
from host.rendering.scene import as_scene


@pytest.fixture(scope="module")
def null() -> NullDevice:
    return load_device("null")


def test_it_is_a_shipped_family_with_four_linear_joints(null):
    assert "null" in known_families() and family_class("null") is NullDevice
    assert isinstance(null, NullDevice) and null.name == "null"
    assert (null.n_joints, null.task_dim) == (4, 3)
    assert all(enc.metres_per_turn is not None for enc in null.encoders)
    assert "plant" in null.params  # the emulator can run it


def test_the_tip_is_the_first_three_joints(null):
    q = (0.01, -0.02, 0.03, 0.04)
    assert null.tip(q) == (0.01, -0.02, 0.03)
    assert null.forward(q).tip == (0.01, -0.02, 0.03)
    assert null.forward(q).candidates == ((0.01, -0.02, 0.03),)


def test_the_jacobian_is_identity_beside_a_zero_column(null):
    q = null.home()
    j = null.tip_jacobian(q)
    assert j.shape == (3, 4)
    assert np.array_equal(j, np.hstack([np.eye(3), np.zeros((3, 1))]))
    j[0, 0] = 5.0  # a copy: the next call is unchanged
    assert null.tip_jacobian(q)[0, 0] == 1.0
    assert null.condition_number(q) == 1.0 == pytest.approx(np.linalg.cond(null.tip_jacobian(q)))
    assert null.force_scale(null.condition_number(q)) == 1.0


def test_the_torque_map_is_the_force_itself(null):
    assert null.joint_torques(null.home(), (1.0, -2.0, 3.0)) == (1.0, -2.0, 3.0, 0.0)


def test_inverse_kinematics_and_its_limits(null):
    assert null.inverse((0.01, 0.02, -0.03)) == (0.01, 0.02, -0.03, 0.0)
    with pytest.raises(NoValidSolutionError, match="outside the joint limits"):
        null.inverse((0.5, 0.0, 0.0))
    with pytest.raises(NoValidSolutionError, match="3 coordinates"):
        null.inverse((0.0, 0.0))


def test_counts_to_the_tip(null):
    q = (0.01, -0.02, 0.03, 0.0)
    counts = null.joints_to_counts(q)
    back = null.tip(null.counts_to_joints(counts))
    step = abs(null.encoders[0].units_per_count)
    assert all(abs(a - b) <= step for a, b in zip(back, q[:3], strict=True))


def test_a_revolute_joint_is_refused_naming_the_key(tmp_path):
    text = (PARAMS_DIR / "null.toml").read_text()
    path = tmp_path / "null_revolute.toml"
    path.write_text(text.replace("metres_per_turn = 0.031415926535897934\n", "", 1))
    with pytest.raises(DeviceError, match=r"null_revolute\.toml: joints\[0\]\.metres_per_turn"):
        load_device(path)


def test_an_unknown_key_is_refused(tmp_path):
    path = tmp_path / "null_extra.toml"
    path.write_text("geometry_m = 1.0\n" + (PARAMS_DIR / "null.toml").read_text())
    with pytest.raises(DeviceError, match="geometry_m is not a known key"):
        load_device(path)


def test_the_null_scene_commands_zero_and_the_loop_still_senses(null):
    scene = as_scene([], 3)  # no effect: free space
    controller = Controller(null, scene)
    counts = null.joints_to_counts((0.01, 0.0, -0.01, 0.0))
    for i in range(3):
        volts = controller.cycle(Sample(counts, 0.001 * i)).volts
        assert all(v == 0.0 for v in volts)
    assert controller.last_fault is None and controller.faulted_cycles == 0
    assert controller.tip == pytest.approx((0.01, 0.0, -0.01), abs=2e-5)
    assert all(math.isfinite(v) for v in controller.velocity)


def test_the_emulated_box_drives_it():
    board = Board("null", "wall-push", start_s=0.0)
    board.apply_volts((0.0, 0.0, 0.0, 0.0), 0.0)
    for k in range(1, 1501):  # 1.5 s: dwell, then most of the approach toward the wall
        board.advance(k * 1e-3)
    assert len(board.read_counts()) == 4
    assert board.tip()[2] > 0.005  # the hand pushed along z
    assert board.device.within_joint_limits(board.joint_positions)
