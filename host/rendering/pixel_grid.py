"""The pixel-grid environment of the planar-robot report (sections II.G and III.F, and its
environment editor): the planar workspace cut into square pixels (1 mm in the report), each
holding a channel vector of length 6, looked up once per cycle at the tool's pixel; the forces
of the effects stored there add up (eq. (10)).

Channels (planar-robot report, III.F: "one element stores the type of information, two
elements store the forces at each position, one element stores the damping coefficient, and
the last two store the direction vector for the facilitating areas"):

    0  type: a ``PixelType`` code (0 free space, 1 spring, 2 damping area, 3 facilitating area,
       4 rigid wall, 5 rough wall); the last area drawn over a pixel names it
    1  f_x (N)  the stored position-dependent force at the pixel centre (springs, eq. (7);
    2  f_y (N)  rigid and rough walls: stiff springs), precomputed by the editor
    3  k_damping (N s/m), eq. (8): f = -k_damping v (> 0 hinders, < 0 assists)
    4  d_x (N s/m)  direction of a facilitating area, eq. (9): f = |d . v| d / |d|
    5  d_y (N s/m)

Per cycle: ``f = (c1, c2) - c3 v + |d . v| d / |d|`` at the pixel under the tool; outside the
grid the force is zero (free space).

Axes: the report's tensor is 300 x 600 x 6 for the 300 x 600 mm box round the planar robot's
half-disc workspace (x from 0 to 0.3 m, y from -0.3 to 0.3 m in ``devices/planar3``'s
frame), so axis 0 runs along x and axis 1 along y: the array has shape (NX, NY, 6) and pixel
(i, j) covers x in [x0 + i p, x0 + (i + 1) p), y in [y0 + j p, y0 + (j + 1) p).

A grid comes from a .npy file of that shape, from a small grid written inline in the scene
(``cells``), or empty (``size``), with the editor's areas (``areas``) drawn on top at load time:
``spring`` (stiffness matrix and anchor), ``damping``, ``facilitating``, ``rigid_wall`` and
``rough_wall`` (a face with a normal along +-x or +-y, the force growing with the depth behind
it; for a rough wall each pixel column along the face draws its own stiffness and recesses the
face by its own thickness, seeded).

The stability figures: K is the largest stiffness drawn over a pixel (the areas' parameters,
summed where they overlap) or, for data from a file or ``cells``, estimated from the stored
force field's normal slopes (df_x/dx, df_y/dy) between neighbouring non-free pixels; a step at
an area's edge is a step, not a stiffness. |B| is the largest |c3| + |(c4, c5)|.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import numpy as np

from host.rendering.effect import Effect
from host.rendering.errors import ParamError
from host.rendering.fields import SpringParams
from host.rendering.params import (
    Grid,
    Matrix,
    Vector,
    require_finite,
    require_finite_vector,
    require_nonnegative,
    require_positive,
)


class PixelType(IntEnum):
    """Channel 0 of a pixel: which of the editor's six environments it belongs to."""

    FREE = 0  #: free space: nothing stored
    SPRING = 1  #: a spring, eq. (7): force in channels 1-2
    DAMPING = 2  #: a damping area, eq. (8): k_damping in channel 3
    FACILITATING = 3  #: a facilitating area, eq. (9): direction in channels 4-5
    RIGID_WALL = 4  #: a smooth wall (a very stiff spring): force in channels 1-2
    ROUGH_WALL = 5  #: a rough wall: random stiffness and thickness, force in channels 1-2


# ---- channel layout ------------------------------------------------------------------
CH_TYPE = 0
CH_FX = 1
CH_FY = 2
CH_DAMPING = 3
CH_DX = 4
CH_DY = 5
N_CHANNELS = 6

#: the report's grid: 300 x 600 pixels of 1 mm, the box x in [0, 0.3] m, y in [-0.3, 0.3] m
SEED_SIZE = (300, 600)
SEED_PIXEL_M = 0.001
SEED_ORIGIN_M = (0.0, -0.3)
#: the largest grid accepted (pixels along each axis)
MAX_PIXELS_PER_AXIS = 8192

