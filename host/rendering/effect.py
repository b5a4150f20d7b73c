"""The one interface every haptic effect implements, and the regions effects are confined to.

An effect maps the tool tip's position ``x`` (m) and velocity ``v`` (m/s), tuples of plain
floats in the scene's dimension, and the cycle period ``dt`` (s) to a force on the tool (N).
The forces of all effects of a scene add up (planar-robot report, section II.G, eq. (10)).

Each effect may also state the largest stiffness K (N/m) and the largest virtual damping |B|
(N s/m) it can present to the tool, which the stability guard checks against the loop rate
(``host.rendering.stability``); one that states neither is not judged, and the guard says so.
What a user's own effect must provide to be named in a scene file: ``host.rendering.registry``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from host.rendering.errors import ParamError
from host.rendering.params import Vector, require_finite_vector, require_positive


class Effect(ABC):
    """Base class of every effect. Subclasses implement ``force``, and to be built from a
    scene file set ``params_type`` and take ``(params, dim, name)``; state (a proxy, a
    friction integrator) is cleared by ``reset``. The stability guard reads
    ``stiffness_n_per_m`` and ``damping_ns_per_m`` (None: not declared)."""

    #: the ``type`` key of the effect's table in a scene file (set when built from one)
    type_name: ClassVar[str] = ""
    #: the scene dimensions the effect can live in
    dims: ClassVar[tuple[int, ...]] = (2, 3)
    #: the dataclass of the effect's parameters: its fields are the scene file's keys
    params_type: ClassVar[type | None] = None
    #: the instance of ``params_type`` the effect was built from (None: it keeps none); the
    #: live view's editor writes it back as the effect's table
    params: Any = None

    def __init__(self, name: str, dim: int) -> None:
        if dim not in self.dims:
            raise ParamError(
                "type",
                f"a {self.type_name} effect lives in a "
                f"{' or '.join(f'{d}-D' for d in self.dims)} scene, not a {dim}-D one",
            )
        self.name = name
        self.dim = dim
        self._zero: Vector = (0.0,) * dim

    @abstractmethod
    def force(self, x: Sequence[float], v: Sequence[float], dt: float) -> Vector:
        """Force on the tool (N) at tip ``x`` (m) moving at ``v`` (m/s); ``dt`` is the cycle
        period (s), 0 on the first cycle."""

    def reset(self) -> None:  # noqa: B027 (a no-op unless the effect has state)
        """Forget the motion history (proxy, friction state). Stateless effects do nothing."""

    @property
    def stiffness_n_per_m(self) -> float | None:
        """The largest stiffness K (N/m) the effect can present to the tool; None (the
        default) when the effect does not say, and the stability guard cannot judge it
        unless it declares ``damping_ns_per_m``."""
        return None

    @property
    def damping_ns_per_m(self) -> float | None:
        """The largest magnitude |B| (N s/m) of the effect's virtual damping (a negative,
        assisting damping counts by its magnitude); None (the default) when the effect does
        not say. An effect that declares only its stiffness is judged with |B| = 0."""
        return None

    def virtual_damping_ns_per_m(self, period_s: float) -> float:
        """|B| the stability guard must count at cycle period ``period_s`` (the predictor-
        corrector contacts add their K T / 2 here); by default ``damping_ns_per_m`` (0 if
        not declared)."""
        b = self.damping_ns_per_m
        return 0.0 if b is None else b

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, dim={self.dim})"


@dataclass(frozen=True, slots=True)
class Region:
    """Where a field effect acts: an axis-aligned box (``min_m``, ``max_m``) or a ball
    (``center_m``, ``radius_m``; a disc in 2-D). Points on the boundary are inside."""

    min_m: Vector | None = None
    max_m: Vector | None = None
    center_m: Vector | None = None
    radius_m: float | None = None

    def __post_init__(self) -> None:
        require_finite_vector(self, "min_m", "max_m", "center_m")
        require_positive(self, "radius_m")
        box = self.min_m is not None or self.max_m is not None
        ball = self.center_m is not None or self.radius_m is not None
        if box and ball:
            raise ParamError("min_m", "give either min_m and max_m, or center_m and radius_m")
        if box:
            if self.min_m is None or self.max_m is None:
                raise ParamError("max_m" if self.max_m is None else "min_m", "missing (a box)")
            if len(self.min_m) != len(self.max_m) or not all(
                lo < hi for lo, hi in zip(self.min_m, self.max_m, strict=False)
            ):
                raise ParamError("max_m", f"must exceed min_m on every axis, got {self.max_m}")
        elif ball:
            if self.center_m is None or self.radius_m is None:
                raise ParamError(
                    "radius_m" if self.radius_m is None else "center_m", "missing (a ball)"
                )
        else:
            raise ParamError("min_m", "a region needs min_m and max_m, or center_m and radius_m")

    @property
    def dim(self) -> int:
        shape = self.min_m if self.min_m is not None else self.center_m
        assert shape is not None  # __post_init__ refuses a region without either
        return len(shape)

    def contains_fn(self):
        """A fast ``contains(x) -> bool`` for the hot path."""
        if self.min_m is not None:
            bounds = tuple(zip(self.min_m, self.max_m, strict=True))

            def contains(x: Sequence[float]) -> bool:
                for (lo, hi), c in zip(bounds, x, strict=False):  # noqa: SIM110 (hot path)
                    if not lo <= c <= hi:
                        return False
                return True

            return contains
        centre = self.center_m
        r2 = self.radius_m * self.radius_m

        def contains_ball(x: Sequence[float]) -> bool:
            d2 = 0.0
            for c, y in zip(centre, x, strict=False):
                d2 += (y - c) * (y - c)
            return d2 <= r2

        return contains_ball


def always(_x: Sequence[float]) -> bool:
    return True


def region_test(region: Region | None, dim: int):
    """``contains(x)`` for an optional region (None = everywhere), checked against ``dim``."""
    if region is None:
        return always
    if region.dim != dim:
        raise ParamError("region", f"must be {dim}-D like the scene, got {region.dim}-D")
    return region.contains_fn()
