"""A deformable planar block by condensed linear finite elements with precomputed responses:
the planar-environment paper, "Virtual environment simulation", eqs. (4)-(5) and Fig. 6.

Load time (numpy): a rectangular block of width W and height H, clamped along its base, is
meshed with linear (constant-strain) triangles, four per grid cell round a centre node, so the
mesh is symmetric; plane stress with Young's modulus E, Poisson's ratio nu and thickness t.
The element matrices are assembled into K (2n x 2n) and the fixed base removed; the interior
nodes are condensed out (static condensation, the Schur complement), leaving the paper's
K' (2s x 2s) over the s free boundary nodes (top and sides), whose inverse, the compliance
C = K'^-1, holds every "fundamental solution arising from a single contact point displacement".

The probe: the tool presses on the face it came in through with a smooth (cosine-bell)
pressure of half-width R (``probe_radius_m``, default two cells), spread on the face's nodes as
weights w_i(u) summing to one, u the tool's coordinate along the face. With the contact force F
so spread, the tool's indentation is

    d = sum_ij w_i C_ij w_j F = q(u) F,   so F = d / q(u).

q(u) is tabulated along each face at load time (``SAMPLES_PER_CELL`` points per cell, from C:
the precomputed responses), so a cycle costs one table lookup, a linear interpolation and a
division, no solve. (A point load spread on the two nearest nodes only, weights 1 - s and s,
ripples by some 35 % between nodes and on-node points; the bell of two cells, by about 2 %.)
Damping ``damping_ns_per_m`` acts on the normal velocity in contact, never pulling. The base is
clamped to the ground: a tool that comes in through it is not in contact with the block; nor
is a tool found inside the block on the first cycle, until it has come out (no force step at
start-up, as for the contacts).

Adhesion (a sticky material), ``pull_off_force_n`` > 0: once the tool has pressed the block,
pulling it back out past the surface does not end the contact, the surface sticks to the tool
and follows it out: the force keeps following F = d / q(u) with the now negative indentation d,
pulling the tool back towards the block, until that pull exceeds ``pull_off_force_n``; then
the contact breaks, and there is no adhesion until the tool presses the block again (comes in
through a face). While the surface is stretched, damping acts only against the tool's motion
back in (it never pulls). The default, 0, is no adhesion: the contact ends as soon as d <= 0.
The adhesion spring is the block's own stiffness 1 / q(u), so the stiffness the stability
guard reads is the same with or without it; letting go at the pull-off force only gives up
the energy the stretched surface held (passive).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from host.rendering.effect import Effect
from host.rendering.errors import ParamError, SceneError
from host.rendering.params import (
    Vector,
    require_finite_vector,
    require_nonnegative,
    require_positive,
)

#: the largest mesh accepted (cells per axis); load time grows with the cube of the nodes
MAX_CELLS_PER_AXIS = 60
#: samples of q(u) per cell along a face
SAMPLES_PER_CELL = 8
#: default probe half-width, in cells of the face
DEFAULT_PROBE_CELLS = 2.0


def cst_stiffness(
    xy: np.ndarray, youngs_pa: float, poisson: float, thickness_m: float
) -> np.ndarray:
    """The 6 x 6 plane-stress stiffness of a linear triangle with corners ``xy`` (3 x 2, m,
    counter-clockwise); dof order (u1, v1, u2, v2, u3, v3)."""
    (x1, y1), (x2, y2), (x3, y3) = xy
    two_area = (x2 - x1) * (y3 - y1) - (x3 - x1) * (y2 - y1)
    if not two_area > 0.0:
        raise SceneError("triangle must be counter-clockwise and non-degenerate")
    b = (y2 - y3, y3 - y1, y1 - y2)
    c = (x3 - x2, x1 - x3, x2 - x1)
    strain = (
        np.array(
            [
                [b[0], 0.0, b[1], 0.0, b[2], 0.0],
                [0.0, c[0], 0.0, c[1], 0.0, c[2]],
                [c[0], b[0], c[1], b[1], c[2], b[2]],
            ]
        )
        / two_area
    )
    d = youngs_pa / (1.0 - poisson * poisson)
    elastic = d * np.array(
        [[1.0, poisson, 0.0], [poisson, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - poisson)]]
    )
    return thickness_m * 0.5 * two_area * strain.T @ elastic @ strain


@dataclass(frozen=True, slots=True)
class Face:
    """A free face of the block: its boundary nodes in order along the face."""

    name: str
    normal: tuple[float, float]  # outward unit normal
    nodes: tuple[int, ...]  # node ids, in order of increasing tangent coordinate
    along: tuple[float, ...]  # their tangent coordinate (x for the top, y for the sides; m)
    dofs: tuple[int, ...]  # the normal dof of each node (2 id + 0 for x, + 1 for y)


@dataclass(frozen=True)
class BlockMesh:
    nodes: np.ndarray  # (n, 2) node positions (m)
    triangles: np.ndarray  # (m, 3) node ids, counter-clockwise
    fixed: np.ndarray  # (n,) True for the clamped base nodes
    faces: tuple[Face, ...]  # top, left, right


def block_mesh(
    origin_m: Sequence[float], width_m: float, height_m: float, nx: int, ny: int
) -> BlockMesh:
    """Grid nodes (nx + 1) x (ny + 1), then one centre node per cell; four triangles per cell."""
    x0, y0 = origin_m
    hx, hy = width_m / nx, height_m / ny
    grid = [(x0 + i * hx, y0 + j * hy) for j in range(ny + 1) for i in range(nx + 1)]
    centres = [(x0 + (i + 0.5) * hx, y0 + (j + 0.5) * hy) for j in range(ny) for i in range(nx)]
    nodes = np.array(grid + centres)

    def g(i: int, j: int) -> int:
        return j * (nx + 1) + i

    tris = []
    for j in range(ny):
        for i in range(nx):
            c = (nx + 1) * (ny + 1) + j * nx + i
            bl, br, tr, tl = g(i, j), g(i + 1, j), g(i + 1, j + 1), g(i, j + 1)
            tris += [(bl, br, c), (br, tr, c), (tr, tl, c), (tl, bl, c)]
    fixed = np.zeros(len(nodes), dtype=bool)
    fixed[[g(i, 0) for i in range(nx + 1)]] = True
    top = tuple(g(i, ny) for i in range(nx + 1))
    left = tuple(g(0, j) for j in range(1, ny + 1))
    right = tuple(g(nx, j) for j in range(1, ny + 1))
    faces = (
        Face(
            "top",
            (0.0, 1.0),
            top,
            tuple(float(nodes[n, 0]) for n in top),
            tuple(2 * n + 1 for n in top),
        ),
        Face(
            "left",
            (-1.0, 0.0),
            left,
            tuple(float(nodes[n, 1]) for n in left),
            tuple(2 * n for n in left),
        ),
        Face(
            "right",
            (1.0, 0.0),
            right,
            tuple(float(nodes[n, 1]) for n in right),
            tuple(2 * n for n in right),
        ),
    )
    return BlockMesh(nodes, np.array(tris), fixed, faces)


def assemble_stiffness(
    mesh: BlockMesh, youngs_pa: float, poisson: float, thickness_m: float
) -> np.ndarray:
    """The global stiffness K (2n x 2n, N/m), nothing fixed yet."""
    n = len(mesh.nodes)
    k = np.zeros((2 * n, 2 * n))
    for tri in mesh.triangles:
        ke = cst_stiffness(mesh.nodes[tri], youngs_pa, poisson, thickness_m)
        dofs = np.array([[2 * a, 2 * a + 1] for a in tri]).ravel()
        k[np.ix_(dofs, dofs)] += ke
    return k


def boundary_dofs(mesh: BlockMesh) -> np.ndarray:
    """The dofs of the free boundary nodes (top and sides, base excluded), ascending."""
    ids = sorted({n for face in mesh.faces for n in face.nodes})
    return np.array([d for n in ids for d in (2 * n, 2 * n + 1)])


def condense(k: np.ndarray, keep: np.ndarray, drop: np.ndarray) -> np.ndarray:
    """Static condensation: K' = K_kk - K_kd K_dd^-1 K_dk (the ``drop`` dofs carry no load)."""
    k_kd = k[np.ix_(keep, drop)]
    return k[np.ix_(keep, keep)] - k_kd @ np.linalg.solve(k[np.ix_(drop, drop)], k_kd.T)


