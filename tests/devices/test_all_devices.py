"""Properties every shipped device model must have, whatever its family (docs/design.md,
"Device models"): it loads from its TOML file, its analytic tip Jacobian agrees with finite
differences, counts survive a round trip, and the torque map is finite, linear and does the
virtual work of the force it renders. The registry's errors are checked here too.

Devices are discovered with ``available_devices()``, so each new TOML file is tested as it lands.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from devices import (
    DeviceError,
    DeviceModel,
    UnknownDeviceError,
    available_devices,
    load_device,
)
from devices.registry import PARAMS_DIR

DEVICES = available_devices()
CONFIGURATIONS = 6


@pytest.fixture(scope="module", params=DEVICES)
def device(request) -> DeviceModel:
    return load_device(request.param)


def configurations(device: DeviceModel, seed: int, n: int = CONFIGURATIONS) -> np.ndarray:
    return device.sample_joints(np.random.default_rng(seed), n)


def test_the_default_device_is_shipped():
    assert "spbs" in DEVICES


def test_loads_with_a_consistent_shape(device):
    assert device.name in DEVICES
    assert 1 <= device.n_joints <= 4
    assert device.task_dim in (2, 3)
    assert len(device.encoders) == len(device.actuators) == len(device.joint_limits)
    assert all(lo < hi for lo, hi in device.joint_limits)
    home = device.home()
    assert len(home) == device.n_joints
    assert device.within_joint_limits(home)
    assert all(math.isfinite(x) for x in device.tip(home))
    for act in device.actuators:
        for value in (
            act.torque_constant_nm_per_a,
            act.amplifier_gain_a_per_v,
            act.current_limit_a,
            act.torque_limit_nm,
        ):
            assert math.isfinite(value) and value > 0
        volts = act.torque_to_volts(act.torque_limit_nm)
        assert volts == pytest.approx(
            act.current_to_volts(act.torque_to_current(act.torque_limit_nm))
        )


def test_loads_from_a_file_path_too(device):
    again = load_device(PARAMS_DIR / f"{device.name}.toml")
    q = configurations(device, 0, 1)[0]
    assert again.tip(q) == pytest.approx(device.tip(q))


def test_samples_are_inside_the_limits(device):
    qs = configurations(device, 1)
    assert qs.shape == (CONFIGURATIONS, device.n_joints)
    for q in qs:
        assert device.within_joint_limits(q)


def test_forward_agrees_with_the_hot_path_tip(device):
    for q in configurations(device, 2):
        sol = device.forward(q)
        assert len(sol.tip) == device.task_dim
        assert np.allclose(sol.tip, device.tip(q), rtol=1e-12, atol=1e-12)


def test_tip_jacobian_matches_finite_differences(device):
    for q in configurations(device, 3):
        analytic = np.asarray(device.tip_jacobian(q), dtype=float)
        assert analytic.shape == (device.task_dim, device.n_joints)
        numeric = device.finite_difference_jacobian(q, step=1e-6)
        scale = max(1.0, float(np.abs(analytic).max()))
        assert np.allclose(analytic, numeric, rtol=1e-5, atol=1e-7 * scale), (q, analytic, numeric)


def test_condition_number_is_at_least_one(device):
    for q in configurations(device, 4):
        c = device.condition_number(q)
        assert c >= 1.0 - 1e-12
        assert 0.0 <= device.force_scale(c) <= 1.0


def test_counts_round_trip(device):
    rng = np.random.default_rng(5)
    for q in configurations(device, 5):
        counts = device.joints_to_counts(q)
        assert all(isinstance(c, int) for c in counts)
        back = device.counts_to_joints(counts)
        for enc, a, b in zip(device.encoders, q, back, strict=True):
            assert abs(a - b) <= 0.5 * abs(enc.units_per_count) * (1 + 1e-9)
        assert device.joints_to_counts(back) == counts
    raw = [int(c) for c in rng.integers(-40000, 40000, size=device.n_joints)]
    assert list(device.joints_to_counts(device.counts_to_joints(raw))) == raw


def test_joint_torques_are_finite_and_linear_in_the_force(device):
    rng = np.random.default_rng(6)
    for q in configurations(device, 6):
        f1 = rng.normal(scale=5.0, size=device.task_dim)
        f2 = rng.normal(scale=5.0, size=device.task_dim)
        t1 = np.array(device.joint_torques(q, tuple(f1)))
        t2 = np.array(device.joint_torques(q, tuple(f2)))
        assert t1.shape == (device.n_joints,)
        assert np.all(np.isfinite(t1))
        assert np.allclose(device.joint_torques(q, (0.0,) * device.task_dim), 0.0)
        both = np.array(device.joint_torques(q, tuple(f1 + f2)))
        assert np.allclose(both, t1 + t2, rtol=1e-9, atol=1e-12 * (1 + np.abs(both).max()))
        assert np.allclose(device.joint_torques(q, tuple(-2.0 * f1)), -2.0 * t1)


def test_torques_do_the_virtual_work_of_the_force(device):
    """tau . q_dot = F . x_dot along motions the device can make: q_dot from the device's own
    inverse kinematics, so closed-chain and redundant devices are covered. Checked where the
    force is not faded (condition number below the fade start)."""
    rng = np.random.default_rng(7)
    eps = 1e-4
    checked = 0
    for q0 in configurations(device, 7, 10):
        x = np.array(device.tip(q0))
        try:
            q = np.array(device.inverse(tuple(x)))
            resid = float(np.abs(np.array(device.tip(q)) - x).max())
            direction = rng.normal(size=device.task_dim)
            direction /= np.linalg.norm(direction)
            q_plus = np.array(device.inverse(tuple(x + eps * direction)))
            q_minus = np.array(device.inverse(tuple(x - eps * direction)))
        except DeviceError:
            continue  # this target is outside what the IK reaches; others are checked
        if device.condition_number(q) > device.condition_fade_start:
            continue
        q_dot = (q_plus - q_minus) / (2 * eps)
        force = rng.normal(scale=5.0, size=device.task_dim)
        tau = np.array(device.joint_torques(tuple(q), tuple(force)))
        power_joints = float(tau @ q_dot)
        power_tip = float(force @ direction)
        # iterative IK leaves a residual; its effect on q_dot is at most ~2 resid / eps
        tol = 1e-5 + 4.0 * resid / eps
        assert power_joints == pytest.approx(power_tip, abs=tol * float(np.linalg.norm(force)))
        checked += 1
    assert checked >= 3, f"{device.name}: only {checked} configurations could be checked"


# ---- the registry's errors -------------------------------------------------------------------


def test_unknown_device_lists_the_shipped_devices():
    with pytest.raises(UnknownDeviceError) as info:
        load_device("no_such_device")
    message = str(info.value)
    assert "no_such_device" in message
    for name in DEVICES:
        assert name in message
    assert isinstance(info.value, DeviceError)


def test_missing_parameter_file_is_an_unknown_device(tmp_path):
    with pytest.raises(UnknownDeviceError, match="does not exist"):
        load_device(tmp_path / "absent.toml")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("family = 'spbs'\n[[joints]\n", "not valid TOML"),
        ("family = 'warp_drive'\n", "unknown device family 'warp_drive'; known families: "),
        ("family = 'spbs'\nname = 'broken'\n", r"joints is missing \(required\)"),
        ("", "no 'family' key; known families: hiphad, null, pantograph, planar3, spbs"),
    ],
    ids=["syntax", "family", "missing-joints", "empty"],
)
def test_a_bad_toml_file_is_a_device_error(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(DeviceError, match=message) as info:
        load_device(path)
    assert str(info.value).startswith(f"{path}: ")


def test_a_loaded_model_is_named_after_its_file(tmp_path):
    for name in DEVICES:
        path = tmp_path / f"my_{name}.toml"
        path.write_text((PARAMS_DIR / f"{name}.toml").read_text().replace('name = "spbs"\n', ""))
        device = load_device(path)
        assert device.name == f"my_{name}" == device.params["name"]
