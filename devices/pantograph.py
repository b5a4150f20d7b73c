"""Pantograph Mk-II: the 2-DOF five-bar haptic device of the Pantograph Mk-II paper (Campion, Wang,
Hayward).

Section III of the paper, in SI units (the paper's millimetres become metres):

- direct kinematics, eqs (1)-(7): P3 is the intersection of the circles of radii a2 and a3
  around the elbows P2 and P4, on the branch with the largest y (+ in eq (6), - in eq (7));
- inverse kinematics, eqs (8)-(12): the pentagon cut into three triangles;
- the analytic Jacobian, eqs (13)-(22), by the chain rule through d, b and h;
- the isotropic point, eq (23), generalised to any symmetric linkage (a1 = a4, a2 = a3):
  cos(theta1_iso) = (sqrt(2) a2 - a5) / (2 a1), theta5_iso = pi - theta1_iso;
- the resolution map of Fig. 6, eq (24): ||dX|| = ||J||_2 ||[dtheta1 dtheta5]|| which for two
  encoders of N counts per turn is ||J||_2 sqrt(2) 2 pi / N;
- the calibration of section III-E, eq (25): the two encoder zero offsets found by
  Levenberg-Marquardt over points acquired while sliding the plate along the four edges of the
  rectangular, mechanically limited workspace.

Two typesetting slips of the paper are corrected here and checked against finite differences
in the tests: eq (14)-(15) print d(x2)/d(theta1) = +a1 sin(theta1) where it is -a1 sin(theta1)
(likewise for x4), and eqs (9) and (11) write ||P1,P3|| for the squared distance.

The frame is the paper's: the z axis through P1 (the origin), P5 at (-a5, 0), joint angles
measured from +x. The workspace rectangle is not given in the paper; the shipped parameter file
documents the one chosen.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from devices.base import (
    ActuatorSpec,
    DeviceError,
    DeviceModel,
    EncoderSpec,
    ForwardSolution,
    NoValidSolutionError,
)
from devices.params_common import DeviceFile, read_device_file
from protocol.schema import Finite, Positive, Strict, invalid

Matrix2 = tuple[tuple[float, float], tuple[float, float]]

#: numerical floor under which a distance or a triangle height counts as zero (m)
DEGENERATE_LENGTH_M = 1e-12


@dataclass(frozen=True, slots=True)
class FiveBarLinks:
    """Link lengths of a planar five-bar, the paper's a = [a1 a2 a3 a4 a5] (m).

    a1 and a4 are the proximal (actuated) links at P1 and P5, a2 and a3 the distal links that
    meet at the tip P3, a5 the ground link from P1 to P5 (P5 = (-a5, 0)).
    """

    a1: float
    a2: float
    a3: float
    a4: float
    a5: float

    def __post_init__(self) -> None:
        for label, value in zip(("a1", "a2", "a3", "a4", "a5"), self.as_tuple(), strict=True):
            if not (math.isfinite(value) and value > 0.0):
                raise DeviceError(f"five-bar link {label} must be a positive length, got {value}")

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        return (self.a1, self.a2, self.a3, self.a4, self.a5)

    # ---- eqs (1)-(7) --------------------------------------------------------------------

    def tip(self, theta1: float, theta5: float) -> tuple[float, float]:
        """P3 = (x3, y3) from the two actuated angles, eqs (1)-(7), largest-y branch."""
        a1, a2, a3, a4, a5 = self.a1, self.a2, self.a3, self.a4, self.a5
        x2 = a1 * math.cos(theta1)  # eq (1)
        y2 = a1 * math.sin(theta1)
        x4 = a4 * math.cos(theta5) - a5  # eq (2)
        y4 = a4 * math.sin(theta5)
        dx = x4 - x2
        dy = y4 - y2
        d = math.hypot(dx, dy)
        if d < DEGENERATE_LENGTH_M:
            raise NoValidSolutionError("five-bar: the elbows P2 and P4 coincide")
        b = (a2 * a2 - a3 * a3 + d * d) / (2.0 * d)  # eq (3), |P2 - Ph|
        h2 = a2 * a2 - b * b  # eq (5), |P3 - Ph|^2
        if h2 < 0.0:
            raise NoValidSolutionError(
                f"five-bar: distal links cannot close (elbow distance {d:.6g} m)"
            )
        h = math.sqrt(h2)
        xh = x2 + b / d * dx  # eq (4)
        yh = y2 + b / d * dy
        return (xh + h / d * dy, yh - h / d * dx)  # eqs (6) and (7), + and - signs

    def tip_candidates(self, theta1: float, theta5: float) -> tuple[tuple[float, float], ...]:
        """Both intersections of eqs (6)-(7): (paper's branch, the other one)."""
        x3, y3 = self.tip(theta1, theta5)
        x2, y2 = self.a1 * math.cos(theta1), self.a1 * math.sin(theta1)
        x4, y4 = self.a4 * math.cos(theta5) - self.a5, self.a4 * math.sin(theta5)
        d = math.hypot(x4 - x2, y4 - y2)
        b = (self.a2**2 - self.a3**2 + d * d) / (2.0 * d)
        xh, yh = x2 + b / d * (x4 - x2), y2 + b / d * (y4 - y2)
        return ((x3, y3), (2.0 * xh - x3, 2.0 * yh - y3))

    # ---- eqs (8)-(12) -------------------------------------------------------------------

    def inverse(self, x3: float, y3: float) -> tuple[float, float]:
        """(theta1, theta5) that put P3 at (x3, y3), eqs (8)-(12), on the working branch."""
        a1, a2, a3, a4, a5 = self.a1, self.a2, self.a3, self.a4, self.a5
        r1_sq = x3 * x3 + y3 * y3  # the paper's ||P1,P3||
        r5_sq = (x3 + a5) ** 2 + y3 * y3  # the paper's ||P5,P3||
        if r1_sq < DEGENERATE_LENGTH_M**2 or r5_sq < DEGENERATE_LENGTH_M**2:
            raise NoValidSolutionError("five-bar: tip on an actuated joint axis")
        cos_alpha1 = (a1 * a1 - a2 * a2 + r1_sq) / (2.0 * a1 * math.sqrt(r1_sq))
        cos_beta5 = (a4 * a4 - a3 * a3 + r5_sq) / (2.0 * a4 * math.sqrt(r5_sq))
        if not (-1.0 < cos_alpha1 < 1.0 and -1.0 < cos_beta5 < 1.0):
            raise NoValidSolutionError(
                f"five-bar: tip ({x3:.6g}, {y3:.6g}) m is out of reach of the linkage"
            )
        alpha1 = math.acos(cos_alpha1)  # eq (9)
        beta1 = math.atan2(y3, -x3)  # eq (10)
        beta5 = math.acos(cos_beta5)  # eq (11)
        alpha5 = math.atan2(y3, x3 + a5)  # eq (12)
        return (math.pi - alpha1 - beta1, alpha5 + beta5)  # eq (8)

    # ---- eqs (13)-(22) ------------------------------------------------------------------

    def jacobian(self, theta1: float, theta5: float) -> Matrix2:
        """d(x3, y3)/d(theta1, theta5), eqs (13)-(22), as ((dx3/dt1, dx3/dt5), (dy3/dt1, dy3/dt5)).

        Eqs (14)-(15) with the sign of d(x2)/d(theta1) and d(x4)/d(theta5) corrected.
        """
        a1, a2, a3, a4, a5 = self.a1, self.a2, self.a3, self.a4, self.a5
        c1, s1 = math.cos(theta1), math.sin(theta1)
        c5, s5 = math.cos(theta5), math.sin(theta5)
        x2, y2 = a1 * c1, a1 * s1
        x4, y4 = a4 * c5 - a5, a4 * s5
        dx, dy = x4 - x2, y4 - y2
        d = math.hypot(dx, dy)
        if d < DEGENERATE_LENGTH_M:
            raise NoValidSolutionError("five-bar: the elbows P2 and P4 coincide")
        k = a2 * a2 - a3 * a3 + d * d
        b = k / (2.0 * d)
        h2 = a2 * a2 - b * b
        if h2 <= DEGENERATE_LENGTH_M**2:
            raise NoValidSolutionError("five-bar: distal links aligned (singular) or open")
        h = math.sqrt(h2)
        columns = []
        # eqs (14)-(16): only the elbow of the moving joint moves
        for dx2, dy2, dx4, dy4 in ((-a1 * s1, a1 * c1, 0.0, 0.0), (0.0, 0.0, -a4 * s5, a4 * c5)):
            ddx, ddy = dx4 - dx2, dy4 - dy2
            dd = (dx * ddx + dy * ddy) / d  # eq (17)
            db = dd - dd * k / (2.0 * d * d)  # eq (18)
            dh = -b * db / h  # eq (16)
            ratio_b = (db * d - dd * b) / (d * d)
            ratio_h = (dh * d - dd * h) / (d * d)
            dyh = dy2 + ratio_b * dy + b / d * ddy  # eq (19)
            dxh = dx2 + ratio_b * dx + b / d * ddx  # eq (20)
            dy3 = dyh - h / d * ddx - ratio_h * dx  # eq (21)
            dx3 = dxh + h / d * ddy + ratio_h * dy  # eq (22)
            columns.append((dx3, dy3))
        (j11, j21), (j12, j22) = columns
        return ((j11, j12), (j21, j22))

    # ---- eq (23) ------------------------------------------------------------------------

    def isotropic_joints(self) -> tuple[float, float]:
        """(theta1_iso, theta5_iso) of eq (23), for a symmetric linkage (a1 = a4, a2 = a3).

        At this configuration the distal links meet at right angles at the tip, which is
        equidistant from P1 and P5: |P2 - P4| = sqrt(2) a2 with P2, P4 mirror images, hence
        cos(theta1) = (sqrt(2) a2 - a5) / (2 a1). For a = [63 75 75 63 25] mm this is the
        paper's arccos(-25/126 + 25 sqrt(2)/42).
        """
        if not (math.isclose(self.a1, self.a4) and math.isclose(self.a2, self.a3)):
            raise DeviceError("eq (23) holds for a symmetric five-bar (a1 = a4, a2 = a3) only")
        cos_theta1 = (math.sqrt(2.0) * self.a2 - self.a5) / (2.0 * self.a1)
        if not -1.0 <= cos_theta1 <= 1.0:
            raise NoValidSolutionError("this five-bar has no isotropic configuration")
        theta1 = math.acos(cos_theta1)
        return (theta1, math.pi - theta1)


def five_bar_points(links: FiveBarLinks, theta1: float, theta5: float) -> list[tuple[float, float]]:
    """P1, P2, P3, P4, P5 of a five-bar in its own frame (m), for drawing."""
    a1, a4, a5 = links.a1, links.a4, links.a5
    p2 = (a1 * math.cos(theta1), a1 * math.sin(theta1))
    p4 = (a4 * math.cos(theta5) - a5, a4 * math.sin(theta5))
    return [(0.0, 0.0), p2, links.tip(theta1, theta5), p4, (-a5, 0.0)]


def condition_2x2(j: Matrix2) -> float:
    """2-norm condition number of a 2x2 matrix in plain floats (inf when singular).

    sigma_max^2 + sigma_min^2 = ||J||_F^2 and sigma_max sigma_min = |det J|.
    """
    (j11, j12), (j21, j22) = j
    frob2 = j11 * j11 + j12 * j12 + j21 * j21 + j22 * j22
    det = abs(j11 * j22 - j12 * j21)
    if det == 0.0:
        return math.inf
    disc = max(frob2 * frob2 - 4.0 * det * det, 0.0)
    return (frob2 + math.sqrt(disc)) / (2.0 * det)


def norm2_2x2(j: Matrix2) -> float:
    """Largest singular value of a 2x2 matrix (the paper's ||J||_2) in plain floats."""
    (j11, j12), (j21, j22) = j
    frob2 = j11 * j11 + j12 * j12 + j21 * j21 + j22 * j22
    det = j11 * j22 - j12 * j21
    disc = max(frob2 * frob2 - 4.0 * det * det, 0.0)
    return math.sqrt(0.5 * (frob2 + math.sqrt(disc)))


@dataclass(frozen=True, slots=True)
class WorkspaceRectangle:
    """The mechanically limited rectangular workspace of section III-E (m)."""

    x_left_m: float
    x_right_m: float
    y_bottom_m: float
    y_top_m: float

    def __post_init__(self) -> None:
        if not (self.x_left_m < self.x_right_m and self.y_bottom_m < self.y_top_m):
            raise DeviceError(f"empty workspace rectangle {self}")

    @property
    def centre(self) -> tuple[float, float]:
        return (0.5 * (self.x_left_m + self.x_right_m), 0.5 * (self.y_bottom_m + self.y_top_m))

    def shrunk(self, fraction: float) -> WorkspaceRectangle:
        """The rectangle with ``fraction`` of each side's length taken off both ends."""
        mx = fraction * (self.x_right_m - self.x_left_m)
        my = fraction * (self.y_top_m - self.y_bottom_m)
        return WorkspaceRectangle(
            self.x_left_m + mx, self.x_right_m - mx, self.y_bottom_m + my, self.y_top_m - my
        )

    def contains(self, x: float, y: float) -> bool:
        return self.x_left_m <= x <= self.x_right_m and self.y_bottom_m <= y <= self.y_top_m


@dataclass(frozen=True, slots=True)
class IsotropicPoint:
    """A configuration of least condition number, found numerically."""

    tip_m: tuple[float, float]
    joints_rad: tuple[float, float]
    condition: float


@dataclass(frozen=True, slots=True)
class ResolutionMap:
    """The ideal tip resolution of Fig. 6 on a grid: ``resolution_m[i, j]`` at
    (``x_m[j]``, ``y_m[i]``), NaN where the linkage cannot reach."""

    x_m: np.ndarray
    y_m: np.ndarray
    resolution_m: np.ndarray


# ---- the parameter file ------------------------------------------------------------------


class WorkspaceMm(Strict, frozen=True, kw_only=True):
    """A ``[workspace_mm]`` table: the rectangle's sides in mm."""

    x_left: Finite
    x_right: Finite
    y_bottom: Finite
    y_top: Finite

    def __post_init__(self) -> None:
        if not self.x_left < self.x_right:
            raise invalid("x_left", f"must be < x_right, got {self.x_left:g} and {self.x_right:g}")
        if not self.y_bottom < self.y_top:
            raise invalid("y_bottom", f"must be < y_top, got {self.y_bottom:g} and {self.y_top:g}")

    def rectangle(self) -> WorkspaceRectangle:
        """The rectangle in m."""
        return WorkspaceRectangle(
            self.x_left * 1e-3, self.x_right * 1e-3, self.y_bottom * 1e-3, self.y_top * 1e-3
        )


#: five link lengths a1..a5 (the paper's a), in mm in the file
LinksMm = tuple[Positive, Positive, Positive, Positive, Positive]


class PantographFile(DeviceFile, frozen=True, kw_only=True):
    """A Pantograph Mk-II parameter file: two revolute joints (theta1, theta5)."""

    n_joints = 2

    links_mm: LinksMm
    workspace_mm: WorkspaceMm


class Pantograph(DeviceModel):
    """The Pantograph Mk-II device model: joints (theta1, theta5), tip (x3, y3) in metres."""

    name = "pantograph"
    n_joints = 2
    task_dim = 2

    def __init__(
        self,
        links: FiveBarLinks,
        workspace: WorkspaceRectangle,
        encoders: Sequence[EncoderSpec],
        actuators: Sequence[ActuatorSpec],
        joint_limits: Sequence[tuple[float, float]],
        name: str | None = None,
    ) -> None:
        super().__init__(encoders, actuators, joint_limits)
        self.links = links
        self.workspace = workspace
        if name is not None:
            self.name = name

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> Pantograph:
        """Build from a parameter table (see ``params/pantograph.toml``, ``PantographFile``);
        a DeviceError names the key."""
        f = read_device_file(params, PantographFile)
        links = FiveBarLinks(*(a * 1e-3 for a in f.links_mm))
        encoders, actuators, limits = f.joint_parts()
        return cls(links, f.workspace_mm.rectangle(), encoders, actuators, limits, name=f.name)

    # ---- kinematics ---------------------------------------------------------------------

    def tip(self, q: Sequence[float]) -> tuple[float, float]:
        """Tip (x3, y3) in metres, plain floats (hot path)."""
        return self.links.tip(q[0], q[1])

    def link_points(self, q: Sequence[float]) -> list[list[tuple[float, float]]]:
        """The five-bar for drawing (m): P1, elbow P2, tip P3, elbow P4, P5 (eqs (1)-(2))."""
        return [five_bar_points(self.links, q[0], q[1])]

    def forward(self, q: Sequence[float]) -> ForwardSolution:
        theta1, theta5 = float(q[0]), float(q[1])
        return ForwardSolution(
            tip=self.links.tip(theta1, theta5),
            candidates=self.links.tip_candidates(theta1, theta5),
        )

    def inverse(self, tip: Sequence[float]) -> tuple[float, float]:
        return self.links.inverse(float(tip[0]), float(tip[1]))

    def tip_jacobian(self, q: Sequence[float]) -> np.ndarray:
        return np.array(self.links.jacobian(float(q[0]), float(q[1])))

    def jacobian_floats(self, q: Sequence[float]) -> Matrix2:
        """``jacobian(q)`` (eqs (13)-(22)) as nested tuples of plain floats (hot path)."""
        return self.links.jacobian(float(q[0]), float(q[1]))

    def condition_number(self, q: Sequence[float]) -> float:
        try:
            return condition_2x2(self.links.jacobian(q[0], q[1]))
        except NoValidSolutionError:
            return math.inf

    def joint_torques(self, q: Sequence[float], force: Sequence[float]) -> tuple[float, float]:
        """tau = J^T F (N*m from N), faded out near singularities; plain floats (hot path)."""
        try:
            j = self.links.jacobian(q[0], q[1])
        except NoValidSolutionError:
            return (0.0, 0.0)
        scale = self.force_scale(condition_2x2(j))
        (j11, j12), (j21, j22) = j
        fx, fy = float(force[0]), float(force[1])
        return ((j11 * fx + j21 * fy) * scale, (j12 * fx + j22 * fy) * scale)

    def home(self) -> tuple[float, float]:
        """The joints at the centre of the workspace rectangle."""
        return self.links.inverse(*self.workspace.centre)

    def sample_joints(self, rng: np.random.Generator, n: int, margin: float = 0.1) -> np.ndarray:
        """n configurations whose tips are uniform in the workspace rectangle shrunk by
        ``margin`` (a box in joint space would leave the rectangle and even the reach)."""
        box = self.workspace.shrunk(margin)
        xs = rng.uniform(box.x_left_m, box.x_right_m, size=n)
        ys = rng.uniform(box.y_bottom_m, box.y_top_m, size=n)
        return np.array([self.links.inverse(x, y) for x, y in zip(xs, ys, strict=True)])

    # ---- conditioning and resolution (section III-D) ------------------------------------

    def isotropic_joints(self) -> tuple[float, float]:
        """Eq (23)."""
        return self.links.isotropic_joints()

    def find_isotropic_point(self, start_m: Sequence[float] | None = None) -> IsotropicPoint:
        """The tip of least condition number near ``start_m`` (default: workspace centre),
        found by Nelder-Mead on cond(J) over the tip position; to compare with eq (23)."""
        x0 = np.asarray(self.workspace.centre if start_m is None else start_m, dtype=float)

        def cond_at(p: np.ndarray) -> float:
            try:
                q = self.links.inverse(float(p[0]), float(p[1]))
                return condition_2x2(self.links.jacobian(*q))
            except NoValidSolutionError:
                return 1e9

        from scipy.optimize import minimize  # only here: importing scipy costs 0.5 s

        scale = self.links.a2
        result = minimize(
            lambda u: cond_at(x0 + scale * u),
            np.zeros(2),
            method="Nelder-Mead",
            options={
                "xatol": 1e-10,
                "fatol": 1e-13,
                "maxiter": 4000,
                "initial_simplex": [[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]],
            },
        )
        tip = x0 + scale * result.x
        joints = self.links.inverse(float(tip[0]), float(tip[1]))
        return IsotropicPoint(
            tip_m=(float(tip[0]), float(tip[1])), joints_rad=joints, condition=float(result.fun)
        )

    def joint_resolution_rad(self) -> tuple[float, float]:
        """One count of each encoder as a joint angle (rad)."""
        return tuple(abs(e.units_per_count) for e in self.encoders)  # type: ignore[return-value]

    def resolution(self, q: Sequence[float]) -> float:
        """Ideal tip resolution at q (m), eq (24): ||J||_2 ||[dtheta1 dtheta5]||; for two
        N-count encoders ||J||_2 sqrt(2) 2 pi / N (Fig. 6)."""
        return norm2_2x2(self.links.jacobian(q[0], q[1])) * math.hypot(*self.joint_resolution_rad())

    def resolution_map(
        self, nx: int = 41, ny: int = 31, region: WorkspaceRectangle | None = None
    ) -> ResolutionMap:
        """Fig. 6: the resolution of eq (24) on an nx-by-ny grid over ``region`` (default the
        workspace rectangle)."""
        r = self.workspace if region is None else region
        xs = np.linspace(r.x_left_m, r.x_right_m, nx)
        ys = np.linspace(r.y_bottom_m, r.y_top_m, ny)
        out = np.full((ny, nx), np.nan)
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                try:
                    out[i, j] = self.resolution(self.links.inverse(float(x), float(y)))
                except NoValidSolutionError:
                    pass
        return ResolutionMap(x_m=xs, y_m=ys, resolution_m=out)

    # ---- calibration (section III-E) ----------------------------------------------------

    def with_offsets(self, offsets_rad: Sequence[float]) -> Pantograph:
        """A copy whose encoders read theta + theta0 for the zero offsets theta0 of eq (25):
        the encoders' ``offset_counts`` move by -theta0 / (rad per count)."""
        encoders = tuple(
            replace(e, offset_counts=e.offset_counts - round(t0 / e.units_per_count))
            for e, t0 in zip(self.encoders, offsets_rad, strict=True)
        )
        return Pantograph(
            self.links, self.workspace, encoders, self.actuators, self.joint_limits, self.name
        )


# ---- calibration, eq (25) -------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class EdgeMeasurements:
    """Joint angles (rad, as read from uncalibrated encoders) acquired while sliding the tip
    along each workspace edge: bottom (y = y_bottom), right (x = x_right), top (y = y_top),
    left (x = x_left)."""

    bottom: tuple[tuple[float, float], ...]
    right: tuple[tuple[float, float], ...]
    top: tuple[tuple[float, float], ...]
    left: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        if sum(map(len, (self.bottom, self.right, self.top, self.left))) < 2:
            raise DeviceError("calibration needs at least two edge points")


@dataclass(frozen=True, slots=True)
class CalibrationResult:
    """Zero offsets theta0 of eq (25): true angle = measured angle + theta0."""

    offsets_rad: tuple[float, float]
    rms_residual_m: float
    n_points: int
    converged: bool


def rough_offsets(
    links: FiveBarLinks,
    workspace: WorkspaceRectangle,
    corner_measurement: Sequence[float],
) -> tuple[float, float]:
    """The first manoeuvre of section III-E: the tip held at the bottom-left corner gives
    theta0 = IK(corner) - measured, the starting point of the Levenberg-Marquardt search."""
    t1, t5 = links.inverse(workspace.x_left_m, workspace.y_bottom_m)
    return (t1 - corner_measurement[0], t5 - corner_measurement[1])


def calibrate_offsets(
    links: FiveBarLinks,
    workspace: WorkspaceRectangle,
    edges: EdgeMeasurements,
    initial_rad: Sequence[float] = (0.0, 0.0),
) -> CalibrationResult:
    """Minimise E of eq (25) over (theta1_0, theta5_0) with Levenberg-Marquardt
    (``scipy.optimize.least_squares(method="lm")``) and the analytic Jacobian."""
    # (measured joints, coordinate index 0 = x / 1 = y, known edge value)
    rows: list[tuple[float, float, int, float]] = []
    for pts, axis, value in (
        (edges.bottom, 1, workspace.y_bottom_m),
        (edges.right, 0, workspace.x_right_m),
        (edges.top, 1, workspace.y_top_m),
        (edges.left, 0, workspace.x_left_m),
    ):
        rows.extend((float(t1), float(t5), axis, value) for t1, t5 in pts)
    t1s = np.array([r[0] for r in rows])
    t5s = np.array([r[1] for r in rows])
    axes = np.array([r[2] for r in rows])
    values = np.array([r[3] for r in rows])

    def residuals(theta0: np.ndarray) -> np.ndarray:
        out = np.empty(len(rows))
        for i in range(len(rows)):
            try:
                p = links.tip(t1s[i] + theta0[0], t5s[i] + theta0[1])
            except NoValidSolutionError:
                out[i] = links.a2 + links.a3  # out of reach: a large, finite penalty
                continue
            out[i] = values[i] - p[axes[i]]
        return out

    def jac(theta0: np.ndarray) -> np.ndarray:
        out = np.zeros((len(rows), 2))
        for i in range(len(rows)):
            try:
                j = links.jacobian(t1s[i] + theta0[0], t5s[i] + theta0[1])
            except NoValidSolutionError:
                continue
            out[i, 0] = -j[axes[i]][0]
            out[i, 1] = -j[axes[i]][1]
        return out

    from scipy.optimize import least_squares  # only here: importing scipy costs 0.5 s

    sol = least_squares(
        residuals, np.asarray(initial_rad, dtype=float), jac=jac, method="lm", xtol=1e-12
    )
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    return CalibrationResult(
        offsets_rad=(float(sol.x[0]), float(sol.x[1])),
        rms_residual_m=rms,
        n_points=len(rows),
        converged=bool(sol.success),
    )
