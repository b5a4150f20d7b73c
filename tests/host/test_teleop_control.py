"""The planar-environment paper's controllers as pure cores: Lawrence's channels per axis
(``host.control.lawrence``), interface control (``host.control.interface``) and the
teleoperation file (``host.control.teleop``)."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest

from devices import load_device
from devices.base import DeviceError
from host.control.interface import TargetDynamics, interface_wrench
from host.control.lawrence import (
    AxisGains,
    Compensator,
    LawrenceAxis,
    four_channel,
    two_channel,
)
from host.control.teleop import (
    CONTROLLERS,
    LAW_COLUMNS,
    TELEOP_FILE,
    ControlLaw,
    check_controller,
    check_law,
    load_teleop_params,
    make_law,
)
from host.rendering.errors import SceneError
from host.rendering.scene import FunctionScene, load_scene
from protocol.errors import ConfigurationError, HapticError

FULL = AxisGains(
    cm=Compensator(3.0, 30.0),
    cs=Compensator(5.0, 50.0),
    c1=Compensator(7.0, 70.0),
    c4=Compensator(-11.0, -110.0),
    c2=0.7,
    c3=0.9,
)

# which side each channel acts on, and the input it reads: (side, input index) with inputs
# (v_m, v_s, f_h, f_e)
CHANNELS = {
    "cm": ("master", 0),
    "c4": ("master", 1),
    "c2": ("master", 3),
    "cs": ("slave", 1),
    "c1": ("slave", 0),
    "c3": ("slave", 2),
}


def _zeroed(gains: AxisGains, channel: str) -> AxisGains:
    zero = 0.0 if channel in ("c2", "c3") else Compensator()
    return dataclasses.replace(gains, **{channel: zero})


def _run(gains: AxisGains, inputs: list[tuple[float, float, float, float]], dt=0.002):
    axis = LawrenceAxis(gains)
    return [axis.update(*x, dt) for x in inputs]


def _random_inputs(seed: int, n: int = 50) -> list[tuple[float, float, float, float]]:
    rng = random.Random(seed)
    return [tuple(rng.uniform(-1.0, 1.0) for _ in range(4)) for _ in range(n)]


@pytest.mark.parametrize("channel", list(CHANNELS))
def test_a_channel_with_zero_gain_has_no_effect(channel: str) -> None:
    """With the channel zeroed, changing the one input it reads changes nothing; with its
    gain, the same change does move that side's force (so the test can fail)."""
    side, index = CHANNELS[channel]
    base = _random_inputs(1)
    changed = [tuple(v + (3.0 if i == index else 0.0) for i, v in enumerate(x)) for x in base]
    zeroed = _zeroed(FULL, channel)
    a = [getattr(f, side) for f in _run(zeroed, base)]
    b = [getattr(f, side) for f in _run(zeroed, changed)]
    assert a == b
    a = [getattr(f, side) for f in _run(FULL, base)]
    b = [getattr(f, side) for f in _run(FULL, changed)]
    assert max(abs(x - y) for x, y in zip(a, b, strict=True)) > 0.1


def test_the_channels_are_lawrences_equations_discretised_by_backward_euler() -> None:
    inputs = _random_inputs(2, 20)
    dt = 0.002
    got = _run(FULL, inputs, dt)
    integral = np.cumsum([[x[0] * dt, x[1] * dt] for x in inputs], axis=0)
    for (v_m, v_s, f_h, f_e), (i_m, i_s), out in zip(inputs, integral, got, strict=True):
        master = -(3.0 * v_m + 30.0 * i_m) - (-11.0 * v_s - 110.0 * i_s) - 0.7 * f_e
        slave = -(5.0 * v_s + 50.0 * i_s) + (7.0 * v_m + 70.0 * i_m) + 0.9 * f_h
        assert out.master == pytest.approx(master, abs=1e-12)
        assert out.slave == pytest.approx(slave, abs=1e-12)


def test_two_channel_feeds_the_environment_force_back_and_couples_the_slave() -> None:
    """Experiment (a): the master feels -f_e and nothing else; the slave is pulled to the
    master by C_s acting on v_m - v_s (a spring k and damper b on the position error)."""
    gains = two_channel(Compensator(40.0, 400.0))
    axis = LawrenceAxis(gains)
    dt = 0.002
    x_m = x_s = 0.0
    for k in range(100):
        v_m, v_s = 0.05, 0.01 * math.sin(k / 10)
        x_m += dt * v_m
        x_s += dt * v_s
        out = axis.update(v_m, v_s, 1.5, -0.3, dt)
        assert out.master == pytest.approx(0.3)
        assert out.slave == pytest.approx(40.0 * (v_m - v_s) + 400.0 * (x_m - x_s))