@dataclass(frozen=True, slots=True)
class FemBlockParams:
    """A block clamped along its base, corner ``origin_m`` at the base's left end."""

    origin_m: Vector  # lower-left corner (m); the base runs along +x from it
    width_m: float  # W, along x (m)
    height_m: float  # H, along y (m)
    thickness_m: float  # t, out of the plane (m)
    youngs_modulus_pa: float  # E (Pa)
    poisson_ratio: float  # nu, in [0, 0.5)
    cells_x: int = 20  # mesh cells along x
    cells_y: int = 8  # mesh cells along y
    damping_ns_per_m: float = 0.0  # normal damping in contact (N s/m)
    probe_radius_m: float | None = None  # R of the probe's pressure (m); default two cells
    pull_off_force_n: float = 0.0  # adhesion: the pull (N) that breaks the contact; 0 = none

    def __post_init__(self) -> None:
        require_finite_vector(self, "origin_m")
        if len(self.origin_m) != 2:
            raise ParamError("origin_m", "a FEM block is 2-D")
        require_positive(self, "width_m", "height_m", "thickness_m", "youngs_modulus_pa")
        require_nonnegative(self, "damping_ns_per_m", "pull_off_force_n")
        require_positive(self, "probe_radius_m")
        if not 0.0 <= self.poisson_ratio < 0.5:
            raise ParamError("poisson_ratio", f"must be in [0, 0.5), got {self.poisson_ratio}")
        for key, cells in (("cells_x", self.cells_x), ("cells_y", self.cells_y)):
            if not 2 <= cells <= MAX_CELLS_PER_AXIS:
                raise ParamError(key, f"must be 2..{MAX_CELLS_PER_AXIS}, got {cells}")
        cell = max(self.width_m / self.cells_x, self.height_m / self.cells_y)
        if self.probe_radius_m is not None and self.probe_radius_m < cell:
            raise ParamError(
                "probe_radius_m",
                f"must be at least one cell ({cell:.6g} m), got {self.probe_radius_m}",
            )

    def probe_radius(self, face: str) -> float:
        """R (m) on a face: the parameter, or two cells of that face."""
        if self.probe_radius_m is not None:
            return self.probe_radius_m
        cell = self.width_m / self.cells_x if face == "top" else self.height_m / self.cells_y
        return DEFAULT_PROBE_CELLS * cell


