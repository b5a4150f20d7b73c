"""Force fields of the planar-robot report's environment editor (section II.G), as analytic effects:

- a spring with a stiffness matrix, eq. (7): ``f = -K (x - anchor) - b v`` with
  ``K = [[K_x, K_xy], [K_xy, K_y]]`` (3 x 3 in 3-D), symmetric and positive semi-definite;
- a damping area, eq. (8): ``f = -k_damping v``; ``k_damping > 0`` hinders the motion,
  ``k_damping < 0`` assists it (an active, non-passive field: the stability guard counts
  ``|k_damping|``);
- a facilitating area: a constant assisting force ``force_n`` inside its region, plus
  optionally eq. (9)'s velocity-proportional push along the same direction d,
  ``gain |d . v| d`` (d the unit direction of ``force_n``).

Each acts inside an optional ``region`` (a box or a ball; everywhere without one).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from host.rendering.effect import Effect, Region, region_test
from host.rendering.errors import ParamError
from host.rendering.params import (
    Matrix,
    Vector,
    require_finite,
    require_finite_vector,
    require_nonnegative,
)


@dataclass(frozen=True, slots=True)
class SpringParams:
    """A spring to ``anchor_m``: give ``stiffness_matrix_n_per_m`` (dim x dim, symmetric,
    positive semi-definite) or an isotropic ``stiffness_n_per_m``, not both."""

    anchor_m: Vector  # rest position (m)
    stiffness_matrix_n_per_m: Matrix | None = None  # K of eq. (7) (N/m)
    stiffness_n_per_m: float | None = None  # isotropic K = k I (N/m)
    damping_ns_per_m: float = 0.0  # b (N s/m)
    region: Region | None = None

    def __post_init__(self) -> None:
        require_finite_vector(self, "anchor_m")
        require_nonnegative(self, "stiffness_n_per_m", "damping_ns_per_m")
        m = self.stiffness_matrix_n_per_m
        if (m is None) == (self.stiffness_n_per_m is None):
            raise ParamError(
                "stiffness_matrix_n_per_m", "give exactly one of it and stiffness_n_per_m"
            )
        if m is not None:
            dim = len(self.anchor_m)
            if len(m) != dim or any(len(row) != dim for row in m):
                raise ParamError("stiffness_matrix_n_per_m", f"must be {dim} x {dim}")
            a = np.array(m, dtype=float)
            if not np.isfinite(a).all():
                raise ParamError("stiffness_matrix_n_per_m", f"must be finite, got {a.tolist()}")
            if not np.allclose(a, a.T, rtol=1e-9, atol=1e-12):
                raise ParamError(
                    "stiffness_matrix_n_per_m",
                    "must be symmetric (K_xy = K_yx): an asymmetric spring is not conservative",
                )
            lowest = float(np.linalg.eigvalsh(a).min())
            if lowest < -1e-9 * max(1.0, float(np.abs(a).max())):
                raise ParamError(
                    "stiffness_matrix_n_per_m",
                    f"must be positive semi-definite (no negative stiffness), "
                    f"has eigenvalue {lowest:.6g} N/m",
                )

    def matrix(self) -> Matrix:
        if self.stiffness_matrix_n_per_m is not None:
            return self.stiffness_matrix_n_per_m
        dim, k = len(self.anchor_m), self.stiffness_n_per_m
        assert k is not None  # __post_init__: exactly one of the two is given
        return tuple(tuple(k if i == j else 0.0 for j in range(dim)) for i in range(dim))


class Spring(Effect):
    """The planar-robot report's eq. (7), with a damper."""

    type_name = "spring"
    params_type = SpringParams

    def __init__(self, params: SpringParams, dim: int, name: str = "spring") -> None:
        if len(params.anchor_m) != dim:
            raise ParamError("anchor_m", f"must have {dim} components for a {dim}-D scene")
        super().__init__(name, dim)
        self.params = params
        self._inside = region_test(params.region, dim)
        self._k = params.matrix()
        self._a = params.anchor_m
        self._b = params.damping_ns_per_m
        self._kmax = float(np.linalg.eigvalsh(np.array(self._k, dtype=float)).max())

    def force(self, x: Sequence[float], v: Sequence[float], dt: float) -> Vector:
        if not self._inside(x):
            return self._zero
        d = tuple(xi - ai for xi, ai in zip(x, self._a, strict=True))
        b = self._b
        out = []
        for row, vi in zip(self._k, v, strict=True):
            f = -b * vi
            for kij, dj in zip(row, d, strict=True):
                f -= kij * dj
            out.append(f)
        return tuple(out)

    @property
    def stiffness_n_per_m(self) -> float:
        return self._kmax

    @property
    def damping_ns_per_m(self) -> float:
        return self._b


