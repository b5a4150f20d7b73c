"""The stability guard (Colgate & Schenkel: b > K T / 2 + |B|) and force saturation."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.rendering.contacts import PlaneParams, PlaneWall
from host.rendering.effect import Effect
from host.rendering.errors import SceneError
from host.rendering.fields import DampingArea, DampingAreaParams
from host.rendering.scene import Scene, load_scene
from host.rendering.stability import (
    DEFAULT_DEVICE_DAMPING_NS_PER_M,
    StabilityFinding,
    StabilityReport,
    UncheckedEffect,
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
    assert check_stability(scene, 1001.0, mode="refuse").passive
    assert check_stability(scene, 999.0).findings


def test_shipped_wall_needs_200_hz_as_the_spbs_paper_says():
    scene = load_scene("wall")
    assert check_stability(scene, 1000.0, mode="refuse").passive
    assert check_stability(scene, 201.0).passive
    assert check_stability(scene, 199.0)[0].min_rate_hz == pytest.approx(200.0)
    assert DEFAULT_DEVICE_DAMPING_NS_PER_M == 3.0


def test_device_damping_is_an_input():
    scene = wall_scene(1000.0)
    assert check_stability(scene, 1000.0, device_damping=1.5).passive
    assert check_stability(scene, 1000.0, device_damping=0.9).findings


def test_assisting_damping_counts_by_its_magnitude_and_no_rate_saves_it():
    area = DampingArea(DampingAreaParams(k_damping_ns_per_m=-4.0), 2)
    (f,) = check_stability(Scene("assist", 2, [area]), 1e6)
    assert f.damping_ns_per_m == 4.0 and math.isinf(f.min_rate_hz)
    assert f.parameter == "damping_ns_per_m" and f.value == 4.0 and f.limit == 3.0
    assert "no loop rate is enough" in str(f) and "below 3 N s/m" in str(f)


def test_predictor_corrector_counts_k_t_over_2_as_damping():
    plain, pc = wall_scene(1000.0), wall_scene(1000.0, pc=True)
    # plain: 1000 / (2 (3 - 0.5)) = 200 Hz; with K T / 2 more: K T < 2.5 -> 400 Hz
    assert check_stability(plain, 300.0).passive
    (f,) = check_stability(pc, 300.0)
    assert f.min_rate_hz == pytest.approx(400.0, rel=1e-6)
    assert check_stability(pc, 401.0).passive


def test_combined_check_sums_the_effects():
    scene = Scene("two", 3, [*wall_scene(1000.0).effects, *wall_scene(1000.0).effects])
    assert check_stability(scene, 300.0).passive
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


# ---- which figure to change, and to what ---------------------------------------------------


def test_a_far_too_stiff_wall_names_its_stiffness_and_the_largest_stable_value():
    (f,) = check_stability(wall_scene(1e12, b=0.5), 1000.0)
    assert (f.effect, f.effect_type, f.parameter) == ("stiff wall", "plane", "stiffness_n_per_m")
    assert f.value == 1e12 and f.limit == pytest.approx(5000.0) and f.unit == "N/m"
    assert f.min_rate_hz == pytest.approx(2e11, rel=1e-9)  # finite: a rate would do, in theory
    text = str(f)
    assert "plane 'stiff wall' of scene 'test'" in text
    assert "lower its stiffness K from 1e+12 N/m to below 5000 N/m" in text
    assert "damping |B| to below" not in text and "no loop rate" not in text
    assert "\n" not in text


def test_damping_at_or_above_the_device_damping_names_the_damping():
    (f,) = check_stability(wall_scene(1000.0, b=4.0), 500.0)
    assert f.parameter == "damping_ns_per_m" and f.value == 4.0 and f.unit == "N s/m"
    assert f.limit == pytest.approx(3.0 - 1.0)  # b - K T / 2 with K kept
    assert math.isinf(f.min_rate_hz)
    assert "lower its damping |B| from 4 N s/m to below 2 N s/m" in str(f)
    assert "no loop rate is enough while |B| >= b = 3 N s/m" in str(f)
    # both too large: even |B| = 0 leaves K T / 2 above b
    (both,) = check_stability(wall_scene(1e6, b=4.0), 500.0)
    assert both.parameter == "damping_ns_per_m" and both.limit == 0.0
    assert both.max_undamped_stiffness_n_per_m == pytest.approx(3000.0)
    assert "below b = 3 N s/m and its stiffness K from 1e+06 N/m too" in str(both)


def test_when_either_figure_would_do_the_larger_share_is_named_and_the_other_offered():
    # K T / 2 = 1 N s/m, |B| = 2.5 N s/m: 3.5 > 3
    (f,) = check_stability(wall_scene(1000.0, b=2.5), 500.0)
    assert f.parameter == "damping_ns_per_m" and f.limit == pytest.approx(2.0)
    assert f.max_stiffness_n_per_m == pytest.approx(500.0)
    assert "or its stiffness K to below 500 N/m" in str(f)
    assert f.min_rate_hz == pytest.approx(1000.0)


@given(
    k=st.floats(min_value=1.0, max_value=1e9),
    b=st.floats(min_value=0.0, max_value=6.0),
    rate=st.floats(min_value=10.0, max_value=1e5),
    pc=st.booleans(),
)
@settings(max_examples=200, deadline=None)
def test_following_the_advice_makes_the_effect_passive(k, b, rate, pc):
    (f,) = check_stability(wall_scene(k, b, pc), rate).findings or (None,)
    if f is None:
        return
    lower = 1.0 - 1e-6
    if f.limit > 0.0:
        if f.parameter == "stiffness_n_per_m":
            fixed = wall_scene(f.limit * lower, b, pc)
        else:
            fixed = wall_scene(k, f.limit * lower, pc)
        assert check_stability(fixed, rate).passive, str(f)
    if math.isfinite(f.min_rate_hz):
        assert check_stability(wall_scene(k, b, pc), f.min_rate_hz * (1 + 1e-9)).passive
        assert not check_stability(wall_scene(k, b, pc), f.min_rate_hz * lower).passive


def test_predictor_corrector_advice_accounts_for_its_k_t_over_2():
    (f,) = check_stability(wall_scene(1000.0, pc=True), 300.0)
    # K T / 2 + 0.5 + K T / 2 < 3 at T = 1/300 s: K < 750 N/m (not 2 (3 - 2.17) / T = 500)
    assert f.parameter == "stiffness_n_per_m" and f.limit == pytest.approx(750.0)
    assert f.own_damping_ns_per_m == 0.5 and f.damping_ns_per_m == pytest.approx(0.5 + 5 / 3)
    assert "(|B| = 0.5 N s/m kept)" in str(f)


def test_findings_and_the_report_are_frozen_dataclasses():
    report = check_stability(wall_scene(5000.0), 500.0)
    assert isinstance(report, StabilityReport) and dataclasses.is_dataclass(report)
    (f,) = report
    assert isinstance(f, StabilityFinding) and report.findings == (f,) and report[0] is f
    with pytest.raises(dataclasses.FrozenInstanceError):
        f.limit = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        report.findings = ()
    assert report.rate_hz == 500.0 and report.device_damping_ns_per_m == 3.0
    assert str(report) == str(f) and not report.passive


# ---- effects the guard cannot judge --------------------------------------------------------


class Opaque(Effect):
    """A user's effect that declares no stiffness or damping."""

    def force(self, x, v, dt):
        return self._zero


