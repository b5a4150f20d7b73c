"""Reset-integrator dry friction (Haessig and Friedland 1991; the planar-environment paper)."""

from __future__ import annotations

import pytest

from host.rendering.effect import Region
from host.rendering.errors import ParamError
from host.rendering.friction import DryFriction, DryFrictionParams, reset_integrator_step

F_S, F_C, K, BETA = 1.0, 0.6, 2000.0, 2.0


def push_a_mass(applied_n: float, seconds: float = 0.6, dt: float = 1e-4) -> float:
    """A 0.2 kg mass on a frictional surface pushed along +x by a force ramped up over 0.2 s
    and then held (quasi-static, so the bristle does not overshoot): how far it goes (m).
    Semi-implicit Euler; the friction effect sees the mass's position and velocity."""
    fr = DryFriction(
        DryFrictionParams(
            static_force_n=F_S, coulomb_force_n=F_C, stiffness_n_per_m=K, damping_ns_per_m=BETA
        ),
        2,
    )
    mass, x, v, t = 0.2, 0.0, 0.0, 0.0
    for _ in range(int(seconds / dt)):
        push = applied_n * min(1.0, t / 0.2)
        f = fr.force((x, 0.0), (v, 0.0), dt)[0]
        v += (push + f) / mass * dt
        x += v * dt
        t += dt
    return x


def test_sticks_below_the_breakaway_force():
    x = push_a_mass(0.9 * F_S)
    assert 0.0 < x < F_S / K * 1.01  # only the bristle's deflection, < F_s / k


def test_slides_above_the_breakaway_force():
    x = push_a_mass(1.1 * F_S)
    # past breakaway it slides against F_c = 0.6 N: (1.1 - 0.6) / 0.2 = 2.5 m/s^2 once held
    assert x > 0.05


def test_force_rises_to_breakaway_then_drops_to_coulomb_while_sliding():
    p, forces = (0.0,), []
    for _ in range(500):  # 1 mm/s for 0.5 s: 0.5 mm, past the limit F_c / k = 0.3 mm
        p, f = reset_integrator_step(p, (0.001,), 1e-3, F_C, F_S, K, 0.0)
        forces.append(-f[0])
    peak = max(forces)
    assert peak == pytest.approx(F_S, rel=0.01)
    assert forces[-1] == pytest.approx(F_C)
    assert forces.index(peak) < 499
    # sticking: force = k (F_s / F_c) p
    p, f = reset_integrator_step((0.0,), (0.001,), 1e-4, F_C, F_S, K, 0.0)
    assert -f[0] == pytest.approx(K * F_S / F_C * 1e-7)


def test_step_is_pure_and_takes_dt():
    state = (0.0001, 0.0)
    a = reset_integrator_step(state, (0.01, 0.0), 1e-3, F_C, F_S, K, BETA)
    b = reset_integrator_step(state, (0.01, 0.0), 1e-3, F_C, F_S, K, BETA)
    c = reset_integrator_step(state, (0.01, 0.0), 2e-3, F_C, F_S, K, BETA)
    assert a == b and a != c and state == (0.0001, 0.0)
    assert reset_integrator_step(state, (1.0, 0.0), float("nan"), F_C, F_S, K, 0.0)[0] == state


def test_vector_friction_opposes_the_sliding_direction():
    p = (0.0, 0.0)
    for _ in range(200):
        p, f = reset_integrator_step(p, (0.03, 0.04), 1e-3, F_C, F_S, K, 0.0)
    assert f == pytest.approx((-0.6 * 0.6, -0.6 * 0.8))


def test_friction_region_and_reset():
    fr = DryFriction(
        DryFrictionParams(
            static_force_n=F_S,
            coulomb_force_n=F_C,
            stiffness_n_per_m=K,
            region=Region(min_m=(0.0, 0.0), max_m=(1.0, 1.0)),
        ),
        2,
    )
    fr.force((0.5, 0.5), (0.01, 0.0), 1e-2)
    assert fr.sticking and fr.force((0.5, 0.5), (0.0, 0.0), 1e-3)[0] < 0.0
    assert fr.force((1.5, 0.5), (0.01, 0.0), 1e-2) == (0.0, 0.0)
    fr.reset()
    assert fr.force((0.5, 0.5), (0.0, 0.0), 1e-3) == (0.0, 0.0)


def test_static_below_coulomb_is_refused():
    with pytest.raises(ParamError) as err:
        DryFrictionParams(static_force_n=0.5, coulomb_force_n=0.6, stiffness_n_per_m=K)
    assert err.value.key == "static_force_n"
