"""``python -m host kinematics`` run as a real subprocess: Table 1 of the SPBS paper through the
command line, every shipped device at home, and the error paths (exit 2, one line, no
traceback)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from devices import available_devices, load_device

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[1]

# Table 1 of the SPBS paper (section 2.3)
TABLE1_ARGS = [
    "spbs",
    "--joints", "40.39", "8.42", "9.43", "--deg",
    "--force", "0", "-813.981", "0",
    "--at", "0.0748", "0.0250", "-0.00797",
]  # fmt: skip
TABLE1_W_NM = (-6.49, 0.0, -60.88)
TABLE1_TAU_NM = (-33.636, 1.813, 44.873)
TABLE1_J = [[1.208, 1.028, 1.000], [2.152, -1.025, -0.224], [0.673, 0.810, -0.597]]


def host(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "host", "kinematics", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )


def host_json(*args: str) -> dict:
    proc = host(*args, "--json")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_table1_through_the_command_line():
    out = host_json(*TABLE1_ARGS)
    assert out["joints"] == pytest.approx(
        [math.radians(40.39), math.radians(8.42), math.radians(9.43), 0.0]
    )
    assert [[round(x, 3) for x in row] for row in out["jacobian"]] == TABLE1_J
    for got, want in zip(out["wrench"], TABLE1_W_NM, strict=True):
        assert got == pytest.approx(want, rel=0.005, abs=1e-9)
    assert len(out["torques"]) == 4  # three actuators and the handle's prismatic axis
    for got, want in zip(out["torques"][:3], TABLE1_TAU_NM, strict=True):
        assert got == pytest.approx(want, rel=0.005)
    assert out["condition_number"] == pytest.approx(2.55, abs=0.01)
    assert out["force_scale"] == 1.0
    rotation = out["rotation"]
    assert len(rotation) == 3 and all(len(row) == 3 for row in rotation)
    assert len(out["candidates"]) == 8
    assert rotation in out["candidates"]
    assert math.hypot(*out["tip"]) == pytest.approx(0.35)


def test_prismatic_joint_is_metres_even_with_deg():
    out = host_json("spbs", "--joints", "0", "0", "0", "0.02", "--deg")
    assert out["joints"] == [0.0, 0.0, 0.0, 0.02]
    assert out["tip"] == pytest.approx([0.37, 0.0, 0.0], abs=1e-12)
    assert "torques" not in out


def test_force_at_the_tip_without_at():
    out = host_json("spbs", "--joints", "0", "0", "0", "--force", "0", "0", "1")
    # at home the tip is (0.35, 0, 0): w = r x F = (0, -0.35, 0)
    assert out["wrench"] == pytest.approx([0.0, -0.35, 0.0], abs=1e-12)
    assert out["torques"][3] == pytest.approx(0.0, abs=1e-12)  # F is across the handle


@pytest.mark.parametrize("name", available_devices())
def test_every_device_at_home(name):
    device = load_device(name)
    home = [repr(float(x)) for x in device.home()]
    force = ["1"] * device.task_dim
    out = host_json(name, "--joints", *home, "--force", *force)
    assert len(out["tip"]) == device.task_dim
    assert len(out["torques"]) == device.n_joints
    assert out["tip"] == pytest.approx(list(device.tip(device.home())))
    assert all(math.isfinite(t) for t in out["torques"])


def test_readable_table_without_json():
    proc = host(*TABLE1_ARGS)
    assert proc.returncode == 0, proc.stderr
    assert "Jacobian" in proc.stdout
    assert "+1.20831" in proc.stdout


def assert_one_line_error(proc: subprocess.CompletedProcess, *fragments: str) -> None:
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ")
    for fragment in fragments:
        assert fragment in lines[0]


def test_wrong_number_of_joints():
    assert_one_line_error(host("spbs", "--joints", "1", "2"), "3 to 4 joint values", "got 2")


def test_unknown_device_lists_the_shipped_ones():
    proc = host("no_such_device", "--joints", "0")
    assert_one_line_error(proc, "no_such_device", *available_devices())


def test_no_forward_kinematics_solution():
    proc = host("spbs", "--joints", "34.4", "0", "-34.4", "--deg")
    assert_one_line_error(proc, "v1x > 0, v2x > 0, v3x > 0, v1z < 0")


def test_force_with_the_wrong_number_of_components():
    proc = host("spbs", "--joints", "0", "0", "0", "--force", "1", "2")
    assert_one_line_error(proc, "--force takes 3 components")


def test_at_without_a_lever_arm_or_without_force():
    assert_one_line_error(host("spbs", "--joints", "0", "0", "0", "--at", "0", "0", "0"), "--at")
    plain = [n for n in available_devices() if not hasattr(load_device(n), "torques_for_force_at")]
    if not plain:
        pytest.skip("every shipped device has a lever arm")
    device = load_device(plain[0])
    home = [repr(float(x)) for x in device.home()]
    proc = host(
        plain[0], "--joints", *home, "--force", *["1"] * device.task_dim, "--at", "0", "0", "0"
    )
    assert_one_line_error(proc, "no lever arm")