@dataclass(frozen=True, slots=True)
class DampingAreaParams:
    """The planar-robot report's eq. (8): ``k_damping > 0`` hinders, ``< 0`` assists."""

    k_damping_ns_per_m: float  # k_damping (N s/m), signed
    region: Region | None = None

    def __post_init__(self) -> None:
        require_finite(self, "k_damping_ns_per_m")


class DampingArea(Effect):
    type_name = "damping_area"
    params_type = DampingAreaParams

    def __init__(self, params: DampingAreaParams, dim: int, name: str = "damping_area") -> None:
        super().__init__(name, dim)
        self.params = params
        self._inside = region_test(params.region, dim)
        self._kd = params.k_damping_ns_per_m

    def force(self, x: Sequence[float], v: Sequence[float], dt: float) -> Vector:
        if not self._inside(x):
            return self._zero
        kd = self._kd
        return tuple(-kd * vi for vi in v)

    @property
    def stiffness_n_per_m(self) -> float:
        return 0.0

    @property
    def damping_ns_per_m(self) -> float:
        return abs(self._kd)


@dataclass(frozen=True, slots=True)
class FacilitatingAreaParams:
    """A constant assisting force inside a region, plus eq. (9)'s ``gain |d . v| d``."""

    force_n: Vector  # the assisting force (N); its direction is d
    gain_ns_per_m: float = 0.0  # eq. (9)'s |d| (N s/m); 0: a constant field only
    region: Region | None = None

    def __post_init__(self) -> None:
        require_finite_vector(self, "force_n")
        require_nonnegative(self, "gain_ns_per_m")
        if self.gain_ns_per_m > 0.0 and not any(self.force_n):
            raise ParamError("force_n", "must give a direction (non-zero) when gain_ns_per_m > 0")


class FacilitatingArea(Effect):
    type_name = "facilitating_area"
    params_type = FacilitatingAreaParams

    def __init__(
        self, params: FacilitatingAreaParams, dim: int, name: str = "facilitating_area"
    ) -> None:
        if len(params.force_n) != dim:
            raise ParamError("force_n", f"must have {dim} components for a {dim}-D scene")
        super().__init__(name, dim)
        self.params = params
        self._inside = region_test(params.region, dim)
        self._f = params.force_n
        size = math.sqrt(sum(c * c for c in self._f))
        self._gain = params.gain_ns_per_m
        self._d = tuple(c / size for c in self._f) if self._gain > 0.0 else None

    def force(self, x: Sequence[float], v: Sequence[float], dt: float) -> Vector:
        if not self._inside(x):
            return self._zero
        d = self._d
        if d is None:
            return self._f
        dv = 0.0
        for di, vi in zip(d, v, strict=True):
            dv += di * vi
        push = self._gain * abs(dv)  # eq. (9): gain |d . v| along d
        return tuple(fi + push * di for fi, di in zip(self._f, d, strict=True))

    @property
    def stiffness_n_per_m(self) -> float:
        return 0.0

    @property
    def damping_ns_per_m(self) -> float:
        return self.params.gain_ns_per_m