#: keys each kind of area uses, besides ``kind``, ``min_m`` and ``max_m``
AREA_KEYS: dict[str, tuple[str, ...]] = {
    "spring": ("anchor_m", "stiffness_matrix_n_per_m", "stiffness_n_per_m"),
    "damping": ("k_damping_ns_per_m",),
    "facilitating": ("direction_ns_per_m",),
    "rigid_wall": ("normal", "stiffness_n_per_m"),
    "rough_wall": ("normal", "stiffness_min_n_per_m", "stiffness_max_n_per_m", "roughness_m"),
}
_AREA_TYPES = {
    "spring": PixelType.SPRING,
    "damping": PixelType.DAMPING,
    "facilitating": PixelType.FACILITATING,
    "rigid_wall": PixelType.RIGID_WALL,
    "rough_wall": PixelType.ROUGH_WALL,
}
_AXIS_NORMALS = {(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)}


@dataclass(frozen=True, slots=True)
class PixelArea:
    """One rectangle drawn with the environment editor: the pixels whose centres lie in
    [``min_m``, ``max_m``] get the ``kind``'s parameters (see ``AREA_KEYS``)."""

    kind: str
    min_m: Vector  # lower corner (m)
    max_m: Vector  # upper corner (m)
    anchor_m: Vector | None = None  # spring: rest position (m)
    stiffness_matrix_n_per_m: Matrix | None = None  # spring: K of eq. (7) (N/m)
    stiffness_n_per_m: float | None = None  # spring (isotropic) or rigid wall (N/m)
    k_damping_ns_per_m: float | None = None  # damping: eq. (8) (N s/m)
    direction_ns_per_m: Vector | None = None  # facilitating: d of eq. (9) (N s/m)
    normal: Vector | None = None  # walls: outward normal of the face, +-x or +-y
    stiffness_min_n_per_m: float | None = None  # rough wall (N/m)
    stiffness_max_n_per_m: float | None = None  # rough wall (N/m)
    roughness_m: float | None = None  # rough wall: largest recess of the face (m)

    def __post_init__(self) -> None:
        if self.kind not in AREA_KEYS:
            raise ParamError(
                "kind", f"unknown area kind {self.kind!r}; kinds: {', '.join(AREA_KEYS)}"
            )
        require_finite_vector(self, "min_m", "max_m")
        if len(self.min_m) != 2 or len(self.max_m) != 2:
            raise ParamError("min_m", "pixel-grid areas are 2-D")
        if not all(lo < hi for lo, hi in zip(self.min_m, self.max_m, strict=True)):
            raise ParamError("max_m", f"must exceed min_m on both axes, got {list(self.max_m)}")
        allowed = AREA_KEYS[self.kind]
        for key in (
            "anchor_m",
            "stiffness_matrix_n_per_m",
            "stiffness_n_per_m",
            "k_damping_ns_per_m",
            "direction_ns_per_m",
            "normal",
            "stiffness_min_n_per_m",
            "stiffness_max_n_per_m",
            "roughness_m",
        ):
            if getattr(self, key) is not None and key not in allowed:
                raise ParamError(
                    key, f"not used by a {self.kind} area (it uses {', '.join(allowed)})"
                )
        kind = self.kind
        if kind == "spring":
            if self.anchor_m is None:
                raise ParamError("anchor_m", "missing (a spring area needs its anchor)")
            SpringParams(
                anchor_m=self.anchor_m,
                stiffness_matrix_n_per_m=self.stiffness_matrix_n_per_m,
                stiffness_n_per_m=self.stiffness_n_per_m,
            )
        elif kind == "damping":
            self._require("k_damping_ns_per_m")
            require_finite(self, "k_damping_ns_per_m")
        elif kind == "facilitating":
            self._require("direction_ns_per_m")
            require_finite_vector(self, "direction_ns_per_m", nonzero=True)
        else:
            self._require("normal")
            assert self.normal is not None  # _require refuses None
            if tuple(float(c) for c in self.normal) not in _AXIS_NORMALS:
                raise ParamError(
                    "normal", f"must be one of [1,0] [-1,0] [0,1] [0,-1], got {list(self.normal)}"
                )
            if kind == "rigid_wall":
                self._require("stiffness_n_per_m")
                require_nonnegative(self, "stiffness_n_per_m")
            else:
                for key in ("stiffness_min_n_per_m", "stiffness_max_n_per_m", "roughness_m"):
                    self._require(key)
                assert self.stiffness_min_n_per_m is not None  # _require refuses None
                assert self.stiffness_max_n_per_m is not None
                require_nonnegative(self, "stiffness_min_n_per_m", "roughness_m")
                if not (
                    math.isfinite(self.stiffness_max_n_per_m)
                    and self.stiffness_max_n_per_m >= self.stiffness_min_n_per_m
                ):
                    raise ParamError(
                        "stiffness_max_n_per_m",
                        "must be finite and >= stiffness_min_n_per_m, "
                        f"got {self.stiffness_max_n_per_m}",
                    )

    def _require(self, key: str) -> None:
        if getattr(self, key) is None:
            raise ParamError(key, f"missing (a {self.kind} area needs it)")