def probe_weights(along: Sequence[float], u: float, radius_m: float) -> np.ndarray:
    """Weights (summing to 1) of a cosine-bell pressure of half-width ``radius_m`` centred at
    ``u`` on nodes at ``along``; truncated at the ends of the face."""
    t = (np.asarray(along) - u) / radius_m
    w = np.where(np.abs(t) < 1.0, np.cos(0.5 * np.pi * t) ** 2, 0.0)
    return w / w.sum()


class CondensedBlock:
    """Load-time part: the mesh, K' and C over the free boundary, and per face the compliance
    numbers the cycle needs."""

    def __init__(self, p: FemBlockParams) -> None:
        self.params = p
        self.mesh = mesh = block_mesh(p.origin_m, p.width_m, p.height_m, p.cells_x, p.cells_y)
        k = assemble_stiffness(mesh, p.youngs_modulus_pa, p.poisson_ratio, p.thickness_m)
        free = np.array(
            [d for n in range(len(mesh.nodes)) if not mesh.fixed[n] for d in (2 * n, 2 * n + 1)]
        )
        keep = boundary_dofs(mesh)
        drop = np.setdiff1d(free, keep)
        self.boundary = keep  # global dof of each row of K' and C
        self.stiffness = condense(k, keep, drop)  # K' (N/m)
        self.compliance = np.linalg.inv(self.stiffness)  # C (m/N)
        self.rows = {int(d): i for i, d in enumerate(keep)}
        # per face: q(u) tabulated from C (normal dofs; the normal's sign squares away)
        self.tables: list[tuple[float, float, list[float]]] = []  # (u first, step, q values)
        kmax = 0.0
        for face in mesh.faces:
            r = [self.rows[d] for d in face.dofs]
            c = self.compliance[np.ix_(r, r)]
            radius = p.probe_radius(face.name)
            n = (len(face.along) - 1) * SAMPLES_PER_CELL
            u = np.linspace(face.along[0], face.along[-1], n + 1)
            q = [float(w @ c @ w) for w in (probe_weights(face.along, ui, radius) for ui in u)]
            self.tables.append((face.along[0], float(u[1] - u[0]), q))
            kmax = max(kmax, 1.0 / min(q))
        self.max_stiffness_n_per_m = kmax

    def compliance_at(self, face: int, u: float) -> float:
        """q(u) (m/N) by the full quadratic form, not the table (for checks)."""
        f = self.mesh.faces[face]
        r = [self.rows[d] for d in f.dofs]
        w = probe_weights(f.along, u, self.params.probe_radius(f.name))
        return float(w @ self.compliance[np.ix_(r, r)] @ w)