def test_four_channel_is_transparent_in_its_force_channels_and_adds_adaptive_damping() -> None:
    c = Compensator(20.0, 100.0)
    gains = four_channel(c, adaptive_master=5.0, adaptive_slave=2.0)
    assert gains.c4 == Compensator(-20.0, -100.0) and gains.c1 == c and gains.cs == c
    assert (gains.c2, gains.c3) == (1.0, 1.0)
    axis = LawrenceAxis(gains)
    out = axis.update(0.1, 0.04, 2.0, -1.5, 0.002)
    d_i = 0.002 * (0.1 - 0.04)
    b_m, b_s = 5.0 * 1.5, 2.0 * 1.5
    assert out.master == pytest.approx(-(20.0 * 0.06 + 100.0 * d_i) - b_m * 0.1 + 1.5)
    assert out.slave == pytest.approx(20.0 * 0.06 + 100.0 * d_i - b_s * 0.04 + 2.0)


def test_a_clamped_master_stops_its_integrators_but_not_the_slaves() -> None:
    axis = LawrenceAxis(FULL)
    axis.update(0.1, 0.0, 0.0, 0.0, 0.01)
    before = axis.integrals
    axis.update(0.1, 0.2, 0.0, 0.0, 0.01, master_clamped=True)
    after = axis.integrals
    assert after["cm"] == before["cm"] and after["c4"] == before["c4"]
    assert after["c1"] == pytest.approx(before["c1"] + 0.001)
    assert after["cs"] == pytest.approx(before["cs"] + 0.002)
    axis.update(0.1, 0.2, 0.0, 0.0, 0.01, slave_clamped=True)
    assert axis.integrals["cs"] == after["cs"] and axis.integrals["cm"] > after["cm"]
    axis.reset()
    assert set(axis.integrals.values()) == {0.0}


def test_gains_must_be_finite() -> None:
    with pytest.raises(ConfigurationError):
        Compensator(math.nan, 1.0)
    with pytest.raises(ConfigurationError):
        AxisGains(c2=math.inf)
    with pytest.raises(ConfigurationError, match="adaptive"):
        AxisGains(adaptive_master=-1.0)


# ---- interface control -------------------------------------------------------------------


