"""The 3-DOF serial planar robot of the planar-robot report (three Dynamixel XC330-M288-T joints).

- Appendix 1 (forward kinematics): the tips of arms 1, 2 and 3 are the partial sums of
  l_j (cos(q_1 + ... + q_j), sin(q_1 + ... + q_j)); the end effector is arm 3's tip (x, y).
- Appendix 2: the 2x3 Jacobian J of the end effector.
- Eq. (4)-(5), section II.E: damped least squares, qdot = J* clamp(dx) with
  J* = W^-1 J^T (J W^-1 J^T + k^2 I)^-1 (W diagonal joint weights, k the damping) and
  clamp(dx) limiting ||dx|| to d_max. ``dls_step`` is one such step; ``inverse`` iterates it
  (the paper's task-space controller uses it as a velocity command, we also use it as an IK
  solver).
- Eq. (1), (6): tau = K_i i = J^T f; K_i = 1.487 N*m/A, the paper's calibration (section
  III.E, Fig. 13). With l = 0.1 m per arm this reproduces Table IV (202/134/67 mA per newton
  at q = 0, force orthogonal to the arms), which is how the arm lengths were inferred.
- Eq. (2) with Table II: friction current i_f = c1 qdot + c2 sign(qdot), qdot in deg/s and
  i in mA as in the paper; converted here to SI once, at construction.
- The 500 mA current limit (section II.G, Table IV) is the actuators' ``current_limit_a``.

The workspace is a half-disc of radius 300 mm (Fig. 1) inside its 300 x 600 mm bounding box;
we put the base at the middle of the box's long side with the disc on the x >= 0 side, so
that the straight arm of Table IV (q = 0, along +x) points into the workspace.

Because tau = J^T f stays bounded everywhere (|tau| <= ||J|| |f|), a singular configuration
(straight arm) does not need the base class's condition-number fade-out: the structure simply
carries the force component along the arm. ``force_scale`` is therefore 1.

Units SI inside: m, rad, rad/s, N, N*m, A.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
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
from devices.params_common import DeviceFile, given, read_device_file
from protocol.schema import Count, Finite, NonNegative, Positive, Strict, invalid

#: Table II's coefficients are per degree per second and in milliamps
_MA = 1e-3
_PER_DEG_S = 180.0 / math.pi  # (1 / (deg/s)) in 1 / (rad/s)


@dataclass(frozen=True, slots=True)
class FrictionModel:
    """Eq. (2): tau_f = K_i (c1 qdot + c2 sign(qdot)) per joint, in SI.

    ``viscous_a_per_rad_s`` is c1 and ``coulomb_a`` is c2, converted from Table II's
    mA/(deg/s) and mA by ``from_table``.
    """

    viscous_a_per_rad_s: tuple[float, ...]
    coulomb_a: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.viscous_a_per_rad_s) != len(self.coulomb_a):
            raise DeviceError("planar3 friction: c1 and c2 need one value per joint")
        for c in (*self.viscous_a_per_rad_s, *self.coulomb_a):
            if not (math.isfinite(c) and c >= 0):
                raise DeviceError(
                    f"planar3 friction: coefficients must be finite and >= 0, got {c}"
                )

    @classmethod
    def from_table(cls, c1_ma_per_deg_s: Sequence[float], c2_ma: Sequence[float]) -> FrictionModel:
        """From the paper's units (Table II): c1 in mA per deg/s, c2 in mA."""
        return cls(
            tuple(float(c) * _MA * _PER_DEG_S for c in c1_ma_per_deg_s),
            tuple(float(c) * _MA for c in c2_ma),
        )

    def currents_a(self, qdot: Sequence[float]) -> tuple[float, ...]:
        """Friction currents (A) at joint velocities ``qdot`` (rad/s); sign(0) = 0."""
        out = []
        for c1, c2, v in zip(self.viscous_a_per_rad_s, self.coulomb_a, qdot, strict=True):
            sign = (v > 0) - (v < 0)
            out.append(c1 * v + c2 * sign)
        return tuple(out)