@dataclass(frozen=True, slots=True)
class PixelGridParams:
    """Where the grid lies and what it holds; give at most one of ``file`` and ``cells``."""

    origin_m: Vector = SEED_ORIGIN_M  # corner of pixel (0, 0): smallest x and y (m)
    pixel_m: float = SEED_PIXEL_M  # pixel side (m)
    size: tuple[int, int] | None = None  # (NX, NY) of an empty grid; default the report's
    file: Path | None = None  # a .npy array of shape (NX, NY, 6), relative to the scene file
    cells: Grid | None = None  # a small grid written inline: NX x NY x 6 numbers
    seed: int = 0  # seed of the rough walls' random draws
    areas: tuple[PixelArea, ...] = ()  # editor areas, drawn in order on top of the data

    def __post_init__(self) -> None:
        require_finite_vector(self, "origin_m")
        if len(self.origin_m) != 2:
            raise ParamError("origin_m", "a pixel grid is 2-D")
        require_positive(self, "pixel_m")
        if self.file is not None and self.cells is not None:
            raise ParamError("cells", "give either file or cells, not both")
        if self.size is not None:
            if self.file is not None or self.cells is not None:
                raise ParamError("size", "comes from the data when file or cells is given")
            if not all(1 <= n <= MAX_PIXELS_PER_AXIS for n in self.size):
                raise ParamError("size", f"must be 1..{MAX_PIXELS_PER_AXIS} pixels per axis")
        if self.seed < 0:
            raise ParamError("seed", f"must be >= 0, got {self.seed}")


def _check_data(key: str, data: np.ndarray) -> np.ndarray:
    if data.ndim != 3 or data.shape[2] != N_CHANNELS:
        raise ParamError(key, f"must have shape (NX, NY, {N_CHANNELS}), got {data.shape}")
    if not (
        1 <= data.shape[0] <= MAX_PIXELS_PER_AXIS and 1 <= data.shape[1] <= MAX_PIXELS_PER_AXIS
    ):
        raise ParamError(key, f"must be 1..{MAX_PIXELS_PER_AXIS} pixels per axis, got {data.shape}")
    if not np.isfinite(data).all():
        raise ParamError(key, "holds NaN or infinite values")
    types = data[:, :, CH_TYPE]
    if not (
        np.all(types == np.round(types)) and types.min() >= 0 and types.max() <= max(PixelType)
    ):
        raise ParamError(key, f"channel {CH_TYPE} must hold type codes 0..{max(PixelType)}")
    return data