def test_interface_control_gives_the_target_dynamics() -> None:
    """u = M_c M_t^-1 (F_h + f) - F_h: the device then obeys M_t Xdd = F_h + f."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(3, 3))
    m_c = a @ a.T + 3.0 * np.eye(3)
    target = TargetDynamics(2.0, 0.0016)
    hand, f = rng.normal(size=3), rng.normal(size=3)
    u = np.array(interface_wrench(m_c.tolist(), target, hand, f))
    xdd = np.linalg.solve(m_c, hand + u)
    np.testing.assert_allclose(np.diag(target.diagonal) @ xdd, hand + f, rtol=1e-12, atol=1e-12)
    # the device's own inertia as target: the command goes straight through
    same = TargetDynamics(2.0, 0.5)
    u = interface_wrench(np.diag([2.0, 2.0, 0.5]).tolist(), same, hand, f)
    np.testing.assert_allclose(u, f, atol=1e-12)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_a_target_needs_a_positive_mass(bad: float) -> None:
    with pytest.raises(ConfigurationError, match="positive"):
        TargetDynamics(bad, 0.001)


def test_the_twin_pantographs_task_inertia_has_a_float_twin_for_the_hot_path() -> None:
    twin = load_device("twin_pantograph")
    for q in twin.sample_joints(np.random.default_rng(4), 20):
        np.testing.assert_allclose(twin.task_inertia_rows(q), twin.task_inertia(q), atol=1e-14)


# ---- the teleoperation file ----------------------------------------------------------------


def test_the_shipped_file_holds_the_papers_values() -> None:
    p = load_teleop_params()
    assert (p.target.mass_kg, p.target.inertia_kgm2) == (2.0, 0.0016)
    assert (p.slave.length_m, p.slave.width_m, p.slave.mass_kg) == (0.042, 0.021, 2.0)
    x, y, alpha = p.two_channel
    assert x == y == two_channel(Compensator(40.0, 400.0))
    assert alpha == two_channel(Compensator(0.004, 0.5))
    x, y, alpha = p.four_channel
    assert x == y == four_channel(Compensator(20.0, 100.0), adaptive_master=5.0, adaptive_slave=2.0)
    assert alpha == four_channel(Compensator(0.04, 0.5), adaptive_master=1.0, adaptive_slave=1.0)


def _write(tmp_path, text: str):
    path = tmp_path / "teleop.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_changed_file_is_read_and_x_may_differ_from_y(tmp_path) -> None:
    text = TELEOP_FILE.read_text(encoding="utf-8")
    text += "\n[two_channel.x]\ncs = [10.0, 100.0]\nc1 = [10.0, 100.0]\nc2 = 1.0\n"
    text = text.replace(
        "mass_kg = 2.0\ninertia_kgm2 = 0.0016\n\n# The virtual",
        "mass_kg = 1.0\ninertia_kgm2 = 0.0016\n\n# The virtual",
    )
    p = load_teleop_params(_write(tmp_path, text))
    assert p.target.mass_kg == 1.0
    assert p.two_channel[0] == two_channel(Compensator(10.0, 100.0))
    assert p.two_channel[1] == two_channel(Compensator(40.0, 400.0))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("mass_kg = 2.0\ninertia", "mass_kg = -2.0\ninertia"), "target.mass_kg"),
        (("c2 = 1.0", "c2 = 'one'"), "two_channel.y.c2"),
        (("cs = [40.0, 400.0]", "cs = [40.0]"), "two_channel.y.cs"),
        (("adaptive_min = 0.0", "adaptive_min = 0.0\nstiff = 3"), "stiff"),
        (("[four_channel.alpha]", "[four_channel.beta]"), "four_channel.alpha"),
        (("step_s = 0.0", "step_s = -0.001"), "slave.step_s must be a number >= 0, got -0.001"),
        (("adaptive_min = 0.0", "adaptive_min = nan"), "four_channel.y.adaptive_min"),
        (("[slave]", "[slav]"), "slav is not a known key"),
    ],
)
def test_a_bad_file_names_the_file_and_the_key(tmp_path, edit, message) -> None:
    text = TELEOP_FILE.read_text(encoding="utf-8").replace(*edit, 1)
    path = _write(tmp_path, text)
    with pytest.raises(ConfigurationError, match=message) as info:
        load_teleop_params(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_missing_and_broken_files(tmp_path) -> None:
    with pytest.raises(ConfigurationError, match="does not exist"):
        load_teleop_params(tmp_path / "nope.toml")
    with pytest.raises(ConfigurationError, match="not TOML"):
        load_teleop_params(_write(tmp_path, "[target\n"))


def test_controllers_are_checked_by_name_and_device() -> None:
    assert CONTROLLERS == ("direct", "impedance", "two-channel", "four-channel")
    with pytest.raises(ConfigurationError, match="choose one of direct, impedance"):
        check_controller("three-channel")
    assert check_law("direct", load_device("spbs")) is None
    with pytest.raises(DeviceError, match="device 'spbs' has none") as info:
        check_law("four-channel", load_device("spbs"))
    assert isinstance(info.value, HapticError)
    assert check_law("four-channel", load_device("twin_pantograph")).target.mass_kg == 2.0


def test_every_law_implements_the_control_law_and_says_where_its_scene_is_judged() -> None:
    twin = load_device("twin_pantograph")
    scene = load_scene("peg-in-hole", dim=2)
    tool = make_law("impedance", twin, scene)
    slave = make_law("four-channel", twin, scene, rate_hz=500.0)
    laws: list[ControlLaw] = [tool, slave]  # what the type checker holds them to
    for law in laws:
        assert law.name in CONTROLLERS and len(law.columns) == len(LAW_COLUMNS)
        assert law.outlines() == []  # nothing to draw before the first cycle
        law.reset()
    # the tool's contact wrench reaches the device: judged at the loop's rate, as direct
    # rendering; the slave's contacts are judged on the slave
    assert tool.slave_findings(scene) is None
    assert slave.slave_findings(scene) == []
    with pytest.raises(SceneError, match="needs a Scene"):
        make_law("impedance", twin, FunctionScene(lambda x, v, dt: (0.0, 0.0), 2))
    with pytest.raises(ConfigurationError, match="2-D scene"):
        make_law("impedance", twin, load_scene("wall", dim=3))