@dataclass(frozen=True, slots=True)
class DlsSettings:
    """Eq. (4)-(5): joint weights W (diagonal), damping k (m) and step clamp d_max (m), plus
    the IK iteration's tolerance (m), iteration budget per seed, and the seeds (rad) tried in
    turn when no seed is given (DLS is a local method: a target behind a joint limit from one
    seed is reached from another)."""

    joint_weights: tuple[float, float, float] = (1.0, 1.0, 1.0)
    damping_m: float = 0.01
    max_step_m: float = 0.01
    tolerance_m: float = 1e-6
    max_iterations: int = 500
    #: give a seed up after this many iterations without a new best residual
    stall_iterations: int = 50
    seeds_rad: tuple[tuple[float, float, float], ...] = (
        (-math.pi / 3, 2 * math.pi / 3, -math.pi / 3),
        (math.pi / 3, -2 * math.pi / 3, math.pi / 3),
    )

    def __post_init__(self) -> None:
        if len(self.joint_weights) != 3 or not all(
            w > 0 and math.isfinite(w) for w in self.joint_weights
        ):
            raise DeviceError(
                f"planar3 DLS: 3 positive joint weights needed, got {self.joint_weights}"
            )
        if not (self.damping_m > 0 and self.max_step_m > 0 and self.tolerance_m > 0):
            raise DeviceError("planar3 DLS: damping, max step and tolerance must be positive")
        if self.max_iterations < 1 or self.stall_iterations < 1:
            raise DeviceError("planar3 DLS: iteration counts must be >= 1")
        if not self.seeds_rad or any(len(seed) != 3 for seed in self.seeds_rad):
            raise DeviceError("planar3 DLS: need at least one seed of 3 joint angles")


# ---- the parameter file ----------------------------------------------------------------


Three = tuple[Finite, Finite, Finite]


class GeometryTable(Strict, frozen=True, kw_only=True):
    """``[geometry]``: the three arm lengths and the workspace half-disc's radius (m)."""

    link_lengths_m: tuple[Positive, Positive, Positive]
    workspace_radius_m: Positive

    def __post_init__(self) -> None:
        reach = sum(self.link_lengths_m)
        if self.workspace_radius_m > reach:
            raise invalid(
                "workspace_radius_m",
                f"must be within the arm's reach {reach:g} m, got {self.workspace_radius_m:g}",
            )


class FrictionTable(Strict, frozen=True, kw_only=True):
    """``[friction]``: Table II's c1 (mA per deg/s) and c2 (mA), one per joint."""

    c1_ma_per_deg_s: tuple[NonNegative, NonNegative, NonNegative]
    c2_ma: tuple[NonNegative, NonNegative, NonNegative]


class IkTable(Strict, frozen=True, kw_only=True):
    """``[ik]``: ``DlsSettings`` (eq. (4)-(5)), each key optional (its default), the seeds in
    degrees."""

    joint_weights: tuple[Positive, Positive, Positive] | None = None
    damping_m: Positive | None = None
    max_step_m: Positive | None = None
    tolerance_m: Positive | None = None
    max_iterations: Count | None = None
    stall_iterations: Count | None = None
    seeds_deg: tuple[Three, ...] | None = None

    def __post_init__(self) -> None:
        if self.seeds_deg is not None and not self.seeds_deg:
            raise invalid("seeds_deg", "must be an array of [q0, q1, q2] arrays")

    def settings(self) -> DlsSettings:
        """The ``DlsSettings`` of this table: the keys given, the defaults for the rest."""
        values = given(self)
        if values.pop("seeds_deg", None) is not None:
            values["seeds_rad"] = self.seeds_rad()
        return DlsSettings(**values)

    def seeds_rad(self) -> tuple[tuple[float, float, float], ...] | None:
        """The seeds given, in rad (None: not given)."""
        if self.seeds_deg is None:
            return None
        return tuple(
            (math.radians(a), math.radians(b), math.radians(c)) for a, b, c in self.seeds_deg
        )