def load_data(params: PixelGridParams) -> np.ndarray:
    """The grid's base data (before the areas), float64 (NX, NY, 6)."""
    if params.file is not None:
        try:
            data = np.load(params.file, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ParamError("file", f"cannot read {str(params.file)!r}: {exc}") from None
        return _check_data("file", np.array(data, dtype=np.float64))
    if params.cells is not None:
        try:
            data = np.array(params.cells, dtype=np.float64)
        except ValueError:
            raise ParamError("cells", "must be a regular NX x NY x 6 array") from None
        return _check_data("cells", data)
    nx, ny = params.size if params.size is not None else SEED_SIZE
    return np.zeros((nx, ny, N_CHANNELS))


def _slope_stiffness(data: np.ndarray, pixel_m: float) -> float:
    """Largest |df_x/dx|, |df_y/dy| between neighbouring non-free pixels (N/m)."""
    busy = data[:, :, CH_TYPE] != PixelType.FREE
    k = 0.0
    for axis, ch in ((0, CH_FX), (1, CH_FY)):
        f = data[:, :, ch]
        both = busy[1:, :] & busy[:-1, :] if axis == 0 else busy[:, 1:] & busy[:, :-1]
        slope = np.abs(np.diff(f, axis=axis))[both]
        if slope.size:
            k = max(k, float(slope.max()) / pixel_m)
    return k


def rasterise(params: PixelGridParams) -> tuple[np.ndarray, float]:
    """The grid data with the areas drawn on it, and the stiffness K (N/m) for the guard."""
    data = load_data(params)
    base_k = _slope_stiffness(data, params.pixel_m) if data.any() else 0.0
    nx, ny = data.shape[:2]
    p = params.pixel_m
    x0, y0 = params.origin_m
    xc = x0 + (np.arange(nx) + 0.5) * p
    yc = y0 + (np.arange(ny) + 0.5) * p
    X, Y = np.meshgrid(xc, yc, indexing="ij")
    drawn_k = np.zeros((nx, ny))
    for index, area in enumerate(params.areas):
        (lx, ly), (hx, hy) = area.min_m, area.max_m
        mask = (X >= lx) & (X <= hx) & (Y >= ly) & (Y <= hy)
        kind = area.kind
        # each kind's fields are there: PixelArea.__post_init__ required them
        if kind == "spring":
            assert area.anchor_m is not None
            sp = SpringParams(
                anchor_m=area.anchor_m,
                stiffness_matrix_n_per_m=area.stiffness_matrix_n_per_m,
                stiffness_n_per_m=area.stiffness_n_per_m,
            )
            (kxx, kxy), (kyx, kyy) = sp.matrix()
            dx, dy = X - area.anchor_m[0], Y - area.anchor_m[1]
            data[:, :, CH_FX] += np.where(mask, -(kxx * dx + kxy * dy), 0.0)
            data[:, :, CH_FY] += np.where(mask, -(kyx * dx + kyy * dy), 0.0)
            drawn_k += np.where(mask, float(np.linalg.eigvalsh(np.array(sp.matrix())).max()), 0.0)
        elif kind == "damping":
            assert area.k_damping_ns_per_m is not None
            data[:, :, CH_DAMPING] += np.where(mask, area.k_damping_ns_per_m, 0.0)
        elif kind == "facilitating":
            assert area.direction_ns_per_m is not None
            data[:, :, CH_DX] += np.where(mask, area.direction_ns_per_m[0], 0.0)
            data[:, :, CH_DY] += np.where(mask, area.direction_ns_per_m[1], 0.0)
        else:
            assert area.normal is not None
            nxn, nyn = area.normal
            # depth of each pixel centre behind the face the normal points out of
            if nxn > 0:
                depth, along = hx - X, 1  # face at max x; pixel columns along y
            elif nxn < 0:
                depth, along = X - lx, 1
            elif nyn > 0:
                depth, along = hy - Y, 0
            else:
                depth, along = Y - ly, 0
            if kind == "rigid_wall":
                k = np.full((nx, ny), area.stiffness_n_per_m)
            else:  # one random stiffness and recess per pixel column along the face
                assert area.stiffness_min_n_per_m is not None
                assert area.stiffness_max_n_per_m is not None and area.roughness_m is not None
                rng = np.random.default_rng([params.seed, index])
                n_along: int = nx if along == 0 else ny
                k_col = rng.uniform(area.stiffness_min_n_per_m, area.stiffness_max_n_per_m, n_along)
                h_col = rng.uniform(0.0, area.roughness_m, n_along)
                k = k_col[:, None] if along == 0 else k_col[None, :]
                k = np.broadcast_to(k, (nx, ny))
                depth = depth - (h_col[:, None] if along == 0 else h_col[None, :])
                mask = mask & (depth > 0.0)
            data[:, :, CH_FX] += np.where(mask, k * depth * nxn, 0.0)
            data[:, :, CH_FY] += np.where(mask, k * depth * nyn, 0.0)
            drawn_k += np.where(mask, k, 0.0)
        data[:, :, CH_TYPE] = np.where(mask, float(_AREA_TYPES[kind]), data[:, :, CH_TYPE])
    return data, base_k + float(drawn_k.max(initial=0.0))


class PixelGrid(Effect):
    """The planar-robot report's environment tensor, looked up at the tool's pixel each cycle."""

    type_name = "pixel_grid"
    params_type = PixelGridParams
    dims = (2,)

    def __init__(self, params: PixelGridParams, dim: int = 2, name: str = "pixel_grid") -> None:
        super().__init__(name, dim)
        self.params = params
        data, self._kmax = rasterise(params)
        self.shape = data.shape
        self._nx, self._ny = data.shape[0], data.shape[1]
        self._x0, self._y0 = params.origin_m
        self._inv_pixel = 1.0 / params.pixel_m
        # flat doubles: indexing returns a Python float fast (the report found plain lists
        # faster than numpy for single-element access)
        self._cells = array("d", np.ascontiguousarray(data, dtype=np.float64).tobytes())
        self._bmax = float(
            (np.abs(data[:, :, CH_DAMPING]) + np.hypot(data[:, :, CH_DX], data[:, :, CH_DY])).max()
        )

    def to_array(self) -> np.ndarray:
        """The grid as a (NX, NY, 6) float64 array (``np.save`` it to reuse as a ``file``)."""
        return np.frombuffer(self._cells, dtype=np.float64).reshape(self.shape).copy()

    def pixel(self, x: Sequence[float]) -> tuple[int, int] | None:
        """(i, j) of the pixel under ``x``, None outside the grid."""
        fi = (x[0] - self._x0) * self._inv_pixel
        fj = (x[1] - self._y0) * self._inv_pixel
        if 0.0 <= fi < self._nx and 0.0 <= fj < self._ny:
            return int(fi), int(fj)
        return None

    def channels(self, x: Sequence[float]) -> tuple[float, ...]:
        """The channel vector at ``x`` (the editor's "Validate"); zeros outside the grid."""
        ij = self.pixel(x)
        if ij is None:
            return (0.0,) * N_CHANNELS
        k = (ij[0] * self._ny + ij[1]) * N_CHANNELS
        return tuple(self._cells[k : k + N_CHANNELS])

    def force(self, x: Sequence[float], v: Sequence[float], dt: float) -> Vector:
        fi = (x[0] - self._x0) * self._inv_pixel
        fj = (x[1] - self._y0) * self._inv_pixel
        if not (0.0 <= fi < self._nx and 0.0 <= fj < self._ny):  # also False for NaN
            return self._zero
        g = self._cells
        k = (int(fi) * self._ny + int(fj)) * N_CHANNELS
        vx, vy = v
        c = g[k + CH_DAMPING]
        fx = g[k + CH_FX] - c * vx
        fy = g[k + CH_FY] - c * vy
        dx = g[k + CH_DX]
        dy = g[k + CH_DY]
        if dx or dy:  # eq. (9): |d . v| d / |d|
            push = abs(dx * vx + dy * vy) / math.hypot(dx, dy)
            fx += push * dx
            fy += push * dy
        return (fx, fy)

    @property
    def stiffness_n_per_m(self) -> float:
        return self._kmax

    @property
    def damping_ns_per_m(self) -> float:
        return self._bmax
