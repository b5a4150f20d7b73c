"""The stability guard: each effect's stiffness and damping against the rate the loop actually
runs at, and direction-keeping force saturation.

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

What to change: the condition has two parts. ``K T / 2`` plus any damping the discretisation
adds (which grows with K) is the stiffness' share; the effect's own damping |B|
(``damping_ns_per_m``) is the damping's. If |B| >= b no stiffness and no rate helps: the
finding names the damping and the largest passive |B| with K kept. Otherwise it names the
larger share (the stiffness when no damping could make up for it), with the largest passive
value at this rate while the other figure is kept, the other figure's limit when lowering it
alone also works, and the lowest passive rate. Each finding (``StabilityFinding``) carries
these numbers and prints as one line of advice.

Effects the guard cannot judge: an effect (or a scene other than a ``Scene``, such as a
``FunctionScene`` wrapping a callable, judged as a whole) that declares neither
``stiffness_n_per_m`` nor ``damping_ns_per_m`` (both None), or declares something that is not
a number >= 0, is skipped and named in the report's ``unchecked`` list (``UncheckedEffect``,
printed by ``notes``); one that declares only one of them is judged with the other as 0.

The device damping: ``DEFAULT_DEVICE_DAMPING_NS_PER_M`` = 3.0 N s/m stands for the physical
damping the loop can count on at the tool, the mechanism's viscous friction plus the grasping
hand (whose damping is of the order of a few N s/m). It is chosen so that the rule reproduces
the SPBS paper, section 4.1: "to realistically simulate collisions with rigid objects (high
stiffness such as 1000 N/m), desired sampling rates are at least 200 Hz": with the shipped
wall's 0.5 N s/m of damping, 1000 N/m needs T < 2 (3.0 - 0.5) / 1000 = 5 ms, i.e. 200 Hz.
Pass a smaller ``device_damping`` (the bare mechanism's) for a conservative check.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Literal, Protocol, overload, runtime_checkable

from host.rendering.effect import Effect
from host.rendering.errors import SceneError
from host.rendering.scene import FunctionScene, Scene, SceneLike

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


def _who(kind: str, effect: str, scene: str) -> str:
    if effect == scene:  # a scene judged as a whole, or an effect named like its scene
        return f"{kind} {effect!r}"
    return f"{kind} {effect!r} of scene {scene!r}"


#: the two figures a finding can tell the user to change
Parameter = Literal["stiffness_n_per_m", "damping_ns_per_m"]


@dataclass(frozen=True, slots=True)
class StabilityFinding:
    """One effect (or the scene's sum) that is not passive at the loop's rate: which figure
    to change (``parameter``), its value now and the largest passive value at this rate with
    the other figure kept (``limit``), and the numbers of the rule. ``str()`` is the advice,
    one line."""

    scene: str
    effect: str
    effect_type: str
    parameter: Parameter  # the figure at fault
    value: float  # its value now: K (N/m) or the effect's own |B| (N s/m)
    limit: float  # the largest passive value at this rate, the other kept (0: none is)
    stiffness_n_per_m: float  # K
    damping_ns_per_m: float  # |B| as counted at T (with a predictor-corrector's K T / 2)
    own_damping_ns_per_m: float  # the effect's own |B| (damping_ns_per_m), without that share
    period_s: float  # T
    device_damping_ns_per_m: float  # b
    required_damping_ns_per_m: float  # K T / 2 + |B|
    max_stiffness_n_per_m: float  # the largest passive K at T, the effect's damping kept
    max_damping_ns_per_m: float  # the largest passive |B| at T, K kept (0: none is)
    max_undamped_stiffness_n_per_m: float  # the largest passive K at T with |B| = 0
    min_rate_hz: float  # the lowest rate at which the effect is passive (inf: none)

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.period_s

    @property
    def unit(self) -> str:
        """The unit of ``value`` and ``limit``."""
        return "N/m" if self.parameter == "stiffness_n_per_m" else "N s/m"

    def __str__(self) -> str:
        k, b = self.stiffness_n_per_m, self.device_damping_ns_per_m
        if self.parameter == "stiffness_n_per_m":
            fix = (
                f"lower its stiffness K from {k:.4g} N/m to below {self.limit:.4g} N/m "
                f"(|B| = {self.own_damping_ns_per_m:.4g} N s/m kept)"
            )
            if self.max_damping_ns_per_m > 0.0:
                fix += f", or its damping |B| to below {self.max_damping_ns_per_m:.4g} N s/m"
        elif self.limit > 0.0:
            fix = (
                f"lower its damping |B| from {self.value:.4g} N s/m to below "
                f"{self.limit:.4g} N s/m" + (f" (K = {k:.4g} N/m kept)" if k > 0.0 else "")
            )
            if self.max_stiffness_n_per_m > 0.0:
                fix += f", or its stiffness K to below {self.max_stiffness_n_per_m:.4g} N/m"
        else:
            fix = (
                f"lower its damping |B| from {self.value:.4g} N s/m to below b = {b:.4g} N s/m "
                f"and its stiffness K from {k:.4g} N/m too (with |B| = 0, K must stay below "
                f"{self.max_undamped_stiffness_n_per_m:.4g} N/m at this rate)"
            )
        if math.isfinite(self.min_rate_hz):
            fix += f", or run the loop at {self.min_rate_hz:.4g} Hz or more"
        else:
            fix += f"; no loop rate is enough while |B| >= b = {b:.4g} N s/m"
        return (
            f"{_who(self.effect_type, self.effect, self.scene)} is not passive at "
            f"{self.rate_hz:.4g} Hz (T = {self.period_s * 1e3:.4g} ms): {fix} ({RULE}; here "
            f"K T/2 + |B| = {self.required_damping_ns_per_m:.4g} N s/m against the device "
            f"damping b = {b:.4g} N s/m)"
        )


@dataclass(frozen=True, slots=True)
class UncheckedEffect:
    """An effect (or a whole function scene) the guard could not judge, and why."""

    scene: str
    effect: str
    effect_type: str
    reason: str

    def __str__(self) -> str:
        return (
            f"{_who(self.effect_type, self.effect, self.scene)} was not checked by the "
            f"stability guard: {self.reason}; declare its largest stiffness_n_per_m and "
            "damping_ns_per_m to have it checked, or make sure yourself that it is passive"
        )


@dataclass(frozen=True, slots=True)
class StabilityReport(Sequence[StabilityFinding]):
    """What ``check_stability`` found: a sequence of the findings (empty, hence false, when
    every judged effect is passive), plus the effects it could not judge (``unchecked``)."""

    scene: str
    rate_hz: float
    device_damping_ns_per_m: float
    findings: tuple[StabilityFinding, ...] = ()
    unchecked: tuple[UncheckedEffect, ...] = ()

    @property
    def passive(self) -> bool:
        """True when no judged effect is too stiff or too damped (``unchecked`` aside)."""
        return not self.findings

    @property
    def notes(self) -> tuple[str, ...]:
        """One line per effect the guard could not judge."""
        return tuple(map(str, self.unchecked))

    def __len__(self) -> int:
        return len(self.findings)

    @overload
    def __getitem__(self, index: int) -> StabilityFinding: ...
    @overload
    def __getitem__(self, index: slice) -> tuple[StabilityFinding, ...]: ...
    def __getitem__(self, index: int | slice) -> StabilityFinding | tuple[StabilityFinding, ...]:
        return self.findings[index]

    def __iter__(self) -> Iterator[StabilityFinding]:
        return iter(self.findings)

    def __str__(self) -> str:
        return "; ".join((*map(str, self.findings), *self.notes))


# ---- judging one set of figures ----------------------------------------------------------

_Figures = tuple[float, float, Callable[[float], float]]


class _Unjudged(Exception):
    """Internal: why an effect's figures cannot be judged."""


@runtime_checkable
class DeclaresStiffness(Protocol):
    """A scene judged as a whole (not a ``Scene``: a ``FunctionScene``, a user's own scene
    object) that declares the largest stiffness K (N/m) it presents."""

    stiffness_n_per_m: float | None


@runtime_checkable
class DeclaresDamping(Protocol):
    """A scene judged as a whole that declares the largest |B| (N s/m) it presents."""

    damping_ns_per_m: float | None


def _declared(value: object, attr: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
        raise _Unjudged(f"its {attr} is {value!r}, not a number")
    if value < 0.0 and attr == "stiffness_n_per_m":
        raise _Unjudged(f"its {attr} is {value!r}, a negative (active) stiffness")
    return float(value)


def _figures(obj: Effect | SceneLike) -> _Figures:
    """(K, own |B|, |B| counted at T) of an effect or of a scene judged as a whole; raises
    _Unjudged."""
    if isinstance(obj, Effect):
        stiffness, damping = obj.stiffness_n_per_m, obj.damping_ns_per_m
    else:
        stiffness = obj.stiffness_n_per_m if isinstance(obj, DeclaresStiffness) else None
        damping = obj.damping_ns_per_m if isinstance(obj, DeclaresDamping) else None
    k = _declared(stiffness, "stiffness_n_per_m")
    b0 = _declared(damping, "damping_ns_per_m")
    if k is None and b0 is None:
        raise _Unjudged("it declares neither stiffness_n_per_m nor damping_ns_per_m")
    k = 0.0 if k is None else k
    b0 = 0.0 if b0 is None else abs(b0)
    if isinstance(obj, Effect):  # the damping its discretisation adds at the period
        virtual = obj.virtual_damping_ns_per_m

        def counted(period: float) -> float:
            return abs(float(virtual(period)))

    else:

        def counted(period: float) -> float:
            return b0

    return k, b0, counted


def _passive(k: float, counted: Callable[[float], float], period: float, b: float) -> bool:
    return b > k * period / 2.0 + counted(period)


def _min_rate(k: float, counted: Callable[[float], float], b: float, rate_hz: float) -> float:
    """The lowest passive rate (Hz) above ``rate_hz`` (not passive), |B| possibly depending
    on T: doubling until passive, then bisection on log(rate); inf if no rate is."""
    lo, hi = rate_hz, 2.0 * rate_hz
    while not _passive(k, counted, 1.0 / hi, b):
        lo, hi = hi, 2.0 * hi
        if hi > 1e300:
            return math.inf
    for _ in range(200):
        if hi <= lo * (1.0 + 1e-13):
            break
        mid = math.sqrt(lo * hi)
        if _passive(k, counted, 1.0 / mid, b):
            hi = mid
        else:
            lo = mid
    return hi


def _finding(
    scene: str, effect: str, kind: str, figures: _Figures, period: float, b: float
) -> StabilityFinding | None:
    k, b0, counted = figures
    if _passive(k, counted, period, b):
        return None
    b_counted = counted(period)
    required = k * period / 2.0 + b_counted
    extra = max(0.0, b_counted - b0)  # damping the discretisation adds, which grows with K
    stiff_share = k * period / 2.0 + extra
    # N s/m of the condition per N/m of K (T / 2, plus a predictor-corrector's share)
    per_k = period / 2.0 + (extra / k if 0.0 < k < math.inf else 0.0)
    room = b - b0  # what the effect's own damping leaves of b
    max_k = room / per_k if room > 0.0 else 0.0
    max_b = max(0.0, b - stiff_share)
    parameter: Parameter
    if room <= 0.0 or k == 0.0:
        parameter, value, limit = "damping_ns_per_m", b0, max_b
    elif max_b <= 0.0 or stiff_share >= b0:
        parameter, value, limit = "stiffness_n_per_m", k, max_k
    else:
        parameter, value, limit = "damping_ns_per_m", b0, max_b
    return StabilityFinding(
        scene=scene,
        effect=effect,
        effect_type=kind,
        parameter=parameter,
        value=value,
        limit=limit,
        stiffness_n_per_m=k,
        damping_ns_per_m=b_counted,
        own_damping_ns_per_m=b0,
        period_s=period,
        device_damping_ns_per_m=b,
        required_damping_ns_per_m=required,
        max_stiffness_n_per_m=max_k,
        max_damping_ns_per_m=max_b,
        max_undamped_stiffness_n_per_m=b / per_k,
        min_rate_hz=_min_rate(k, counted, b, 1.0 / period) if room > 0.0 else math.inf,
    )


def _kind(obj: Effect | SceneLike) -> str:
    """The effect's type as a scene file names it, "function", or the object's class."""
    kind = obj.type_name if isinstance(obj, Effect | FunctionScene) else ""
    return kind if isinstance(kind, str) and kind else type(obj).__name__


def check_stability(
    scene: SceneLike,
    rate_hz: float,
    device_damping: float = DEFAULT_DEVICE_DAMPING_NS_PER_M,
    *,
    mode: Literal["warn", "refuse"] = "warn",
    combined: bool = False,
) -> StabilityReport:
    """The effects of ``scene`` that are not passive at ``rate_hz`` (Hz) with device damping
    ``device_damping`` (N s/m), as a ``StabilityReport``: a sequence of findings, empty when
    all judged effects are passive, and the effects it could not judge in ``unchecked``.

    A scene other than a ``Scene`` (a ``FunctionScene``, a user's own scene object) is judged
    as one effect by its own ``stiffness_n_per_m`` and ``damping_ns_per_m``, if it has them
    (``DeclaresStiffness``, ``DeclaresDamping``).
    ``mode="warn"`` returns the report for the caller to show; ``mode="refuse"`` raises
    SceneError with every finding's advice if there is any.
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise SceneError(f"rate_hz must be a positive number, got {rate_hz!r}")
    if not (math.isfinite(device_damping) and device_damping >= 0.0):
        raise SceneError(f"device_damping must be finite and >= 0 N s/m, got {device_damping!r}")
    if mode not in ("warn", "refuse"):
        raise SceneError(f"mode must be 'warn' or 'refuse', got {mode!r}")
    period = 1.0 / rate_hz
    name = str(scene.name)
    members: tuple[Effect | SceneLike, ...] = (
        scene.effects if isinstance(scene, Scene) else (scene,)
    )
    findings: list[StabilityFinding] = []
    unchecked: list[UncheckedEffect] = []
    judged: list[_Figures] = []
    for effect in members:
        label = str(effect.name) or _kind(effect)
        try:
            figures = _figures(effect)
        except _Unjudged as why:
            unchecked.append(UncheckedEffect(name, label, _kind(effect), str(why)))
            continue
        judged.append(figures)
        f = _finding(name, label, _kind(effect), figures, period, device_damping)
        if f is not None:
            findings.append(f)
    if combined and len(judged) > 1:
        parts = tuple(judged)

        def total_counted(t: float) -> float:
            return sum(counted(t) for _k, _b0, counted in parts)

        total = (sum(p[0] for p in parts), sum(p[1] for p in parts), total_counted)
        f = _finding(name, "all effects at once", "sum", total, period, device_damping)
        if f is not None:
            findings.append(f)
    report = StabilityReport(name, rate_hz, device_damping, tuple(findings), tuple(unchecked))
    if findings and mode == "refuse":
        raise SceneError(f"scene {name!r} refused at {rate_hz:.4g} Hz: {report}")
    return report
