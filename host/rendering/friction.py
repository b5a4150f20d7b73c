"""Dry friction by the reset-integrator model of Haessig and Friedland (1991), cited by the
planar-environment paper ("Virtual environment simulation") for its rigid contacts.

The model keeps an integrator state ``p`` (m), a bristle deflection that integrates the
sliding velocity while it is small and stops integrating ("resets") at a limit ``p0``:

    dp/dt = v,   unless |p| >= p0 and v points outward, when p stays on the limit
    F     = -k (1 + a) p - beta dp/dt   while |p| < p0   (sticking: a stiff spring)
    F     = -k p                        when |p| = p0    (sliding: |F| = k p0)

so the sliding (Coulomb) force is ``F_c = k p0`` and the breakaway (static) force is
``F_s = k (1 + a) p0``; we take ``F_s``, ``F_c`` and the stiffness ``k`` as parameters, hence
``p0 = F_c / k`` and ``1 + a = F_s / F_c``. In 2-D and 3-D ``p`` is a vector and the limit is
on its norm: past the limit ``p`` is scaled back onto the circle (sphere) of radius ``p0``,
which keeps the friction force opposite to the direction of sliding.

``reset_integrator_step`` is pure: state, velocity and ``dt`` in, new state and force out.
``DryFriction`` is the effect (constant forces, optionally in a region); the contacts use the
same step with ``F_c = mu_c F_n`` and ``F_s = mu_s F_n`` in their tangent plane.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from host.rendering.effect import Effect, Region, region_test
from host.rendering.errors import ParamError
from host.rendering.params import Vector, require_nonnegative, require_positive


def reset_integrator_step(
    p: Sequence[float],
    v: Sequence[float],
    dt: float,
    coulomb_force_n: float,
    static_force_n: float,
    stiffness_n_per_m: float,
    damping_ns_per_m: float,
) -> tuple[Vector, Vector]:
    """One step of the reset integrator: ``(p_new, force)``.

    ``p`` is the bristle deflection (m), ``v`` the sliding velocity (m/s), ``dt`` (s) the step
    (<= 0 or non-finite: no integration); forces in N, stiffness in N/m, damping in N s/m.
    ``static_force_n`` below ``coulomb_force_n`` is taken as equal to it.
    """
    if not coulomb_force_n > 0.0:  # no normal force, or NaN: no friction, no memory
        return (0.0,) * len(p), (0.0,) * len(p)
    if not (dt > 0.0 and dt < math.inf):
        dt = 0.0
    limit = coulomb_force_n / stiffness_n_per_m  # p0 (m)
    p_new = [pi + vi * dt for pi, vi in zip(p, v, strict=True)]
    size = math.sqrt(sum(c * c for c in p_new))
    if size >= limit:  # sliding: the integrator stops at the limit, |F| = F_c
        scale = limit / size
        p_out = tuple(c * scale for c in p_new)
        return p_out, tuple(-stiffness_n_per_m * c for c in p_out)
    stick = stiffness_n_per_m * max(static_force_n, coulomb_force_n) / coulomb_force_n
    p_out = tuple(p_new)
    if dt > 0.0:  # dp/dt = v while sticking
        return p_out, tuple(
            -stick * c - damping_ns_per_m * vi for c, vi in zip(p_out, v, strict=True)
        )
    return p_out, tuple(-stick * c for c in p_out)


@dataclass(frozen=True, slots=True)
class DryFrictionParams:
    """Dry friction with constant breakaway and sliding forces (N)."""

    static_force_n: float  # breakaway force F_s (N)
    coulomb_force_n: float  # sliding force F_c (N), <= F_s
    stiffness_n_per_m: float  # k of the integrator (N/m); sticking stiffness is k F_s / F_c
    damping_ns_per_m: float = 0.0  # beta, damping of the bristle while sticking (N s/m)
    region: Region | None = None  # where the friction acts (None: everywhere)

    def __post_init__(self) -> None:
        require_positive(self, "coulomb_force_n", "stiffness_n_per_m")
        require_nonnegative(self, "static_force_n", "damping_ns_per_m")
        if self.static_force_n < self.coulomb_force_n:
            raise ParamError(
                "static_force_n",
                f"must be >= coulomb_force_n ({self.coulomb_force_n} N), "
                f"got {self.static_force_n} N",
            )


class DryFriction(Effect):
    """Reset-integrator dry friction on the tool's motion, in a region or everywhere. Leaving
    the region forgets the deflection."""

    type_name = "friction"
    params_type = DryFrictionParams

    def __init__(self, params: DryFrictionParams, dim: int, name: str = "friction") -> None:
        super().__init__(name, dim)
        self.params = params
        self._inside = region_test(params.region, dim)
        self._args = (
            params.coulomb_force_n,
            params.static_force_n,
            params.stiffness_n_per_m,
            params.damping_ns_per_m,
        )
        self.reset()

    def reset(self) -> None:
        self._p: Vector = self._zero

    def force(self, x: Sequence[float], v: Sequence[float], dt: float) -> Vector:
        if not self._inside(x):
            self._p = self._zero
            return self._zero
        self._p, f = reset_integrator_step(self._p, v, dt, *self._args)
        return f

    @property
    def sticking(self) -> bool:
        """True while the deflection is below its limit (the tool is held)."""
        p0 = self.params.coulomb_force_n / self.params.stiffness_n_per_m
        return math.sqrt(sum(c * c for c in self._p)) < p0 * (1.0 - 1e-12)

    @property
    def stiffness_n_per_m(self) -> float:
        p = self.params
        return p.stiffness_n_per_m * p.static_force_n / p.coulomb_force_n

    @property
    def damping_ns_per_m(self) -> float:
        return self.params.damping_ns_per_m


@dataclass(frozen=True, slots=True)
class ContactFriction:
    """Friction on a contact's surface: the reset integrator in the tangent plane with
    ``F_s = static_coefficient F_n`` and ``F_c = coulomb_coefficient F_n`` (F_n the normal
    force of the contact in N)."""

    static_coefficient: float  # mu_s (dimensionless)
    coulomb_coefficient: float  # mu_c (dimensionless), <= mu_s
    stiffness_n_per_m: float  # tangential k of the integrator (N/m)
    damping_ns_per_m: float = 0.0  # beta while sticking (N s/m)

    def __post_init__(self) -> None:
        require_positive(self, "coulomb_coefficient", "stiffness_n_per_m")
        require_nonnegative(self, "static_coefficient", "damping_ns_per_m")
        if self.static_coefficient < self.coulomb_coefficient:
            raise ParamError(
                "static_coefficient",
                f"must be >= coulomb_coefficient ({self.coulomb_coefficient}), "
                f"got {self.static_coefficient}",
            )

    @property
    def sticking_stiffness_n_per_m(self) -> float:
        return self.stiffness_n_per_m * self.static_coefficient / self.coulomb_coefficient
