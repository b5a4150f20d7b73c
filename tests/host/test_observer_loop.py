"""The twin pantograph's hand-force observer and interface control in the controller's
loop (the planar-environment paper, eqs (2), (3)), closed in Python over the handle's
dynamics M_c Xdd = F_h + u, the encoders quantised to their 0.09 degrees."""

from __future__ import annotations

import math

import numpy as np
import pytest

from devices import load_device
from host.control.teleop import load_teleop_params, make_law
from host.controller import Controller
from host.cycle import Sample
from host.rendering.scene import Scene
from host.telemetry import RECORD_COLUMNS

DT = 1.0e-3


class HandleSim:
    """The handle under the host's own model (the emulated mechanism's masses): each
    ``step`` applies the torques the controller last commanded and the hand's wrench."""

    def __init__(self, twin, pose=None):
        self.twin = twin
        self.x = np.array(pose if pose is not None else twin.tip(twin.home()), dtype=float)
        self.v = np.zeros(3)

    def counts(self):
        return tuple(int(c) & 0xFFFF for c in self.twin.joints_to_counts(self.q))

    @property
    def q(self):
        return self.twin.inverse(tuple(self.x))

    def step(self, torques, hand, dt=DT):
        q = self.q
        u = np.array(self.twin.wrench(q, torques))
        a = np.linalg.solve(self.twin.task_inertia(q), np.asarray(hand) + u)
        self.v += dt * a
        self.x += dt * self.v


def close_loop(ctl: Controller, sim: HandleSim, hand, seconds: float, t0: float = 0.0, rows=None):
    """Run the loop; returns (t, pose, velocity) per cycle (and each row into ``rows``)."""
    out = []
    n = round(seconds / DT)
    for k in range(n):
        t = t0 + k * DT
        command = ctl.cycle(Sample(sim.counts(), t))
        if rows is not None:
            rows.append(command.row)
        out.append((t, sim.x.copy(), sim.v.copy(), ctl.hand, ctl.handle_velocity))
        sim.step(ctl.torques, hand(t))
    return out


def free_space() -> Scene:
    return Scene("free", 2, [])


def test_the_observer_runs_every_cycle_and_finds_the_hand_force() -> None:
    """Direct rendering of a wall 2 mm above home: the hand pushes the handle into it with
    1 N along +y and comes to rest there; after the observer's transient (10 Hz bandwidth)
    its hand wrench is the applied one (the wall's force balances it). Then, in free space,
    a push, then the handle coasts: the observer's handle velocity is the handle's (on
    average: each count the encoders step by makes its velocity estimate k_v theta_tilde
    jump, which shows most in alpha, read across the 50 mm bar)."""
    from host.rendering.contacts import PlaneParams, PlaneWall

    twin = load_device("twin_pantograph")
    home = twin.tip(twin.home())
    wall = PlaneWall(
        PlaneParams((0.0, home[1] + 0.002), (0.0, -1.0), 1000.0, damping_ns_per_m=20.0), 2
    )
    rows = []
    ctl = Controller(twin, Scene("wall", 2, [wall]), record=True)
    sim = HandleSim(twin)
    hand = (0.0, 1.0, 0.0)
    trace = close_loop(ctl, sim, lambda t: hand, 0.8, rows=rows)
    # the last 0.3 s (the 0.24 mm counts and the stiff wall make the rest a small dither)
    estimates = np.array([r[3] for r in trace[-300:]])
    np.testing.assert_allclose(estimates.mean(axis=0), hand, atol=0.02)
    assert ctl.force[1] == pytest.approx(-1.0, abs=0.3)  # the wall holds the hand
    col = {name: i for i, name in enumerate(RECORD_COLUMNS)}
    last = rows[-1]
    assert (last[col["hand_fx"]], last[col["hand_fy"]]) == ctl.hand[:2]
    assert last[col["tip_rz"]] == pytest.approx(ctl.pose[2])
    assert last[col["force_mz"]] == 0.0  # direct rendering pads the moment with zero
    assert math.isnan(last[col["slave_x"]])  # and has no slave

    ctl = Controller(twin, free_space())
    sim = HandleSim(twin)
    trace = close_loop(ctl, sim, lambda t: (0.1, 0.2, 0.0) if t < 0.1 else (0.0, 0.0, 0.0), 0.5)
    v = np.array([r[2] for r in trace[-200:]]).mean(axis=0)
    est_v = np.array([r[4] for r in trace[-200:]]).mean(axis=0)
    assert np.linalg.norm(v[:2]) > 0.02
    np.testing.assert_allclose(est_v[:2], v[:2], atol=1e-3)
    assert est_v[2] == pytest.approx(v[2], abs=0.05)


def test_without_an_observer_the_columns_are_nan() -> None:
    spbs = load_device("spbs")
    rows = []
    ctl = Controller(spbs, Scene("free", 3, []), record=True)
    counts = tuple(int(c) & 0xFFFF for c in spbs.joints_to_counts(spbs.home()))
    rows.append(ctl.cycle(Sample(counts, 0.0)).row)
    col = {name: i for i, name in enumerate(RECORD_COLUMNS)}
    for name in ("tip_rz", "force_mz", "hand_fx", "obs_wz", "slave_y", "env_mz"):
        assert math.isnan(rows[-1][col[name]]), name


