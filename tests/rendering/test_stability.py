"""The stability guard (Colgate & Schenkel: b > K T / 2 + |B|) and force saturation."""

from __future__ import annotations

import math

import pytest

from host.rendering.contacts import PlaneParams, PlaneWall
from host.rendering.errors import SceneError
from host.rendering.fields import DampingArea, DampingAreaParams
from host.rendering.scene import Scene, load_scene
from host.rendering.stability import (
    DEFAULT_DEVICE_DAMPING_NS_PER_M,
    check_stability,
    max_stiffness_n_per_m,
    min_rate_hz,
)
from host.rendering.vec import saturate


def wall_scene(k: float, b: float = 0.5, pc: bool = False) -> Scene:
    wall = PlaneWall(
        PlaneParams(
            point_m=(0.0, 0.0, 0.02),
            normal=(0.0, 0.0, -1.0),
            stiffness_n_per_m=k,
            damping_ns_per_m=b,
            predictor_corrector=pc,
        ),
        3,
        "stiff wall",
    )
    return Scene("test", 3, [wall])


def test_over_stiff_wall_is_refused_at_a_low_rate_with_the_numbers():
    scene = wall_scene(5000.0)
    with pytest.raises(SceneError) as err:
        check_stability(scene, 500.0, mode="refuse")
    text = str(err.value)
    # K = 5000 N/m, T = 2 ms: K T / 2 + |B| = 5 + 0.5 = 5.5 N s/m against b = 3 N s/m
    for number in ("5000 N/m", "0.5 N s/m", "T = 2 ms", "5.5 N s/m", "b = 3 N s/m", "1000 Hz"):
        assert number in text
    assert "stiff wall" in text and "Colgate" in text
    (finding,) = check_stability(scene, 500.0)  # warn mode returns it
    assert finding.stiffness_n_per_m == 5000.0
    assert finding.required_damping_ns_per_m == pytest.approx(5.5)
    assert finding.max_stiffness_n_per_m == pytest.approx(2 * (3.0 - 0.5) * 500.0)
    assert finding.min_rate_hz == pytest.approx(1000.0, rel=1e-6)


def test_the_same_wall_is_accepted_at_a_high_rate():
    scene = wall_scene(5000.0)
    assert check_stability(scene, 1001.0, mode="refuse") == []
    assert check_stability(scene, 999.0) != []


def test_seed_wall_needs_200_hz_as_seed_000_says():
    scene = load_scene("wall")
    assert check_stability(scene, 1000.0, mode="refuse") == []
    assert check_stability(scene, 201.0) == []
    assert check_stability(scene, 199.0)[0].min_rate_hz == pytest.approx(200.0)
    assert DEFAULT_DEVICE_DAMPING_NS_PER_M == 3.0


def test_device_damping_is_an_input():
    scene = wall_scene(1000.0)
    assert check_stability(scene, 1000.0, device_damping=1.5) == []
    assert check_stability(scene, 1000.0, device_damping=0.9) != []


def test_assisting_damping_counts_by_its_magnitude_and_no_rate_saves_it():
    area = DampingArea(DampingAreaParams(k_damping_ns_per_m=-4.0), 2)
    (f,) = check_stability(Scene("assist", 2, [area]), 1e6)
    assert f.damping_ns_per_m == 4.0 and math.isinf(f.min_rate_hz)
    assert "no rate is enough" in str(f)


def test_predictor_corrector_counts_k_t_over_2_as_damping():
    plain, pc = wall_scene(1000.0), wall_scene(1000.0, pc=True)
    # plain: 1000 / (2 (3 - 0.5)) = 200 Hz; with K T / 2 more: K T < 2.5 -> 400 Hz
    assert check_stability(plain, 300.0) == []
    (f,) = check_stability(pc, 300.0)
    assert f.min_rate_hz == pytest.approx(400.0, rel=1e-6)
    assert check_stability(pc, 401.0) == []


def test_combined_check_sums_the_effects():
    scene = Scene("two", 3, [*wall_scene(1000.0).effects, *wall_scene(1000.0).effects])
    assert check_stability(scene, 300.0) == []
    (f,) = check_stability(scene, 300.0, combined=True)
    assert f.effect == "all effects at once" and f.stiffness_n_per_m == 2000.0


def test_bad_rates_are_refused():
    for rate in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError):
            check_stability(wall_scene(1.0), rate)


def test_limits_helpers():
    assert max_stiffness_n_per_m(1000.0, 0.5, 3.0) == pytest.approx(5000.0)
    assert max_stiffness_n_per_m(1000.0, 4.0, 3.0) == 0.0
    assert min_rate_hz(1000.0, 0.5, 3.0) == pytest.approx(200.0)


def test_saturate_keeps_direction():
    f = saturate((3.0, -4.0, 12.0), 6.5)
    assert math.hypot(*f) == pytest.approx(6.5)
    assert f == pytest.approx((1.5, -2.0, 6.0))
    assert saturate((0.3, 0.4), 1.0) == (0.3, 0.4)
    assert saturate((1e200, 1e200), 1.0) == pytest.approx((2**-0.5, 2**-0.5))


def test_saturate_zeroes_non_finite_forces():
    assert saturate((math.nan, 1.0), 5.0) == (0.0, 0.0)
    assert saturate((math.inf, 0.0, 0.0), 5.0) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        saturate((1.0, 1.0), 0.0)


def test_scene_saturates_its_sum():
    scene = Scene("s", 3, wall_scene(1000.0).effects, max_force_n=2.0)
    scene.force((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1e-3)
    f = scene.force((0.0, 0.0, 0.03), (0.0, 0.0, 0.0), 1e-3)
    assert f == pytest.approx((0.0, 0.0, -2.0))
    nan_scene = Scene("n", 3, wall_scene(1000.0).effects)
    assert nan_scene.force((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), 1e-3) == (0.0, 0.0, 0.0)