class Garbled(Opaque):
    @property
    def stiffness_n_per_m(self):
        return "stiff"


def test_effects_without_figures_are_skipped_and_named_not_crashed_on():
    scene = Scene("mixed", 3, [*wall_scene(5000.0).effects, Opaque("blob", 3)])
    report = check_stability(scene, 500.0, combined=True)
    assert [f.effect for f in report] == ["stiff wall"]  # the sum is only the wall: one term
    (unchecked,) = report.unchecked
    assert isinstance(unchecked, UncheckedEffect)
    assert (unchecked.effect, unchecked.effect_type) == ("blob", "Opaque")
    assert "neither stiffness_n_per_m nor damping_ns_per_m" in unchecked.reason
    assert "Opaque 'blob' of scene 'mixed' was not checked" in report.notes[0]
    with pytest.raises(SceneError) as err:
        check_stability(scene, 500.0, mode="refuse")
    assert "stiff wall" in str(err.value) and "'blob'" in str(err.value)
    odd = check_stability(Scene("odd", 3, [Garbled("g", 3)]), 500.0, mode="refuse")
    assert odd.passive and "its stiffness_n_per_m is 'stiff', not a number" in odd.notes[0]


def test_a_scene_of_the_users_own_without_effects_is_judged_as_a_whole():
    class Mine:
        name = "mine"
        dim = 3
        stiffness_n_per_m = 1e4

        def force(self, x, v, dt):
            return (0.0, 0.0, 0.0)

    (f,) = check_stability(Mine(), 1000.0)
    assert f.effect == "mine" and f.effect_type == "Mine" and f.limit == pytest.approx(6000.0)
    assert str(f).startswith("Mine 'mine' is not passive at 1000 Hz")