@pytest.mark.parametrize("ratio", [0.5, 1.0, 3.0, 10.0])
def test_impedance_control_gives_the_target_mass_from_half_to_ten_times(ratio: float) -> None:
    """The paper's range: a perceived mass between one half and ten times the device's
    own. A hand force step along y gives the target mass's acceleration within 10 %."""
    twin = load_device("twin_pantograph")
    own = float(twin.task_inertia(twin.home())[1, 1])
    params = load_teleop_params()
    from host.control.interface import TargetDynamics

    target = TargetDynamics(ratio * own, 2.0 * float(twin.task_inertia(twin.home())[2, 2]))
    params = type(params)(target, params.slave, params.two_channel, params.four_channel)
    law = make_law("impedance", twin, free_space(), params)
    ctl = Controller(twin, free_space(), law=law)
    sim = HandleSim(twin)
    # 0.8 m/s^2 (some 25 mm in a quarter of a second), or less where the motors could not
    # hold back the hand: interface control opposes (1 - M_c / M_t) of the hand force
    force = min(0.8 * target.mass_kg, 1.0)
    trace = close_loop(ctl, sim, lambda t: (0.0, force if t >= 0.05 else 0.0, 0.0), 0.35)
    t = np.array([r[0] for r in trace])
    y = np.array([r[1][1] for r in trace])
    window = (t >= 0.15) & (t <= 0.35)  # after the observer's transient
    a = 2.0 * np.polyfit(t[window], y[window], 2)[0]
    assert ctl.clamped_cycles == 0
    assert a == pytest.approx(force / target.mass_kg, rel=0.10)


def test_a_law_that_refuses_its_input_zeroes_the_command_and_says_why() -> None:
    """The hot path never raises: a slave refusing a non-finite wrench (a ParamError)
    becomes a zero command and the cycle's fault."""
    from host.rendering.errors import ParamError

    twin = load_device("twin_pantograph")
    law = make_law("four-channel", twin, free_space())

    def broken(*args):
        raise ParamError("control_wrench", "must be finite; not applied")

    law.wrench = broken
    ctl = Controller(twin, free_space(), law=law)
    sim = HandleSim(twin)
    assert ctl.cycle(Sample(sim.counts(), 0.0)).volts == (0.0, 0.0, 0.0, 0.0)
    assert "control law four-channel" in ctl.last_fault and "finite" in ctl.last_fault


def test_the_live_view_gets_the_master_and_slave_blocks_as_outlines() -> None:
    twin = load_device("twin_pantograph")
    law = make_law("two-channel", twin, free_space())
    assert law.outlines() == []  # nothing before the first cycle
    ctl = Controller(twin, free_space(), law=law)
    sim = HandleSim(twin)
    close_loop(ctl, sim, lambda t: (0.0, 0.0, 0.0), 0.01)
    master, slave = law.outlines()
    assert (master["label"], slave["label"]) == ("master", "slave")
    pts = np.array(slave["points"])
    assert slave["kind"] == "polyline" and len(pts) == 5 and np.allclose(pts[0], pts[-1])
    x, y, _ = law.slave.pose
    np.testing.assert_allclose(pts[:4].mean(axis=0), (x, y), atol=1e-12)
    sides = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    np.testing.assert_allclose(sides, [0.042, 0.021, 0.042, 0.021], atol=1e-12)
    tool = make_law("impedance", twin, free_space())
    ctl = Controller(twin, free_space(), law=tool)
    close_loop(ctl, HandleSim(twin), lambda t: (0.0, 0.0, 0.0), 0.01)
    assert [o["label"] for o in tool.outlines()] == ["tool"]


def test_the_guard_judges_a_teleoperated_scene_on_the_slave() -> None:
    """The scene acts on the simulated slave: its contacts are judged at the slave's step
    (the shipped scenes pass with a wide margin), not against the device's damping."""
    from host.rendering.contacts import PlaneParams, PlaneWall
    from host.rendering.scene import load_scene

    twin = load_device("twin_pantograph")
    for name in ("peg-in-hole", "sticky-block"):
        law = make_law("four-channel", twin, load_scene(name, dim=2), rate_hz=500.0)
        assert law.step_s == 0.002 and law.slave_findings(load_scene(name, dim=2)) == []
    stiff = Scene("stiff", 2, [PlaneWall(PlaneParams((0.0, 0.19), (0.0, 1.0), 2.0e5), 2)])
    law = make_law("two-channel", twin, stiff, rate_hz=500.0)
    (finding,) = law.slave_findings(stiff)
    assert "omega h" in finding and "lower K below" in finding
    k_max = float(finding.split("lower K below ")[1].split()[0])
    ok = Scene("ok", 2, [PlaneWall(PlaneParams((0.0, 0.19), (0.0, 1.0), 0.99 * k_max), 2)])
    assert law.slave_findings(ok) == []