class FemBlock(Effect):
    """The deformable block of the planar-environment paper as an effect (2-D scenes)."""

    type_name = "fem_block"
    params_type = FemBlockParams
    dims = (2,)

    def __init__(self, params: FemBlockParams, dim: int = 2, name: str = "fem_block") -> None:
        super().__init__(name, dim)
        self.params = params
        self.condensed = CondensedBlock(params)
        x0, y0 = params.origin_m
        self._x0, self._y0 = x0, y0
        self._x1, self._y1 = x0 + params.width_m, y0 + params.height_m
        faces = self.condensed.mesh.faces
        self._normals = tuple(f.normal for f in faces)
        self._tables = tuple((u0, 1.0 / step, tuple(q)) for u0, step, q in self.condensed.tables)
        self._b = params.damping_ns_per_m
        self._pull_off = params.pull_off_force_n
        self.reset()

    def reset(self) -> None:
        self._face: int | None = None  # 0 top, 1 left, 2 right
        self._prev: tuple[float, float] | None = None
        self._load: tuple[int, float, float] | None = None  # face, u, F

    # faces: 0 top (y = y1), 1 left (x = x0), 2 right (x = x1)
    def _entry_face(self, ax: float, ay: float, bx: float, by: float) -> int | None:
        """The free face the segment a->b comes in through, None if it misses the block,
        starts inside, or comes in through the base."""
        t0, t1, face = 0.0, 1.0, None
        for a, b, lo, hi, low_face, high_face in (
            (ax, bx, self._x0, self._x1, 1, 2),
            (ay, by, self._y0, self._y1, None, 0),
        ):
            d = b - a
            if d == 0.0:
                if not lo < a < hi:
                    return None
                continue
            t_lo, t_hi = (lo - a) / d, (hi - a) / d
            enter, exit_ = (t_lo, t_hi) if d > 0 else (t_hi, t_lo)
            if enter > t0:
                t0, face = enter, (low_face if d > 0 else high_face)
            t1 = min(t1, exit_)
        if t1 <= t0 or face is None:
            return None
        return face

    def force(self, x: Sequence[float], v: Sequence[float], dt: float) -> Vector:
        px, py = x
        if not math.isfinite(px + py):
            return self._zero
        face = self._face
        if face is None:
            prev = self._prev
            self._prev = (px, py)
            if prev is None:  # first cycle: nothing until the tool comes in from outside
                return self._zero
            face = self._entry_face(prev[0], prev[1], px, py)
            if face is None:
                return self._zero
            self._face = face
        if face == 0:
            depth, u, lo, hi = self._y1 - py, px, self._x0, self._x1
        elif face == 1:
            depth, u, lo, hi = px - self._x0, py, self._y0, self._y1
        else:
            depth, u, lo, hi = self._x1 - px, py, self._y0, self._y1
        if not lo <= u <= hi or (depth <= 0.0 and self._pull_off == 0.0):
            # slid off the face's end, or out of a block without adhesion
            self._face, self._prev, self._load = None, (px, py), None
            return self._zero
        u0, inv_step, q = self._tables[face]
        s = (u - u0) * inv_step
        last = len(q) - 2
        if s <= 0.0:
            j, s = 0, 0.0
        else:
            j = int(s)
            if j > last:
                j, s = last, 1.0
            else:
                s -= j
        f = depth / (q[j] + s * (q[j + 1] - q[j]))
        nx, ny = self._normals[face]
        vn = v[0] * nx + v[1] * ny
        if depth <= 0.0:  # adhesion: the surface stretched out with the tool pulls it back
            if -f > self._pull_off:  # pulled off: the contact breaks
                self._face, self._prev, self._load = None, (px, py), None
                return self._zero
            self._load = (face, u, f)
            fn = f - self._b * vn if vn < 0.0 else f  # damping only against moving back in
            return (fn * nx, fn * ny)
        self._load = (face, u, f)
        fn = f - self._b * vn
        if fn <= 0.0:
            return self._zero
        return (fn * nx, fn * ny)

    @property
    def contact_face(self) -> str | None:
        return None if self._face is None else self.condensed.mesh.faces[self._face].name

    def boundary_displacements(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions, displacements) of the free boundary nodes (each (s, 2), m) under the
        current contact load, zeros out of contact: the deformed outline, for display."""
        cb = self.condensed
        ids = cb.boundary[::2] // 2
        pos = cb.mesh.nodes[ids]
        u = np.zeros(len(cb.boundary))
        if self._load is not None:
            face_i, along, f = self._load
            face = cb.mesh.faces[face_i]
            sign = -1.0 if face.normal[0] + face.normal[1] > 0 else 1.0  # load points inwards
            w = probe_weights(face.along, along, self.params.probe_radius(face.name))
            for dof, wi in zip(face.dofs, w, strict=True):
                if wi:
                    u += cb.compliance[:, cb.rows[dof]] * (sign * wi * f)
        return pos, u.reshape(-1, 2)

    @property
    def stiffness_n_per_m(self) -> float:
        return self.condensed.max_stiffness_n_per_m

    @property
    def damping_ns_per_m(self) -> float:
        return self._b
