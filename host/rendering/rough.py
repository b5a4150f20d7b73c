"""A rough wall: the planar-robot report, section II.G, "Smooth walls and rough walls": a wall is a
spring of
very high stiffness; "for the rough walls, when moving along the edge, random stiffness K and
random thickness were used to simulate tactile perception".

The wall is a half-space behind the plane through ``point_m`` with outward unit ``normal``.
Along the surface it is cut into square cells of side ``cell_m`` (1 mm, the report's pixel, by
default); cell i has its own stiffness ``k_i``, uniform in [``stiffness_min_n_per_m``,
``stiffness_max_n_per_m``], and its own thickness: its surface stands ``h_i`` out of the base
plane, uniform in [0, ``roughness_m``]. The draws come from ``numpy.random.default_rng(seed)``
at load time, so a seed gives the same wall on every run and machine; the pattern repeats every
``cells`` cells along each surface direction. Per cycle: one table lookup and a spring-damper,

    depth = h_i - s   (s: distance of the tool in front of the base plane)
    F = max(0, k_i depth - b v_n) n   for depth > 0.

A half-space cannot be passed through, so no proxy is needed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from host.rendering.effect import Effect
from host.rendering.errors import ParamError
from host.rendering.params import (
    Vector,
    require_finite_vector,
    require_nonnegative,
    require_positive,
)
from host.rendering.vec import tangent_basis, unit


@dataclass(frozen=True, slots=True)
class RoughWallParams:
    point_m: Vector  # a point of the base plane (m)
    normal: Vector  # outward normal, towards the tool
    stiffness_min_n_per_m: float  # lowest cell stiffness (N/m)
    stiffness_max_n_per_m: float  # highest cell stiffness (N/m)
    roughness_m: float  # largest cell thickness above the base plane (m)
    cell_m: float = 0.001  # cell side along the surface (m)
    seed: int = 0  # seed of the random draws
    cells: int = 256  # period of the pattern, in cells along each surface direction
    damping_ns_per_m: float = 0.0  # b, in contact only (N s/m)

    def __post_init__(self) -> None:
        require_finite_vector(self, "point_m")
        require_finite_vector(self, "normal", nonzero=True)
        if len(self.point_m) != len(self.normal):
            raise ParamError("normal", "must have as many components as point_m")
        require_nonnegative(self, "stiffness_min_n_per_m", "roughness_m", "damping_ns_per_m")
        require_positive(self, "cell_m")
        if not (
            math.isfinite(self.stiffness_max_n_per_m)
            and self.stiffness_max_n_per_m >= self.stiffness_min_n_per_m
        ):
            raise ParamError(
                "stiffness_max_n_per_m",
                f"must be finite and >= stiffness_min_n_per_m ({self.stiffness_min_n_per_m}), "
                f"got {self.stiffness_max_n_per_m}",
            )
        if not 1 <= self.cells <= 4096:
            raise ParamError("cells", f"must be between 1 and 4096, got {self.cells}")
        if self.seed < 0:
            raise ParamError("seed", f"must be >= 0, got {self.seed}")


class RoughWall(Effect):
    type_name = "rough_wall"
    params_type = RoughWallParams

    def __init__(self, params: RoughWallParams, dim: int, name: str = "rough_wall") -> None:
        if len(params.point_m) != dim:
            raise ParamError("point_m", f"must have {dim} components for a {dim}-D scene")
        super().__init__(name, dim)
        self.params = params
        self.normal = unit(params.normal)
        self._tangents = tangent_basis(self.normal)
        self._p = params.point_m
        self._inv_cell = 1.0 / params.cell_m
        n_cells = params.cells ** (dim - 1)
        rng = np.random.default_rng(params.seed)
        self._k = rng.uniform(
            params.stiffness_min_n_per_m, params.stiffness_max_n_per_m, n_cells
        ).tolist()
        self._h = rng.uniform(0.0, params.roughness_m, n_cells).tolist()

    def cell(self, x: Sequence[float]) -> int:
        """Index of the surface cell under ``x`` (into the stiffness and thickness tables)."""
        d = [xi - pi for xi, pi in zip(x, self._p, strict=True)]
        period, inv = self.params.cells, self._inv_cell
        index = 0
        for t in self._tangents:
            u = 0.0
            for di, ti in zip(d, t, strict=True):
                u += di * ti
            w = u * inv
            if not -1e15 < w < 1e15:  # far away or non-finite: any cell will do
                w = 0.0
            index = index * period + math.floor(w) % period
        return index

    def cell_stiffness_and_height(self, x: Sequence[float]) -> tuple[float, float]:
        """(k_i in N/m, h_i in m) of the cell under ``x``."""
        i = self.cell(x)
        return self._k[i], self._h[i]

    def force(self, x: Sequence[float], v: Sequence[float], dt: float) -> Vector:
        n = self.normal
        s = 0.0
        for xi, pi, ni in zip(x, self._p, n, strict=True):
            s += (xi - pi) * ni
        if not s < self.params.roughness_m:  # in front of every cell, or NaN
            return self._zero
        i = self.cell(x)
        depth = self._h[i] - s
        if depth <= 0.0:
            return self._zero
        vn = 0.0
        for vi, ni in zip(v, n, strict=True):
            vn += vi * ni
        fn = self._k[i] * depth - self.params.damping_ns_per_m * vn
        if fn <= 0.0:
            return self._zero
        return tuple(fn * ni for ni in n)

    @property
    def stiffness_n_per_m(self) -> float:
        return max(self._k)

    @property
    def damping_ns_per_m(self) -> float:
        return self.params.damping_ns_per_m
