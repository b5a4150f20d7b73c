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


# ---- non-finite input, joint limits, the force scale, joint names -----------------------------


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["spbs", "--joints", "inf", "0", "0"], ["--joints", "q0 = inf", "finite"]),
        (["spbs", "--joints", "0", "nan", "0"], ["--joints", "q1 = nan", "finite"]),
        (["spbs", "--joints", "0", "0", "0", "1e999", "--deg"], ["q3 = inf"]),  # overflows
        (["spbs", "--joints", "0", "0", "0", "--force", "nan", "0", "0"], ["--force", "nan"]),
        (["hiphad", "--joints", "0", "0", "0", "--force", "1", "inf", "1"], ["--force", "inf"]),
        (
            ["spbs", "--joints", "0", "0", "0", "--force", "0", "0", "1", "--at", "0", "nan", "0"],
            ["--at", "RY = nan"],
        ),
    ],
)
def test_non_finite_input_is_a_one_line_error(args, fragments):
    proc = host(*args)
    assert_one_line_error(proc, *fragments)
    assert "math domain error" not in proc.stderr and proc.stdout == ""


def test_joints_outside_their_limits_are_computed_with_a_warning():
    proc = host("spbs", "--joints", "50", "0", "0", "0.08", "--deg", "--json")
    assert proc.returncode == 0, proc.stderr
    warnings = [line for line in proc.stderr.splitlines() if line.startswith("warning: ")]
    assert len(warnings) == 2, proc.stderr
    assert "joint q0 = 0.872665 rad (50 deg) is outside its limits" in warnings[0]
    assert "[-45, 45] deg" in warnings[0]
    assert "joint q3 = 0.08 m is outside its limits [-0.05, 0.05] m" in warnings[1]
    out = json.loads(proc.stdout)  # stdout stays one JSON object
    assert out["warnings"] == [w.removeprefix("warning: ") for w in warnings]
    inside = host("spbs", "--joints", "40", "0", "0", "--deg", "--json")
    assert inside.returncode == 0 and inside.stderr == ""
    assert json.loads(inside.stdout)["warnings"] == []


def test_hiphad_torques_include_its_force_scale():
    # at 90 deg the first crank is singular: force scale 0, and so are the torques
    out = host_json("hiphad", "--joints", "90", "0", "0", "--deg", "--force", "1", "1", "1")
    assert out["force_scale"] == 0.0
    assert out["torques"] == [0.0, 0.0, 0.0]
    # at 89.5 deg the fade-out is partial: every torque is l1 cos(theta) F times the scale
    out = host_json("hiphad", "--joints", "89.5", "0", "0", "--deg", "--force", "1", "2", "3")
    scale = out["force_scale"]
    assert 0.0 < scale < 1.0
    l1 = load_device("hiphad").geometry.l1_m
    unscaled = [l1 * math.cos(q) * f for q, f in zip(out["joints"], (1, 2, 3), strict=True)]
    assert out["torques"] == pytest.approx([scale * t for t in unscaled], rel=1e-12)


def test_the_text_output_says_the_force_scale_is_applied():
    proc = host("hiphad", "--joints", "90", "0", "0", "--deg", "--force", "1", "1", "1")
    assert proc.returncode == 0, proc.stderr
    assert "force scale applied" in proc.stdout
    assert "force scale (singularity fade-out)" in proc.stdout
    assert "q0 = 1.5708 rad (90 deg) is outside its limits" in proc.stderr


def test_joints_are_named_q0_to_q3_as_in_recordings():
    from runtime.recording import RECORD_COLUMNS

    out = host_json("spbs", "--joints", "0", "0", "0", "0.01")
    assert out["joint_names"] == ["q0", "q1", "q2", "q3"]
    assert set(out["joint_names"]) <= set(RECORD_COLUMNS)
    proc = host("spbs", "--joints", "0", "0", "0", "0.01", "--force", "0", "0", "1")
    assert proc.returncode == 0, proc.stderr
    rows = [line.strip("│ ").split()[0] for line in proc.stdout.splitlines() if "rad" in line]
    assert rows[:3] == ["q0", "q1", "q2"]
    assert "q3" in proc.stdout and "q4" not in proc.stdout
    assert "torques q0, q1, q2, q3" in proc.stdout
    wrong = host("spbs", "--joints", "1", "2")
    assert "q0 rad, q1 rad, q2 rad, q3 m" in wrong.stderr


# ---- the same rules on the pure functions --------------------------------------------------------


def test_pure_functions_refuse_non_finite_values_and_report_the_loop_torques():
    from host.cli import CliError
    from host.commands.kinematics import joint_configuration, kinematics_report, limit_warnings

    spbs = load_device("spbs")
    with pytest.raises(CliError, match=r"--joints: q2 = inf is not a finite number"):
        joint_configuration(spbs, [0.0, 0.0, math.inf], deg=False)
    with pytest.raises(CliError, match=r"--joints: q0 = nan"):
        kinematics_report(spbs, (math.nan, 0.0, 0.0, 0.0))
    with pytest.raises(CliError, match=r"--force: component 2 = -inf"):
        kinematics_report(spbs, spbs.home(), force=(0.0, 0.0, -math.inf))
    assert limit_warnings(spbs, spbs.home()) == []
    assert len(limit_warnings(spbs, (1.0, -1.0, 0.0, 0.0))) == 2
    for name in available_devices():
        device = load_device(name)
        q = device.home()
        force = tuple(float(i + 1) for i in range(device.task_dim))
        report = kinematics_report(device, q, force=force)
        assert report["torques"] == pytest.approx(list(device.joint_torques(q, force)))
        assert report["force_scale"] == device.force_scale(device.condition_number(q))