class Planar3File(DeviceFile, frozen=True, kw_only=True):
    """A planar-robot parameter file: three revolute joints."""

    n_joints = 3

    geometry: GeometryTable
    friction: FrictionTable
    ik: IkTable = IkTable()

    def __post_init__(self) -> None:
        super().__post_init__()
        limits = [j.joint_limits() for j in self.joints]
        seeds = self.ik.seeds_rad() or DlsSettings().seeds_rad
        for i, seed in enumerate(seeds):
            for j, (x, (lo, hi)) in enumerate(zip(seed, limits, strict=True)):
                if not lo <= x <= hi:
                    raise invalid(
                        f"ik.seeds_deg[{i}][{j}]",
                        f"= {math.degrees(x):g} deg is outside joints[{j}]'s limits "
                        f"[{math.degrees(lo):g}, {math.degrees(hi):g}] deg",
                    )


class Planar3R(DeviceModel):
    """3-DOF serial planar arm, end-effector (x, y) in metres (planar-robot report)."""

    name = "planar3"
    n_joints = 3
    task_dim = 2

    def __init__(
        self,
        encoders: Sequence[EncoderSpec],
        actuators: Sequence[ActuatorSpec],
        joint_limits: Sequence[tuple[float, float]],
        link_lengths_m: Sequence[float],
        workspace_radius_m: float,
        friction: FrictionModel,
        dls: DlsSettings | None = None,
    ) -> None:
        super().__init__(encoders, actuators, joint_limits)
        if len(link_lengths_m) != 3 or not all(l > 0 and math.isfinite(l) for l in link_lengths_m):
            raise DeviceError(f"planar3: 3 positive link lengths needed, got {link_lengths_m}")
        if not (0 < workspace_radius_m <= sum(link_lengths_m)):
            raise DeviceError(
                f"planar3: workspace radius {workspace_radius_m} m must be positive and within "
                f"the arm's reach {sum(link_lengths_m)} m"
            )
        if len(friction.coulomb_a) != 3:
            raise DeviceError("planar3: friction model needs 3 joints")
        self.link_lengths = tuple(float(l) for l in link_lengths_m)
        self.workspace_radius = float(workspace_radius_m)
        self.friction = friction
        self.dls = dls if dls is not None else DlsSettings()
        for seed in self.dls.seeds_rad:
            self.check_joint_limits(seed)

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> Planar3R:
        """Build from a parameter table (see ``params/planar3.toml``, ``Planar3File``); a
        DeviceError names the key."""
        f = read_device_file(params, Planar3File)
        encoders, actuators, limits = f.joint_parts()
        friction = FrictionModel.from_table(f.friction.c1_ma_per_deg_s, f.friction.c2_ma)
        radius = f.geometry.workspace_radius_m
        links = f.geometry.link_lengths_m
        return cls(encoders, actuators, limits, links, radius, friction, f.ik.settings())

    # ---- kinematics: appendix 1 and 2 -----------------------------------------------------

    def link_tips(self, q: Sequence[float]) -> tuple[tuple[float, float], ...]:
        """Appendix 1: the tips of arms 1, 2 and 3 (m)."""
        x = y = angle = 0.0
        tips = []
        for length, qi in zip(self.link_lengths, q, strict=True):
            angle += qi
            x += length * math.cos(angle)
            y += length * math.sin(angle)
            tips.append((x, y))
        return tuple(tips)

    def link_points(self, q: Sequence[float]) -> list[list[tuple[float, float]]]:
        """The arm for drawing (m): the base joint, then the tips of arms 1, 2 and 3."""
        return [[(0.0, 0.0), *self.link_tips(q)]]

    def tip(self, q: Sequence[float]) -> tuple[float, ...]:
        """End effector (x, y), m. Hot path: plain floats."""
        l1, l2, l3 = self.link_lengths
        a1 = q[0]
        a2 = a1 + q[1]
        a3 = a2 + q[2]
        return (
            l1 * math.cos(a1) + l2 * math.cos(a2) + l3 * math.cos(a3),
            l1 * math.sin(a1) + l2 * math.sin(a2) + l3 * math.sin(a3),
        )

    def forward(self, q: Sequence[float]) -> ForwardSolution:
        tip = self.tip(q)
        return ForwardSolution(tip=tip, candidates=(tip,))

    def _jacobian_rows(
        self, q: Sequence[float]
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Appendix 2, as plain floats: (d x / d q, d y / d q)."""
        l1, l2, l3 = self.link_lengths
        a1 = q[0]
        a2 = a1 + q[1]
        a3 = a2 + q[2]
        s3, c3 = l3 * math.sin(a3), l3 * math.cos(a3)
        s2, c2 = l2 * math.sin(a2) + s3, l2 * math.cos(a2) + c3
        s1, c1 = l1 * math.sin(a1) + s2, l1 * math.cos(a1) + c2
        return (-s1, -s2, -s3), (c1, c2, c3)

    def tip_jacobian(self, q: Sequence[float]) -> np.ndarray:
        return np.array(self._jacobian_rows(q))

    def joint_torques(self, q: Sequence[float], force: Sequence[float]) -> tuple[float, ...]:
        """Eq. (6): tau = J^T f, plain floats, no fade-out (see module docstring)."""
        jx, jy = self._jacobian_rows(q)
        fx, fy = force[0], force[1]
        return (jx[0] * fx + jy[0] * fy, jx[1] * fx + jy[1] * fy, jx[2] * fx + jy[2] * fy)

    def force_scale(self, condition: float) -> float:
        """Always 1: tau = J^T f is bounded at every configuration, singular ones included."""
        return 1.0

    # ---- workspace ----------------------------------------------------------------------------

    def in_workspace(self, tip: Sequence[float]) -> bool:
        """Inside the 300 mm half-disc x >= 0 (Fig. 1)."""
        x, y = float(tip[0]), float(tip[1])
        return x >= 0.0 and math.hypot(x, y) <= self.workspace_radius

    # ---- damped least squares, eq. (4)-(5) --------------------------------------------------

    def dls_step(
        self,
        q: Sequence[float],
        dx: Sequence[float],
        locked: Sequence[bool] = (False, False, False),
    ) -> tuple[float, float, float]:
        """One step of eq. (4): J* clamp(dx), with J* = W^-1 J^T (J W^-1 J^T + k^2 I)^-1.

        A ``locked`` joint gets an infinite weight (W^-1 entry 0), so it does not move; the IK
        solver locks joints that sit at a limit. The step is bounded wherever q is:
        ||dq|| <= d_max / (2 k sqrt(min w)) (the damped inverse's largest gain is 1 / (2k) in
        the W-weighted norm)."""
        s = self.dls
        dxx, dxy = float(dx[0]), float(dx[1])
        norm = math.hypot(dxx, dxy)
        if norm >= s.max_step_m:  # eq. (5)
            dxx, dxy = dxx * s.max_step_m / norm, dxy * s.max_step_m / norm
        jx, jy = self._jacobian_rows(q)
        winv = [0.0 if lock else 1.0 / w for w, lock in zip(s.joint_weights, locked, strict=True)]
        k2 = s.damping_m * s.damping_m
        a = sum(jx[i] * jx[i] * winv[i] for i in range(3)) + k2
        b = sum(jx[i] * jy[i] * winv[i] for i in range(3))
        d = sum(jy[i] * jy[i] * winv[i] for i in range(3)) + k2
        det = a * d - b * b  # >= k^4 > 0: the damping keeps it invertible
        ux = (d * dxx - b * dxy) / det
        uy = (a * dxy - b * dxx) / det
        return tuple(winv[i] * (jx[i] * ux + jy[i] * uy) for i in range(3))  # type: ignore[return-value]

    def inverse(
        self, tip: Sequence[float], seed: Sequence[float] | None = None
    ) -> tuple[float, ...]:
        """Iterate ``dls_step`` until the tip is within the tolerance of ``tip``, keeping the
        joints inside their limits, from ``seed`` (a tracking controller passes the current
        configuration) or else from each configured seed in turn. Raises NoValidSolutionError
        outside the half-disc workspace or without convergence."""
        if len(tip) != 2:
            raise DeviceError(f"planar3: a tip position has 2 coordinates, got {len(tip)}")
        tx, ty = float(tip[0]), float(tip[1])
        if not (math.isfinite(tx) and math.isfinite(ty)) or not self.in_workspace((tx, ty)):
            raise NoValidSolutionError(
                f"planar3: ({tx:.6g}, {ty:.6g}) m is outside the workspace, the half-disc x >= 0 "
                f"of radius {self.workspace_radius:.6g} m"
            )
        seeds = self.dls.seeds_rad if seed is None else (tuple(float(x) for x in seed),)
        best = math.inf
        for start in seeds:
            q, err = self._solve_from(start, tx, ty)
            if q is not None:
                return q
            best = min(best, err)
        raise NoValidSolutionError(
            f"planar3: damped least squares did not reach ({tx:.6g}, {ty:.6g}) m from "
            f"{len(seeds)} seed(s) (best residual {best:.3g} m; near the reach boundary the arm "
            "is singular and the damping slows convergence)"
        )

    def _solve_from(
        self, start: Sequence[float], tx: float, ty: float
    ) -> tuple[tuple[float, ...] | None, float]:
        """DLS iteration from one seed: (solution or None, best residual)."""
        s = self.dls
        limits = self.joint_limits
        q = [min(hi, max(lo, float(x))) for x, (lo, hi) in zip(start, limits, strict=True)]
        best, best_at = math.inf, 0
        for n in range(s.max_iterations):
            x, y = self.tip(q)
            err = math.hypot(tx - x, ty - y)
            if err <= s.tolerance_m:
                return tuple(q), err
            if err < best:
                best, best_at = err, n
            elif n - best_at > s.stall_iterations:
                break
            q = self._limited_step(q, (tx - x, ty - y), limits)
        return None, best

    def _limited_step(
        self, q: list[float], dx: tuple[float, float], limits: Sequence[tuple[float, float]]
    ) -> list[float]:
        """A DLS step that respects the joint limits: a joint the step would push past a limit
        is parked on it and locked, and the step is recomputed for the others."""
        locked = [False, False, False]
        for _ in range(3):
            step = self.dls_step(q, dx, locked)
            over = [
                not lock and not (lo <= qi + dq <= hi)
                for qi, dq, (lo, hi), lock in zip(q, step, limits, locked, strict=True)
            ]
            if not any(over):
                break
            for i, is_over in enumerate(over):
                if is_over:
                    lo, hi = limits[i]
                    q[i] = hi if q[i] + step[i] > hi else lo
                    locked[i] = True
        return [min(hi, max(lo, qi + dq)) for qi, dq, (lo, hi) in zip(q, step, limits, strict=True)]

    def home(self) -> tuple[float, ...]:
        """The first DLS seed: a bent, well-conditioned configuration (the middle of the
        joint ranges is the straight, singular arm)."""
        return tuple(self.dls.seeds_rad[0])

    # ---- actuators: eq. (1), (2), Table II ----------------------------------------------------

    def friction_torques(self, qdot: Sequence[float]) -> tuple[float, ...]:
        """Eq. (2): torques (N*m) the motors spend against friction at ``qdot`` (rad/s)."""
        currents = self.friction.currents_a(qdot)
        return tuple(
            a.torque_constant_nm_per_a * i for a, i in zip(self.actuators, currents, strict=True)
        )

    def currents_for_torques(self, tau: Sequence[float]) -> tuple[float, ...]:
        """Eq. (1) inverted: motor currents (A), not limited."""
        return tuple(a.torque_to_current(t) for a, t in zip(self.actuators, tau, strict=True))

    def max_force_along(self, q: Sequence[float], direction: Sequence[float]) -> float:
        """The largest |f| (N) along ``direction`` that keeps every motor within its current
        limit (Table IV: 2.5 N orthogonal to the straight arm for 500 mA)."""
        dx, dy = float(direction[0]), float(direction[1])
        norm = math.hypot(dx, dy)
        if norm == 0:
            raise DeviceError("planar3: force direction must be non-zero")
        tau = self.joint_torques(q, (dx / norm, dy / norm))
        best = math.inf
        for a, t in zip(self.actuators, tau, strict=True):
            if t != 0:
                best = min(best, a.current_limit_a * a.torque_constant_nm_per_a / abs(t))
        return best
