"""Pluggable device families (devices/registry.py): a class registered at run time, one
loaded from the ``hapticnet.devices`` entry-point group (a fake ``entry_points``, then a real
installed distribution on PYTHONPATH through the command line), and a broken entry point as a
one-line DeviceError naming it."""

from __future__ import annotations

import importlib.metadata
import os
import subprocess
import sys
from pathlib import Path

import pytest

import devices
import devices.registry as registry
from devices import DeviceError, known_families, load_device, register_family
from tests.devices.fake_family import PARAMS_TOML, NotAFamily, XYStage

REPO = Path(__file__).resolve().parents[2]
FAKE_MODULE = "tests.devices.fake_family"


@pytest.fixture(autouse=True)
def clean_registry(monkeypatch):
    """Each test starts with no registered families and leaves none behind."""
    monkeypatch.setattr(registry, "REGISTRY", registry.REGISTRY.fresh())


def params_file(tmp_path: Path, family: str, name: str = "stage") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(PARAMS_TOML.format(family=family))
    return path


def fake_entry_points(monkeypatch, *entries: tuple[str, str]) -> list[str]:
    """Replace importlib.metadata.entry_points with one that knows ``entries`` (name, value)
    in the hapticnet.devices group; returns the list of groups asked for."""
    asked: list[str] = []
    eps = [
        importlib.metadata.EntryPoint(name=n, value=v, group=registry.ENTRY_POINT_GROUP)
        for n, v in entries
    ]

    def entry_points(**kwargs):
        asked.append(kwargs.get("group"))
        return importlib.metadata.EntryPoints([ep for ep in eps if ep.group == kwargs.get("group")])

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    return asked


def test_the_registry_is_exported():
    for name in ("register_family", "known_families", "family_class", "ENTRY_POINT_GROUP"):
        assert name in devices.__all__
    assert devices.ENTRY_POINT_GROUP == "hapticnet.devices"


def test_a_family_registered_at_run_time_loads_from_a_file(tmp_path):
    path = params_file(tmp_path, "xy_stage")
    with pytest.raises(DeviceError, match="unknown device family 'xy_stage'"):
        load_device(path)
    register_family("xy_stage", XYStage)
    assert "xy_stage" in known_families()
    device = load_device(path)
    assert isinstance(device, XYStage)
    assert device.name == "stage" and device.source == str(path)
    assert device.tip((0.01, -0.02)) == (0.01, -0.02)
    assert device.joint_limits == ((-0.1, 0.1), (-0.1, 0.1))


def test_registering_checks_the_class_and_the_name():
    register_family("xy_stage", XYStage)
    register_family("xy_stage", XYStage)  # the same again: fine
    with pytest.raises(DeviceError, match="has no from_params"):
        register_family("other", NotAFamily)
    with pytest.raises(DeviceError, match="'spbs' is already known; pass replace=True"):
        register_family("spbs", XYStage)
    with pytest.raises(DeviceError, match="'xy_stage' is already known"):
        register_family("xy_stage", type("Other", (XYStage,), {}))
    with pytest.raises(DeviceError, match="non-empty word"):
        register_family(" ", XYStage)
    register_family("spbs", XYStage, replace=True)
    assert registry.family_class("spbs") is XYStage


def test_a_family_from_an_entry_point_is_loaded_when_a_file_names_it(tmp_path, monkeypatch):
    asked = fake_entry_points(monkeypatch, ("xy_stage", f"{FAKE_MODULE}:XYStage"))
    assert "xy_stage" in known_families()
    device = load_device(params_file(tmp_path, "xy_stage"))
    assert isinstance(device, XYStage)
    assert set(asked) == {"hapticnet.devices"}
    # shipped families never look at entry points
    asked.clear()
    load_device("spbs")
    assert asked == []
    # once loaded it is registered: no second look-up
    asked.clear()
    load_device(params_file(tmp_path, "xy_stage", "again"))
    assert asked == []


@pytest.mark.parametrize(
    ("value", "fragments"),
    [
        ("no_such_module_xyz:Stage", ["ModuleNotFoundError", "no_such_module_xyz"]),
        (f"{FAKE_MODULE}:NoSuchClass", ["AttributeError"]),
        (f"{FAKE_MODULE}:NotAFamily", ["has no from_params"]),
    ],
    ids=["no-module", "no-class", "no-from_params"],
)
def test_a_broken_entry_point_is_one_line_naming_it(tmp_path, monkeypatch, value, fragments):
    fake_entry_points(monkeypatch, ("broken_stage", value))
    path = params_file(tmp_path, "broken_stage")
    with pytest.raises(DeviceError) as info:
        load_device(path)
    message = str(info.value)
    assert message.startswith(f"{path}: device family 'broken_stage': entry point broken_stage")
    assert repr(value) in message and "hapticnet.devices" in message
    for fragment in fragments:
        assert fragment in message
    assert "\n" not in message


# ---- through the command line, with a real installed distribution ---------------------------


def fake_distribution(root: Path, value: str) -> Path:
    """A distribution 'fake-stage' on ``root`` (put on PYTHONPATH) whose entry point in the
    hapticnet.devices group is ``xy_stage = value``."""
    info = root / "fake_stage-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-stage\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[hapticnet.devices]\nxy_stage = {value}\n")
    return root


def run_kinematics(tmp_path: Path, value: str) -> subprocess.CompletedProcess[str]:
    site = fake_distribution(tmp_path / "site", value)
    path = params_file(tmp_path, "xy_stage")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), str(REPO), env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, "-m", "host", "kinematics", str(path), "--joints", "0.01", "0.02",
         "--force", "1", "0", "--json"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip


@pytest.mark.integration
def test_an_installed_family_works_through_the_command_line(tmp_path):
    import json

    proc = run_kinematics(tmp_path, f"{FAKE_MODULE}:XYStage")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["device"] == "stage" and out["tip"] == [0.01, 0.02]
    assert out["torques"] == [1.0, 0.0]


@pytest.mark.integration
def test_a_broken_installed_family_is_one_line_exit_2(tmp_path):
    proc = run_kinematics(tmp_path, "no_such_module_xyz:Stage")
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "entry point xy_stage = 'no_such_module_xyz:Stage' of package fake-stage" in lines[0]
    assert "ModuleNotFoundError" in lines[0]
