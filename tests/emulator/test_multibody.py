"""The multibody plant (MuJoCo) in general, and the Pantograph, planar 3R and null device
models: independence from the host's kinematics, loop closure, energy, the step grid, the
keep-up rule, the model command. The SPBS, HIPHAD and twin pantograph have their own files."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from das_emulator.board import Board
from das_emulator.plant.closure import assemble, tip_jacobian
from das_emulator.plant.kinds import make_plant, resolve_plant_kind
from das_emulator.plant.mechanism import Plant
from das_emulator.plant.models import (
    NoMultibodyModelError,
    build_model,
    build_spec,
    register_plant_model,
)
from das_emulator.plant.multibody import MultibodyPlant
from das_emulator.plant.operator import IdleOperator, make_operator
from das_emulator.plant.params import load_plant_params
from devices.base import DeviceError
from devices.registry import load_device

ROOT = Path(__file__).resolve().parents[2]

#: Both sides compute exact kinematics of the same ideal geometry (the host in closed form,
#: MuJoCo by composing body frames with the passive joints solved to 1e-10 m): the tip may
#: differ by rounding and the closure residual only. The Jacobians differ by the residual's
#: effect and the pseudo-inverse's rounding, ~1e-9; 1e-6 leaves room and still catches any
#: wrong sign, length or axis (those give errors of the order of a link length).
TIP_TOL_M = 1e-8
JAC_TOL = 1e-6


def _plant(name, operator=None, **kw):
    device = load_device(name)
    return MultibodyPlant(device, load_plant_params(device), operator, **kw)


def _in_pantograph_rectangle(device, tip) -> bool:
    ws = device.params["workspace_mm"]
    x, y = tip[0] * 1e3, tip[1] * 1e3
    return ws["x_left"] <= x <= ws["x_right"] and ws["y_bottom"] <= y <= ws["y_top"]


REACHABLE = {
    "pantograph": _in_pantograph_rectangle,  # the mechanically limited rectangle
    "planar3": lambda device, tip: True,  # serial: every configuration in the limits
    "null": lambda device, tip: True,
}


@pytest.mark.parametrize("name", sorted(REACHABLE))
def test_host_kinematics_agree_with_mujoco(name):
    plant = _plant(name)
    device, m, d = plant.device, plant.model, plant.data
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip")
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 200:
        q = [rng.uniform(lo, hi) for lo, hi in device.joint_limits]
        try:
            tip = device.tip(q)
        except DeviceError:  # the linkage does not close there: not a configuration
            continue
        if not REACHABLE[name](device, tip):
            continue
        d.qpos[:] = plant.home_qpos
        assemble(m, d, plant.loops, q, steps=40)
        assert np.array(plant.tip()) == pytest.approx(np.array(tip), abs=TIP_TOL_M)
        jp, jr = tip_jacobian(m, d, plant.loops, site)
        rows = [jr[2] if a == "rz" else jp["xyz".index(a)] for a in plant.spec.task_axes]
        np.testing.assert_allclose(rows, device.tip_jacobian(q), atol=JAC_TOL)
        checked += 1


def test_a_wrong_link_length_is_seen(tmp_path):
    """The check can fail: a model built from a file whose a2 differs by 1 mm disagrees."""
    device = load_device("pantograph")
    text = (ROOT / "devices" / "params" / "pantograph.toml").read_text()
    assert "links_mm = [63.0, 75.0, 75.0" in text
    path = tmp_path / "pantograph_wrong.toml"
    path.write_text(text.replace("links_mm = [63.0, 75.0, 75.0", "links_mm = [63.0, 76.0, 75.0"))
    wrong = load_device(path)
    plant = MultibodyPlant(wrong, load_plant_params(wrong), initial_joints=device.home())
    assert (
        max(abs(a - b) for a, b in zip(plant.tip(), device.tip(device.home()), strict=True)) > 3e-4
    )


@pytest.mark.parametrize("name", ["pantograph", "planar3"])
def test_loops_stay_closed_with_every_motor_at_its_limit(name):
    plant = _plant(name, start_s=0.0)
    limits = [a.torque_limit_nm for a in plant.device.actuators]
    rng = np.random.default_rng(3)
    worst = 0.0
    for k in range(1, 10_001):  # 10 s on a 1 ms grid
        if k % 500 == 1:
            plant.set_joint_torques(
                [lim * s for lim, s in zip(limits, rng.choice([-1, 1], len(limits)), strict=True)]
            )
        plant.advance(k * 1e-3)
        if k % 10 == 0:
            worst = max(worst, plant.closure_error_m())
    assert worst < 1e-4
    for q, (lo, hi) in zip(plant.joint_positions, plant.device.joint_limits, strict=True):
        assert lo - 0.05 < q < hi + 0.05  # the stops hold


def test_pantograph_loop_stays_closed_under_the_wall_push_operator():
    device = load_device("pantograph")
    params = load_plant_params(device)
    plant = MultibodyPlant(
        device, params, make_operator("wall-push", 2, params.wall_push), start_s=0.0
    )
    worst = 0.0
    for k in range(1, 10_001):
        plant.advance(k * 1e-3)
        if k % 10 == 0:
            worst = max(worst, plant.closure_error_m())
    assert worst < 1e-4
    assert plant.hand_force != (0.0, 0.0)


@pytest.mark.parametrize(
    ("name", "velocities"),
    [("pantograph", (0.1, 0.1)), ("planar3", (0.1, 0.1, -0.1)), ("null", (0.01,) * 4)],
)
def test_energy_is_kept_without_current_hand_or_friction(name, velocities):
    """Velocities chosen so that no joint reaches a stop within the 5 s (a stop dissipates;
    the pantograph's tip, sideways, stays off its workspace frame)."""
    plant = _plant(name, initial_velocities=velocities, start_s=0.0)
    plant.model.dof_damping[:] = 0.0
    plant.model.dof_frictionloss[:] = 0.0
    e0 = plant.energy_j()
    assert e0 > 0.0
    energies = []
    for k in range(1, 5001):  # 5 s
        plant.advance(k * 1e-3)
        energies.append(plant.energy_j())
    assert max(abs(e / e0 - 1.0) for e in energies) < 0.01


def test_friction_takes_energy_out():
    plant = _plant("planar3", initial_velocities=(0.3, 0.2, -0.3), start_s=0.0)
    e0 = plant.energy_j()
    plant.advance(1.0)
    assert plant.energy_j() < 0.5 * e0


def test_the_trajectory_does_not_depend_on_how_often_the_plant_is_advanced():
    coarse = _plant("pantograph", start_s=0.0)
    fine = _plant("pantograph", start_s=0.0)
    for p in (coarse, fine):
        p.set_joint_torques((0.01, -0.01))
    for k in range(1, 101):
        fine.advance(k * 1.3e-3)
    coarse.advance(0.13)
    assert fine.steps == coarse.steps
    assert fine.joint_positions == pytest.approx(coarse.joint_positions, abs=1e-12)


def test_a_long_gap_is_skipped_and_counted():
    plant = _plant("planar3", start_s=0.0)
    plant.advance(1.0)
    counters = plant.counters()
    assert counters["skipped_s"] == pytest.approx(1.0 - plant.params.integration.max_catch_up_s)
    assert counters["steps"] == round(plant.params.integration.max_catch_up_s / plant.step_s)


def test_a_plant_that_cannot_keep_up_coarsens_its_step_and_counts_it(monkeypatch):
    import das_emulator.plant.multibody as multibody

    monkeypatch.setattr(multibody, "LOAD_LIMIT", 0.0)  # every advance costs "too much"
    plant = _plant("planar3", start_s=0.0, keep_up=True)
    for k in range(1, 6):
        plant.advance(k * 0.01)
    counters = plant.counters()
    assert counters["step_s"] == pytest.approx(multibody.MAX_STEP_S)
    assert counters["coarse_steps"] > 0
    assert plant.elapsed_s == pytest.approx(0.05, abs=multibody.MAX_STEP_S)


def test_the_hand_pulls_the_tip_with_mujocos_tip():
    device = load_device("planar3")
    params = load_plant_params(device)
    plant = MultibodyPlant(device, params, make_operator("hold", 2, params.wall_push), start_s=0.0)
    start = plant.tip()
    plant.set_joint_torques((0.05, 0.0, 0.0))
    plant.advance(2.0)
    moved = np.subtract(start, plant.tip())
    k = params.hand.stiffness[0]
    # at rest the hand's force is k times the displacement, with MuJoCo's own tip
    assert np.array(plant.hand_force) == pytest.approx(k * moved, abs=0.02)
    assert np.linalg.norm(moved) > 1e-4


def test_build_model_is_public_and_has_a_tip_site():
    m = build_model("pantograph")
    assert isinstance(m, mujoco.MjModel)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip") >= 0
    assert m.neq == 1


def test_a_family_without_a_model_runs_on_the_simple_plant(tmp_path, monkeypatch):
    import devices.registry as registry
    from devices.planar3 import Planar3R

    monkeypatch.setattr(registry, "REGISTRY", registry.REGISTRY.fresh())
    registry.register_family("my_arm", Planar3R)
    text = (ROOT / "devices" / "params" / "planar3.toml").read_text()
    path = tmp_path / "my_arm.toml"
    path.write_text(text.replace('family = "planar3"', 'family = "my_arm"'))
    device = load_device(path)
    assert resolve_plant_kind("auto", device) == "simple"
    with pytest.raises(NoMultibodyModelError, match="--plant simple"):
        build_spec(device)
    plant = make_plant("auto", device, load_plant_params(device))
    assert isinstance(plant, Plant)
    with pytest.raises(NoMultibodyModelError):
        make_plant("mujoco", device, load_plant_params(device))


def test_a_user_registers_a_model_for_a_family(monkeypatch):
    import das_emulator.plant.models as models

    device = load_device("planar3")
    monkeypatch.setattr(models, "REGISTRY", models.REGISTRY.fresh(builtins={}))
    with pytest.raises(NoMultibodyModelError):
        build_spec(device)
    from das_emulator.plant.models import planar3

    register_plant_model("planar3", planar3.build)
    assert isinstance(make_plant("auto", device, load_plant_params(device)), MultibodyPlant)


def test_the_board_runs_the_multibody_plant_by_default():
    board = Board("pantograph", "idle", start_s=0.0)
    assert isinstance(board.plant, MultibodyPlant)
    assert set(board.plant_counters()) == {"steps", "coarse_steps", "skipped_s", "step_s"}
    simple = Board("pantograph", "idle", start_s=0.0, plant="simple")
    assert isinstance(simple.plant, Plant)


def test_unknown_plant_kind_is_refused():
    from protocol.errors import ConfigurationError

    with pytest.raises(ConfigurationError, match="unknown plant"):
        Board("pantograph", "idle", plant="bullet")


def test_idle_plant_holds_still():
    plant = _plant("pantograph", IdleOperator(), start_s=0.0)
    q0 = plant.joint_positions
    plant.advance(0.5)
    assert plant.joint_positions == pytest.approx(q0, abs=1e-9)
    assert all(math.isfinite(x) for x in plant.tip())


def _run(*args, env=None, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "das_emulator", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
        env={**os.environ, **(env or {})},
    )


def test_model_command_prints_the_model_and_writes_its_mjcf(tmp_path):
    xml = tmp_path / "pantograph.xml"
    done = _run("model", "pantograph", "--xml", str(xml))
    assert done.returncode == 0, done.stderr
    assert "1 loop closures" in done.stdout and "tip at home: MuJoCo -0.0125, 0.08" in done.stdout
    assert mujoco.MjModel.from_xml_path(str(xml)).neq == 1


def test_model_command_renders_a_png_or_says_why_not(tmp_path):
    png = tmp_path / "planar3.png"
    done = _run("model", "planar3", "--png", str(png))
    if done.returncode == 0:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    else:
        assert done.returncode == 1
        assert "cannot render: no OpenGL" in done.stderr


def test_model_command_refuses_an_unknown_device():
    done = _run("model", "no_such_device")
    assert done.returncode == 2
    assert "no_such_device" in done.stderr
    assert "Traceback" not in done.stderr
