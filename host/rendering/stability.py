"""The stability guard: each effect's stiffness and damping against the rate the loop actually
runs at (docs/design.md, "Scenes and rendering"), and direction-keeping force saturation.

The rule: Colgate and Schenkel, "Passivity of a class of sampled-data systems: application to
haptic interfaces" (J. Robotic Systems 14(1), 1997). A virtual wall ``K + B (z - 1) / (T z)``
(a spring K and a backward-difference damper B, sampled every T and held) coupled to a device
of physical damping b is passive if and only if

    b > K T / 2 + |B|.

Each effect reports the largest K (N/m) and |B| (N s/m) it can present
(``Effect.stiffness_n_per_m`` and ``Effect.virtual_damping_ns_per_m(T)``: an assisting
negative damping counts by its magnitude, a predictor-corrector contact adds its K T / 2, a
contact with friction reports the larger of its normal and sticking figures); the guard checks
each effect against the device damping b with T = 1 / rate. With ``combined=True`` it also
checks the sum over all effects (worst case, all acting at once).

The device damping: ``DEFAULT_DEVICE_DAMPING_NS_PER_M`` = 3.0 N s/m stands for the physical
damping the loop can count on at the tool, the mechanism's viscous friction plus the grasping
hand (whose damping is of the order of a few N s/m). It is chosen so that the rule reproduces
the SPBS paper, section 4.1: "to realistically simulate collisions with rigid objects (high
stiffness
such as 1000 N/m), desired sampling rates are at least 200 Hz": with the shipped wall's
0.5 N s/m of damping, 1000 N/m needs T < 2 (3.0 - 0.5) / 1000 = 5 ms, i.e. 200 Hz. Pass a
smaller ``device_damping`` (the bare mechanism's) for a conservative check.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from host.rendering.errors import SceneError

if TYPE_CHECKING:
    from host.rendering.scene import Scene

#: physical damping at the tool assumed by the guard (N s/m); see the module docstring
DEFAULT_DEVICE_DAMPING_NS_PER_M = 3.0

RULE = "Colgate & Schenkel 1997: passive iff b > K T/2 + |B|"


def max_stiffness_n_per_m(rate_hz: float, damping_ns_per_m: float, device_damping: float) -> float:
    """The largest passive K (N/m) at ``rate_hz`` with virtual damping |B| and device damping
    b: ``2 (b - |B|) / T``; 0 when |B| >= b."""
    return max(0.0, 2.0 * (device_damping - abs(damping_ns_per_m)) * rate_hz)


def min_rate_hz(stiffness_n_per_m: float, damping_ns_per_m: float, device_damping: float) -> float:
    """The lowest loop rate (Hz) at which K and |B| are passive: ``K / (2 (b - |B|))``; inf when
    |B| >= b (no rate is enough)."""
    room = device_damping - abs(damping_ns_per_m)
    if room <= 0.0:
        return math.inf
    return stiffness_n_per_m / (2.0 * room)


@dataclass(frozen=True, slots=True)
class StabilityFinding:
    """One effect (or the scene's sum) that is not passive at the loop's rate, with the
    numbers: K (N/m), |B| (N s/m), T (s), b (N s/m), the required b and the limits."""

    scene: str
    effect: str
    effect_type: str
    stiffness_n_per_m: float  # K
    damping_ns_per_m: float  # |B|
    period_s: float  # T
    device_damping_ns_per_m: float  # b
    required_damping_ns_per_m: float  # K T / 2 + |B|
    max_stiffness_n_per_m: float  # 2 (b - |B|) / T, with |B| as counted at this T
    min_rate_hz: float  # the lowest rate at which the effect is passive (inf: none)

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.period_s

    def __str__(self) -> str:
        fix = (
            f"keep K below {self.max_stiffness_n_per_m:.4g} N/m at this rate"
            f" or run at {self.min_rate_hz:.4g} Hz or more"
            if math.isfinite(self.min_rate_hz)
            else "no rate is enough while |B| >= b; lower |B| below "
            f"{self.device_damping_ns_per_m:.4g} N s/m"
        )
        return (
            f"{self.effect_type} {self.effect!r} of scene {self.scene!r}: "
            f"K = {self.stiffness_n_per_m:.4g} N/m, |B| = {self.damping_ns_per_m:.4g} N s/m, "
            f"T = {self.period_s * 1e3:.4g} ms ({self.rate_hz:.4g} Hz): "
            f"K T/2 + |B| = {self.required_damping_ns_per_m:.4g} N s/m is not below the "
            f"device damping b = {self.device_damping_ns_per_m:.4g} N s/m ({RULE}); {fix}"
        )


def _passive(k: float, b_of_period: Callable[[float], float], period: float, b: float) -> bool:
    return b > k * period / 2.0 + abs(b_of_period(period))


def _min_rate(k: float, b_of_period: Callable[[float], float], b: float) -> float:
    """Lowest passive rate (Hz) when |B| may depend on T (predictor-corrector): bisection on
    log(rate) between 1 mHz and 1 GHz; inf if even 1 GHz is not enough."""
    lo, hi = 1e-3, 1e9
    if not _passive(k, b_of_period, 1.0 / hi, b):
        return math.inf
    if _passive(k, b_of_period, 1.0 / lo, b):
        return lo
    for _ in range(80):
        mid = math.sqrt(lo * hi)
        if _passive(k, b_of_period, 1.0 / mid, b):
            hi = mid
        else:
            lo = mid
    return hi


def _finding(
    scene: str,
    effect: str,
    kind: str,
    k: float,
    b_of_period: Callable[[float], float],
    period: float,
    b: float,
) -> StabilityFinding | None:
    if _passive(k, b_of_period, period, b):
        return None
    b_virtual = abs(b_of_period(period))
    return StabilityFinding(
        scene=scene,
        effect=effect,
        effect_type=kind,
        stiffness_n_per_m=k,
        damping_ns_per_m=b_virtual,
        period_s=period,
        device_damping_ns_per_m=b,
        required_damping_ns_per_m=k * period / 2.0 + b_virtual,
        max_stiffness_n_per_m=max_stiffness_n_per_m(1.0 / period, b_virtual, b),
        min_rate_hz=_min_rate(k, b_of_period, b),
    )


def check_stability(
    scene: Scene,
    rate_hz: float,
    device_damping: float = DEFAULT_DEVICE_DAMPING_NS_PER_M,
    *,
    mode: Literal["warn", "refuse"] = "warn",
    combined: bool = False,
) -> list[StabilityFinding]:
    """The effects of ``scene`` that are not passive at ``rate_hz`` (Hz) with device damping
    ``device_damping`` (N s/m); an empty list when all are.

    ``mode="warn"`` returns the findings for the caller to report; ``mode="refuse"`` raises
    SceneError with every finding's numbers if there is any.
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
    if not (math.isfinite(device_damping) and device_damping >= 0.0):
        raise ValueError(f"device_damping must be finite and >= 0 N s/m, got {device_damping!r}")
    if mode not in ("warn", "refuse"):
        raise ValueError(f"mode must be 'warn' or 'refuse', got {mode!r}")
    period = 1.0 / rate_hz
    findings = []
    for effect in scene.effects:
        f = _finding(
            scene.name,
            effect.name,
            effect.type_name,
            effect.stiffness_n_per_m,
            effect.virtual_damping_ns_per_m,
            period,
            device_damping,
        )
        if f is not None:
            findings.append(f)
    if combined and len(scene.effects) > 1:
        effects = scene.effects

        def total_b(t: float) -> float:
            return sum(abs(e.virtual_damping_ns_per_m(t)) for e in effects)

        total_k = sum(e.stiffness_n_per_m for e in effects)
        f = _finding(
            scene.name, "all effects at once", "sum", total_k, total_b, period, device_damping
        )
        if f is not None:
            findings.append(f)
    if findings and mode == "refuse":
        raise SceneError(
            f"scene {scene.name!r} refused at {rate_hz:.4g} Hz: " + "; ".join(map(str, findings))
        )
    return findings
