"""Every example in ``examples/`` runs as a user runs it: a real emulator subprocess, the
example as a script with ``--das HOST:PORT --duration S``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from host.testing import EmulatorProcess

pytestmark = pytest.mark.integration

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run_example(name: str, emu: EmulatorProcess, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(EXAMPLES / name), "--das", emu.das, "--mgmt-port",
         str(emu.mgmt_port), *args],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip


def test_every_example_is_tested_here():
    scripts = {p.name for p in EXAMPLES.glob("*.py") if not p.name.startswith("_")}
    assert scripts == {
        "custom_effect.py",
        "own_loop.py",
        "sdk_loop.py",
        "device_models.py",
        "custom_device.py",
        "teleoperation.py",
    }


def test_teleoperation_drives_the_slave_into_the_hole_with_the_users_gains():
    with EmulatorProcess(["--device", "twin_pantograph", "--operator", "path:insertion"]) as emu:
        r = run_example("teleoperation.py", emu, "--duration", "8")
    assert r.returncode == 0, r.stderr
    assert "completed" in r.stdout and "contact:" in r.stdout and "free:" in r.stdout
    largest = float(r.stdout.split("largest environment force")[1].split()[0])
    assert largest > 0.5  # the hand pushed the block onto the entrance and the back wall


def test_custom_effect_snaps_the_tool_on_the_operators_path():
    with EmulatorProcess(["--operator", "wall-push"]) as emu:
        r = run_example("custom_effect.py", emu, "--duration", "2.5")
    assert r.returncode == 0, r.stderr
    assert "completed" in r.stdout and "'snap'" in r.stdout
    force = float(r.stdout.split("largest force")[1].split()[0])
    assert force > 0.1  # the snap point (or the wall behind it) pushed back


def test_sdk_loop_holds_the_tool_through_the_background_servo():
    with EmulatorProcess(["--operator", "hold"]) as emu:
        r = run_example("sdk_loop.py", emu, "--duration", "2")
    assert r.returncode == 0, r.stderr
    assert "holding the tool" in r.stdout and "loop steps, servo at" in r.stdout


def test_own_loop_holds_the_tool_with_a_spring_it_computes_itself():
    with EmulatorProcess(["--operator", "wall-push"]) as emu:
        r = run_example("own_loop.py", emu, "--duration", "2.5")
    assert r.returncode == 0, r.stderr
    steps = int(r.stdout.split()[0])
    largest = float(r.stdout.split("component")[1].split()[0])
    assert steps > 500 and largest > 0.1  # the operator pulled, the spring held


def test_device_models_prints_every_device_and_the_live_one():
    with EmulatorProcess(["--operator", "idle"]) as emu:
        r = run_example("device_models.py", emu, "--duration", "0.2")
    assert r.returncode == 0, r.stderr
    for name in ("spbs", "pantograph", "twin_pantograph", "hiphad", "planar3"):
        assert f"{name} " in r.stdout
    assert "live, from the box" in r.stdout and "cond(J)" in r.stdout


def test_custom_device_runs_against_a_box_of_the_same_file():
    device = str(EXAMPLES / "custom_device.toml")
    with EmulatorProcess(["--operator", "wall-push", "--device", device]) as emu:
        r = run_example("custom_device.py", emu, "--duration", "2.5")
    assert r.returncode == 0, r.stderr
    assert "spbs-short: handle 0.3 m" in r.stdout and "completed" in r.stdout
    with EmulatorProcess(["--operator", "idle"]) as emu:  # a stock SPBS box: refused
        refused = run_example("custom_device.py", emu, "--duration", "0.5")
    assert refused.returncode != 0 and "spbs-short" in refused.stderr
