"""SPBS: the 4-DOF hybrid spherical haptic device of the SPBS paper (section 2).

A spherical 3-DOF parallel platform (three revolute actuators theta1..theta3, all nine revolute
axes through the centre O) carries an off-centre handle on a prismatic joint d. Geometry:
alpha1 = alpha2 = 90 deg, gamma1 = 120 deg, gamma2 = 90 deg, eta = 0/120/240 deg; the closed
forms below hold only for it, so these are constants of the family, not parameters.

Joints ``q = (theta1, theta2, theta3, d)`` in rad, rad, rad, m. Tip: ``(L + d) h`` with L the
handle length (0.35 m, section 4.2) and ``h`` the handle axis in the world frame.

Equations implemented (numbers are the paper's):
- eq (2) (lost from the text, rebuilt from eq (3)): actuator axes ``u_i = (0, -sin eta_i,
  cos eta_i)``, coplanar in y-z; eq (3) is w_i rotated by +theta_i about u_i, so
  ``dw_i/dtheta_i = u_i x w_i`` (this sign is the one that makes eq (30) hold);
- eq (3) link axes w_i, eq (4) the X-Y-Z fixed-angle matrix Q, eq (5) ``v_i = Q e_i``: the
  platform axes are Q's columns;
- inverse kinematics eqs (8)-(10) (``joint_angles_from_orientation``);
- forward kinematics eqs (11)-(28) (``orientation_candidates``), up to eight rotations, and
  the selection rule v1x > 0, v2x > 0, v3x > 0, v1z < 0 (``select_orientation``);
- Jacobian eqs (29)-(32): ``A omega = B theta_dot``, ``J = B^-1 A``; eq (34) the fixed-angle
  rate matrix R and eq (35) ``theta_dot = J R phi_dot``;
- statics eqs (36)-(39): ``w = r x F``, ``tau = J^-T w``, the handle force ``F . h`` apart.

Interpretation of the paper's conventions (checked against Table 1, see
``tests/devices/test_spbs.py``):
- Eqs (10), (13) and (19) carry sign typos. With eq (3) as printed and eta3 = 240 deg,
  ``w3 . v3 = 0`` gives ``tan theta3 = -(sqrt3 v3z + v3y) / (2 v3x)`` (eq (10) drops the minus),
  eq (13)'s first bracket is Q's ``c1 s2 c3 + s1 s3`` and eq (19)'s last term is
  ``-sqrt3/2 c(theta3) c(phi2)``. The coefficients C1..C3 of eqs (23)-(25) as printed agree with
  the corrected equations, not with the printed eq (19), and so does Table 1.
- Rows of A and B are in actuator order (row i belongs to leg i), ``J = B^-1 A`` exactly as
  eq (30); the selected candidate of Table 1's angles gives Table 1's J to 3 decimals. The four
  sign-flipped variants of one orientation (two platform axes reversed) give the same J; the
  other assembly mode does not.
- The eight candidates are two assembly modes x four sign variants (eq (5) only fixes each
  v_i up to sign). Eq (14)'s two branches of phi1 describe the same rotations, so the code
  fixes phi1 = theta1 and enumerates the two roots of eq (22) (mod pi) and the sign variants.
  v_ix = 0 happens exactly when v_i = +-u_i, a serial singularity of leg i (B_ii = 0), so the
  rule's region is bounded by singularities and the fade-out acts before it is left.
- Handle axis: at home (all motor angles zero, section 4.2) the selected platform has
  ``v_ix = 1/sqrt3`` for all three axes, so "tool along +x at home" (section 4.3) puts the
  handle along ``h_p = (1, 1, 1)/sqrt3`` in the platform frame (computed as the first row of the
  home Q). Table 1's r = [0.0748, 0.0250, -0.00797] lies on that axis (0.0793 m from O) to
  within 1e-4 rad, which confirms it.
- Table 1's tau comes out within 0.25 % of the table (the table's own J rounded to 3 decimals
  reproduces it no better); w is r x F.
- IK from a tip position leaves the roll about the handle free (4 joints, 3 coordinates).
  ``inverse`` takes ``roll`` (rad, default 0): 0 is the shortest rotation of the home platform
  that turns +x onto the handle direction, then ``roll`` about the handle.

Two paths (``base``): ``tip`` and ``joint_torques`` are plain floats (3x3 solves by Cramer's
rule as triple products); ``forward``, ``jacobian``, ``tip_jacobian`` return numpy arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from devices.base import (
    ActuatorSpec,
    DeviceError,
    DeviceModel,
    EncoderSpec,
    ForwardSolution,
    NoValidSolutionError,
    SingularityError,
)
from devices.params_common import DeviceFile, read_device_file
from protocol.schema import Finite, Positive, Strict, invalid

# ---- geometry of the family (section 2.1) -------------------------------------------------

SQRT3 = math.sqrt(3.0)
HALF_SQRT3 = 0.5 * SQRT3
#: eta_i, angle from u_1 to u_i (section 2.1): 0, 120, 240 deg
ETA_RAD = (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)
#: (cos eta_i, sin eta_i), exact
ETA_COS_SIN = ((1.0, 0.0), (-0.5, HALF_SQRT3), (-0.5, -HALF_SQRT3))
#: handle length from O to the tip at d = 0 (section 4.2, Fig. 14)
DEFAULT_HANDLE_LENGTH_M = 0.35
#: sign variants (det +1) of one orientation: columns v1, v2, v3 multiplied by these
SIGN_VARIANTS = ((1.0, 1.0, 1.0), (1.0, -1.0, -1.0), (-1.0, 1.0, -1.0), (-1.0, -1.0, 1.0))
#: |(D1, D2)| below which eq (26) cannot fix phi3 and eq (16) is used instead
_DEGENERATE = 1e-9
_TWO_PI_3 = 2.0 * math.pi / 3.0

SELECTION_RULE = "v1x > 0, v2x > 0, v3x > 0, v1z < 0"

#: a rotation as 3 rows of 3 floats (row-major); its columns are v1, v2, v3 (eq (5))
Rotation = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
#: the platform axes v1, v2, v3 flattened: (v1x, v1y, v1z, v2x, ..., v3z)
Frame = tuple[float, float, float, float, float, float, float, float, float]
#: a 3-vector in plain floats
Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class FixedAngles:
    """X-Y-Z fixed angles of the platform (eq (4)), rad: ``phi3`` about X, then ``phi2`` about
    Y, then ``phi1`` about Z (equivalently Z-Y-X Euler angles phi1, phi2, phi3)."""

    phi1: float
    phi2: float
    phi3: float


@dataclass(frozen=True, slots=True)
class HandleLoad:
    """The static map of section 2.3 for a force ``force_n`` applied at the point ``point_m``.

    ``moment_nm`` is w = r x F (the "desired output torque", eq (39)); ``handle_force_n`` the
    component of F along the handle axis, taken by the prismatic joint; ``torques`` the four
    joint efforts (three actuator torques tau = J^-T w in N*m, the prismatic force in N), already
    multiplied by ``force_scale`` (the condition-number fade-out, 1 away from singularities).
    """

    point_m: tuple[float, float, float]
    force_n: tuple[float, float, float]
    moment_nm: tuple[float, float, float]
    handle_force_n: float
    torques: tuple[float, float, float, float]
    force_scale: float
    condition: float


# ---- eqs (2)-(5) ------------------------------------------------------------------------


def actuator_axis(i: int) -> tuple[float, float, float]:
    """u_i (eq (2), rebuilt): the revolute axis of actuator i (0-based), in the y-z plane."""
    c, s = ETA_COS_SIN[i]
    return (0.0, -s, c)


def link_axis(i: int, theta: float) -> tuple[float, float, float]:
    """w_i (eq (3)): axis of the joint between active and passive link of leg i (0-based)."""
    c, s = ETA_COS_SIN[i]
    ct = math.cos(theta)
    return (-math.sin(theta), c * ct, s * ct)


def rotation_from_fixed_angles(phi1: float, phi2: float, phi3: float) -> Rotation:
    """Q of eq (4)."""
    c1, s1 = math.cos(phi1), math.sin(phi1)
    c2, s2 = math.cos(phi2), math.sin(phi2)
    c3, s3 = math.cos(phi3), math.sin(phi3)
    return (
        (c1 * c2, c1 * s2 * s3 - s1 * c3, c1 * s2 * c3 + s1 * s3),
        (s1 * c2, s1 * s2 * s3 + c1 * c3, s1 * s2 * c3 - c1 * s3),
        (-s2, c2 * s3, c2 * c3),
    )


def fixed_angles_from_rotation(rotation: Sequence[Sequence[float]]) -> FixedAngles:
    """The fixed angles of eq (4) of a rotation, with phi2 in [-pi/2, pi/2]."""
    q = rotation
    return FixedAngles(
        phi1=math.atan2(q[1][0], q[0][0]),
        phi2=math.atan2(-q[2][0], math.hypot(q[0][0], q[1][0])),
        phi3=math.atan2(q[2][1], q[2][2]),
    )


def euler_rate_matrix(angles: FixedAngles) -> np.ndarray:
    """R of eq (34): omega = R phi_dot (eq (33))."""
    s1, c1 = math.sin(angles.phi1), math.cos(angles.phi1)
    s2, c2 = math.sin(angles.phi2), math.cos(angles.phi2)
    return np.array([[0.0, -s1, c1 * c2], [0.0, c1, s1 * c2], [1.0, 0.0, -s2]])


def frame_to_rotation(v: Frame) -> Rotation:
    """Platform axes (columns) -> row-major rotation."""
    return ((v[0], v[3], v[6]), (v[1], v[4], v[7]), (v[2], v[5], v[8]))


def rotation_to_frame(rotation: Sequence[Sequence[float]]) -> Frame:
    q = rotation
    return (
        float(q[0][0]), float(q[1][0]), float(q[2][0]),
        float(q[0][1]), float(q[1][1]), float(q[2][1]),
        float(q[0][2]), float(q[1][2]), float(q[2][2]),
    )  # fmt: skip


# ---- forward kinematics, eqs (11)-(28) ------------------------------------------------


def _assembly_frames(t1: float, t2: float, t3: float) -> list[Frame]:
    """One representative frame (v1, v2, v3) per real root of eq (22), phi1 = theta1 (eq (14)).

    Eq (22) is solved in double-angle form, C1/2 cos 2phi2 + C2/2 sin 2phi2 = -(C3 + C1/2),
    which never divides by cos phi2; each root fixes phi2 modulo pi (the other value is a sign
    variant), phi3 follows from eq (26), or from eq (16) where (D1, D2) vanish.
    """
    s1, c1 = math.sin(t1), math.cos(t1)
    s2, c2 = math.sin(t2), math.cos(t2)
    s3, c3 = math.sin(t3), math.cos(t3)
    # eqs (23)-(25)
    k1 = (
        0.5 * c2 * c1 * s3 * s1
        + s2 * s3 * c1 * c1
        + c2 * c3
        - 0.25 * c2 * c3 * c1 * c1
        + 0.5 * s2 * s1 * c3 * c1
    )
    k2 = HALF_SQRT3 * c1 * (s3 * c2 - c3 * s2)
    k3 = -s2 * s3 - 0.25 * c2 * c3
    a = 0.5 * k1
    b = 0.5 * k2
    rhs = -(k3 + a)
    amplitude = math.hypot(a, b)
    if amplitude == 0.0 or abs(rhs) > amplitude:
        return []
    psi = math.atan2(b, a)
    delta = math.acos(rhs / amplitude)
    d1 = s1 * s2 - 0.5 * c1 * c2  # eq (27) (= A1 of eq (17))
    e = c1 * s2 + 0.5 * s1 * c2
    frames = []
    for phi2 in (0.5 * (psi + delta), 0.5 * (psi - delta)):
        sp, cp = math.sin(phi2), math.cos(phi2)
        d2 = e * sp - HALF_SQRT3 * c2 * cp  # eq (28) (= -B1 of eq (18))
        n = math.hypot(d1, d2)
        if n > _DEGENERATE:
            cq, sq = d2 / n, d1 / n  # eq (26)
        else:  # eq (16) with A2, B2 of eqs (19)-(20), eq (19) sign corrected
            a2 = -(s3 * c1 + 0.5 * c3 * s1) * sp - HALF_SQRT3 * c3 * cp
            b2 = -s3 * s1 + 0.5 * c3 * c1
            n = math.hypot(a2, b2)
            if n <= _DEGENERATE:
                continue
            cq, sq = b2 / n, -a2 / n
        frames.append(
            (
                c1 * cp, s1 * cp, -sp,
                c1 * sp * sq - s1 * cq, s1 * sp * sq + c1 * cq, cp * sq,
                c1 * sp * cq + s1 * sq, s1 * sp * cq - c1 * sq, cp * cq,
            )
        )  # fmt: skip
    return frames


def _apply_rule(v: Frame) -> Frame | None:
    """The sign variant of ``v`` that meets the selection rule, or None (section 2.1.2).

    An even number of axes can be reversed, so the x signs can all be made positive exactly when
    v1x v2x v3x > 0; the variant is then unique and must also have v1z < 0.
    """
    x1, x2, x3 = v[0], v[3], v[6]
    if not x1 * x2 * x3 > 0.0 or not x1 * v[2] < 0.0:
        return None
    if x1 > 0.0 and x2 > 0.0:
        return v
    s1 = 1.0 if x1 > 0.0 else -1.0
    s2 = 1.0 if x2 > 0.0 else -1.0
    s3 = s1 * s2
    return (
        s1 * v[0], s1 * v[1], s1 * v[2],
        s2 * v[3], s2 * v[4], s2 * v[5],
        s3 * v[6], s3 * v[7], s3 * v[8],
    )  # fmt: skip


def selected_frame(t1: float, t2: float, t3: float) -> Frame:
    """The platform axes chosen by the paper's rule (plain floats; the hot path's FK).

    Raises NoValidSolutionError when no candidate, or more than one assembly mode, meets it.
    """
    frames = _assembly_frames(t1, t2, t3)
    chosen = None
    for v in frames:
        s = _apply_rule(v)
        if s is not None:
            if chosen is not None:
                raise NoValidSolutionError(
                    f"spbs: two assembly modes meet {SELECTION_RULE} at theta = "
                    f"{_deg3(t1, t2, t3)} deg; the configuration is outside the workspace"
                )
            chosen = s
    if chosen is None:
        raise NoValidSolutionError(
            f"spbs: no forward-kinematics solution at theta = {_deg3(t1, t2, t3)} deg meets "
            f"{SELECTION_RULE} ({4 * len(frames)} candidates); the configuration is outside "
            "the workspace"
        )
    return chosen


def _deg3(t1: float, t2: float, t3: float) -> str:
    return f"({math.degrees(t1):.3f}, {math.degrees(t2):.3f}, {math.degrees(t3):.3f})"


def orientation_candidates(t1: float, t2: float, t3: float) -> list[Rotation]:
    """Every platform orientation Q meeting eqs (11)-(13) for these actuator angles (up to 8)."""
    out = []
    for v in _assembly_frames(t1, t2, t3):
        for a, b, c in SIGN_VARIANTS:
            out.append(
                frame_to_rotation(
                    (
                        a * v[0], a * v[1], a * v[2],
                        b * v[3], b * v[4], b * v[5],
                        c * v[6], c * v[7], c * v[8],
                    )
                )
            )  # fmt: skip
    return out


def meets_selection_rule(rotation: Sequence[Sequence[float]]) -> bool:
    """v1x > 0, v2x > 0, v3x > 0 and v1z < 0 (section 2.1.2)."""
    q = rotation
    return q[0][0] > 0.0 and q[0][1] > 0.0 and q[0][2] > 0.0 and q[2][0] < 0.0


# ---- inverse kinematics, eqs (8)-(10) ----------------------------------------------------


def joint_angles_from_orientation(
    rotation: Sequence[Sequence[float]],
) -> tuple[float, float, float]:
    """theta1..theta3 of a platform orientation Q, eqs (8)-(10) (eq (10) sign corrected).

    Each tangent has two roots theta and theta + pi; the one with cos(theta) of the sign of v_ix
    is taken, which is the working mode of the selection rule. Raises NoValidSolutionError
    when Q does not meet the rule (FK would not return it).
    """
    if not meets_selection_rule(rotation):
        raise NoValidSolutionError(
            f"spbs: platform orientation does not meet {SELECTION_RULE}; no joint angles of "
            "the device's working mode reach it"
        )
    q = rotation
    v1x, v1y = q[0][0], q[1][0]
    v2x, v2y, v2z = q[0][1], q[1][1], q[2][1]
    v3x, v3y, v3z = q[0][2], q[1][2], q[2][2]
    return (
        math.atan2(v1y, v1x),  # eq (8)
        math.atan2(SQRT3 * v2z - v2y, 2.0 * v2x),  # eq (9)
        math.atan2(-(SQRT3 * v3z + v3y), 2.0 * v3x),  # eq (10), sign corrected
    )


def _arc(
    a: Sequence[float], b: Sequence[float], steps: int = 8
) -> list[tuple[float, float, float]]:
    """Unit vectors from ``a`` to ``b`` along their great circle (normalised lerp), for
    drawing the legs' curved links."""
    out = []
    for k in range(steps + 1):
        s = k / steps
        p = [(1.0 - s) * x + s * y for x, y in zip(a, b, strict=True)]
        n = math.sqrt(sum(c * c for c in p)) or 1.0
        out.append((p[0] / n, p[1] / n, p[2] / n))
    return out


# ---- Jacobian and statics in plain floats, eqs (30)-(32), (39) -------------------------


def _legs(t1: float, t2: float, t3: float, v: Frame) -> tuple[list[Vec3], list[float]]:
    """Rows a_i = w_i x v_i of A (eq (31)) and diagonal B_ii = (u_i x w_i) . v_i (eq (32))."""
    out_a: list[Vec3] = []
    out_b: list[float] = []
    for i, t in enumerate((t1, t2, t3)):
        ce, se = ETA_COS_SIN[i]
        st, ct = math.sin(t), math.cos(t)
        wx, wy, wz = -st, ce * ct, se * ct
        vx, vy, vz = v[3 * i], v[3 * i + 1], v[3 * i + 2]
        out_a.append((wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx))
        # u_i x w_i = dw_i/dtheta_i = (-cos t, -cos eta sin t, -sin eta sin t)
        out_b.append(-ct * vx - st * (ce * vy + se * vz))
    return out_a, out_b


def _cross(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _sym_cond(a: Sequence[Vec3], bdiag: Sequence[float], det_j: float) -> float:
    """Exact 2-norm condition of J from the eigenvalues of M = J J^T (closed form)."""
    a1, a2, a3 = a
    b1, b2, b3 = bdiag

    def dot(x: Vec3, y: Vec3) -> float:
        return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]

    m00 = dot(a1, a1) / (b1 * b1)
    m11 = dot(a2, a2) / (b2 * b2)
    m22 = dot(a3, a3) / (b3 * b3)
    m01 = dot(a1, a2) / (b1 * b2)
    m02 = dot(a1, a3) / (b1 * b3)
    m12 = dot(a2, a3) / (b2 * b3)
    q = (m00 + m11 + m22) / 3.0
    p1 = m01 * m01 + m02 * m02 + m12 * m12
    p2 = (m00 - q) ** 2 + (m11 - q) ** 2 + (m22 - q) ** 2 + 2.0 * p1
    if p2 == 0.0:
        return 1.0
    p = math.sqrt(p2 / 6.0)
    x00, x11, x22 = (m00 - q) / p, (m11 - q) / p, (m22 - q) / p
    x01, x02, x12 = m01 / p, m02 / p, m12 / p
    r = 0.5 * (
        x00 * (x11 * x22 - x12 * x12)
        - x01 * (x01 * x22 - x12 * x02)
        + x02 * (x01 * x12 - x11 * x02)
    )
    r = -1.0 if r < -1.0 else (1.0 if r > 1.0 else r)
    phi = math.acos(r) / 3.0
    lam1 = q + 2.0 * p * math.cos(phi)
    lam3 = q + 2.0 * p * math.cos(phi + _TWO_PI_3)
    lam2 = 3.0 * q - lam1 - lam3
    if lam2 <= 0.0:
        return math.inf
    lam_min = det_j * det_j / (lam1 * lam2)  # det M = det(J)^2, accurate near singularity
    if lam_min <= 0.0:
        return math.inf
    return math.sqrt(lam1 / lam_min)


# ---- the parameter file ------------------------------------------------------------------


class Singularity(Strict, frozen=True, kw_only=True):
    """``[singularity]``: the condition numbers of J where forces start fading and where they
    are zero (``DeviceModel.force_scale``)."""

    condition_fade_start: Finite = DeviceModel.condition_fade_start
    condition_limit: Finite = DeviceModel.condition_limit

    def __post_init__(self) -> None:
        if not 1.0 <= self.condition_fade_start < self.condition_limit:
            raise ValueError(
                f"needs 1 <= condition_fade_start < condition_limit, got "
                f"{self.condition_fade_start:g} and {self.condition_limit:g}"
            )


class SPBSFile(DeviceFile, frozen=True, kw_only=True):
    """An SPBS parameter file: three revolute joints then the handle's prismatic axis d."""

    n_joints = 4

    handle_length_m: Positive = DEFAULT_HANDLE_LENGTH_M
    singularity: Singularity = Singularity()

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.joints[3].metres_per_turn is None:
            raise invalid(
                "joints[3].metres_per_turn",
                "is missing (required: joints[3] is the handle's prismatic axis d)",
            )
        for i in range(3):
            if self.joints[i].metres_per_turn is not None:
                raise invalid(
                    f"joints[{i}].metres_per_turn",
                    f"must not be given: joints[{i}] (theta{i + 1}) is revolute",
                )


# ---- the device model --------------------------------------------------------------------


class SPBS(DeviceModel):
    """The SPBS device (SPBS paper, section 2): see the module docstring for the conventions."""

    name = "spbs"
    n_joints = 4
    task_dim = 3
    #: trailing joints a user may omit (the command line fills them from ``home()``): d
    n_optional_joints = 1

    def __init__(
        self,
        encoders: Sequence[EncoderSpec],
        actuators: Sequence[ActuatorSpec],
        joint_limits: Sequence[tuple[float, float]],
        *,
        handle_length_m: float = DEFAULT_HANDLE_LENGTH_M,
        name: str = "spbs",
        condition_fade_start: float | None = None,
        condition_limit: float | None = None,
    ) -> None:
        super().__init__(encoders, actuators, joint_limits)
        if not (math.isfinite(handle_length_m) and handle_length_m > 0.0):
            raise DeviceError(f"{name}: handle_length_m must be positive, got {handle_length_m}")
        if encoders[3].metres_per_turn is None:
            raise DeviceError(
                f"{name}: joint q3 (the handle's prismatic axis d) needs metres_per_turn"
            )
        for i in range(3):
            if encoders[i].metres_per_turn is not None:
                raise DeviceError(f"{name}: joint q{i} is revolute; remove metres_per_turn")
        self.name = name
        self.handle_length_m = float(handle_length_m)
        if condition_fade_start is not None:
            self.condition_fade_start = float(condition_fade_start)
        if condition_limit is not None:
            self.condition_limit = float(condition_limit)
        if not 1.0 <= self.condition_fade_start < self.condition_limit:
            raise DeviceError(
                f"{name}: need 1 <= condition_fade_start < condition_limit, got "
                f"{self.condition_fade_start}, {self.condition_limit}"
            )
        # handle axis in the platform frame: the home orientation's world x axis (module doc)
        home = selected_frame(0.0, 0.0, 0.0)
        self.home_rotation: Rotation = frame_to_rotation(home)
        self.handle_axis_platform: tuple[float, float, float] = self.home_rotation[0]
        self._frame_key: tuple[float, float, float] | None = None
        self._frame_value: Frame = cast("Frame", ())  # read only once _frame_key is set

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> SPBS:
        """Build from a parameter table (see ``params/spbs.toml``, ``SPBSFile``); a
        DeviceError names the key."""
        f = read_device_file(params, SPBSFile)
        encoders, actuators, limits = f.joint_parts()
        return cls(
            encoders,
            actuators,
            limits,
            handle_length_m=f.handle_length_m,
            name=f.name or "spbs",
            condition_fade_start=f.singularity.condition_fade_start,
            condition_limit=f.singularity.condition_limit,
        )

    # ---- orientation -------------------------------------------------------------------

    def _check_q(self, q: Sequence[float]) -> tuple[float, float, float, float]:
        if len(q) != 4:
            raise DeviceError(
                f"{self.name}: expected 4 joints (theta1, theta2, theta3 in rad, d in m), "
                f"got {len(q)}"
            )
        return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))

    def orientation_candidates(self, q: Sequence[float]) -> list[Rotation]:
        """All FK platform orientations (up to 8) for the actuator angles of q."""
        return orientation_candidates(float(q[0]), float(q[1]), float(q[2]))

    def platform_orientation(self, q: Sequence[float]) -> Rotation:
        """The platform orientation Q selected by the paper's rule."""
        return frame_to_rotation(selected_frame(float(q[0]), float(q[1]), float(q[2])))

    def fixed_angles(self, q: Sequence[float]) -> FixedAngles:
        return fixed_angles_from_rotation(self.platform_orientation(q))

    def handle_axis(self, q: Sequence[float]) -> tuple[float, float, float]:
        """Unit handle axis h = Q h_p in the world frame."""
        v = selected_frame(q[0], q[1], q[2])
        return self._axis(v)

    def _axis(self, v: Frame) -> tuple[float, float, float]:
        p1, p2, p3 = self.handle_axis_platform
        return (
            p1 * v[0] + p2 * v[3] + p3 * v[6],
            p1 * v[1] + p2 * v[4] + p3 * v[7],
            p1 * v[2] + p2 * v[5] + p3 * v[8],
        )

    # ---- forward kinematics ------------------------------------------------------------

    def forward(self, q: Sequence[float]) -> ForwardSolution:
        t1, t2, t3, d = self._check_q(q)
        rotation = self.platform_orientation((t1, t2, t3))
        return ForwardSolution(
            tip=self.tip((t1, t2, t3, d)),
            rotation=rotation,
            candidates=tuple(orientation_candidates(t1, t2, t3)),
        )

    def _frame(self, t1: float, t2: float, t3: float) -> Frame:
        """``selected_frame`` with a one-entry memo: the loop asks for the tip and then the
        torques at the same angles, and the frame is most of the cost of both."""
        key = (t1, t2, t3)
        if key == self._frame_key:
            return self._frame_value
        v = selected_frame(t1, t2, t3)
        self._frame_key, self._frame_value = key, v
        return v

    def tip(self, q: Sequence[float]) -> tuple[float, float, float]:
        """Tip position (L + d) h, plain floats (hot path)."""
        t1, t2, t3, d = q
        v = self._frame(t1, t2, t3)
        p1, p2, p3 = self.handle_axis_platform
        k = self.handle_length_m + d
        return (
            k * (p1 * v[0] + p2 * v[3] + p3 * v[6]),
            k * (p1 * v[1] + p2 * v[4] + p3 * v[7]),
            k * (p1 * v[2] + p2 * v[5] + p3 * v[8]),
        )

    def link_points(
        self, q: Sequence[float], radius_m: float = 0.08
    ) -> list[list[tuple[float, ...]]]:
        """The mechanism for drawing (m): per leg the arcs u_i -> w_i -> v_i (actuator, link
        and platform axes, eqs (2), (3) and the selected frame) on a sphere of ``radius_m``
        round the centre O, then the handle from O to the tip. Not on the hot path."""
        t = (q[0], q[1], q[2])
        v = selected_frame(*t)
        out: list[list[tuple[float, ...]]] = []
        for i in range(3):
            u = actuator_axis(i)
            w = link_axis(i, t[i])
            vi = (v[3 * i], v[3 * i + 1], v[3 * i + 2])
            out.append([tuple(radius_m * c for c in p) for p in (*_arc(u, w), *_arc(w, vi)[1:])])
        out.append([(0.0, 0.0, 0.0), self.tip(q)])
        return out

    # ---- inverse kinematics ------------------------------------------------------------

    def inverse_orientation(
        self, rotation: Sequence[Sequence[float]]
    ) -> tuple[float, float, float]:
        """theta1..theta3 of a platform orientation, eqs (8)-(10)."""
        return joint_angles_from_orientation(rotation)

    def orientation_for_handle(
        self, direction: Sequence[float], roll: float = 0.0
    ) -> tuple[tuple[float, ...], ...]:
        """The platform orientation whose handle points along ``direction``: the shortest
        rotation of the home platform taking +x onto it, then ``roll`` (rad) about it."""
        hx, hy, hz = (float(c) for c in direction)
        n = math.sqrt(hx * hx + hy * hy + hz * hz)
        if not n > 0.0 or not math.isfinite(n):
            raise NoValidSolutionError(f"{self.name}: handle direction must be a non-zero vector")
        h = np.array([hx, hy, hz]) / n
        if h[0] <= -1.0 + 1e-12:
            raise NoValidSolutionError(f"{self.name}: the handle cannot point along -x")
        # Rodrigues rotation taking x onto h, in the form without the axis' normalisation
        k = np.array([0.0, -h[2], h[1]])  # x cross h
        kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        swing = np.eye(3) + kx + kx @ kx / (1.0 + h[0])
        hx_ = np.array([[0.0, -h[2], h[1]], [h[2], 0.0, -h[0]], [-h[1], h[0], 0.0]])
        twist = np.eye(3) + math.sin(roll) * hx_ + (1.0 - math.cos(roll)) * hx_ @ hx_
        q = twist @ swing @ np.array(self.home_rotation)
        return tuple(tuple(float(x) for x in row) for row in q)

    def inverse(self, tip: Sequence[float], roll: float = 0.0) -> tuple[float, float, float, float]:
        """Joints that put the tip at ``tip`` (m) with the given roll about the handle (rad).

        Raises NoValidSolutionError outside the joint limits or the selection rule's region.
        """
        x, y, z = (float(c) for c in tip)
        length = math.sqrt(x * x + y * y + z * z)
        if not length > 0.0:
            raise NoValidSolutionError(f"{self.name}: the tip cannot be at the centre O")
        rotation = self.orientation_for_handle((x, y, z), roll)
        thetas = joint_angles_from_orientation(rotation)
        q = (*thetas, length - self.handle_length_m)
        if not self.within_joint_limits(q):
            raise NoValidSolutionError(
                f"{self.name}: tip {tuple(round(c, 6) for c in (x, y, z))} m (roll {roll:.4g} rad) "
                f"needs joints {tuple(round(c, 6) for c in q)}, outside the joint limits"
            )
        back = selected_frame(*thetas)  # guards the rule's uniqueness
        if max(abs(a - b) for a, b in zip(back, rotation_to_frame(rotation), strict=True)) > 1e-9:
            raise NoValidSolutionError(
                f"{self.name}: forward kinematics selects another orientation at these joints"
            )
        return q

    # ---- Jacobians ---------------------------------------------------------------------

    def jacobian_matrices(self, q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """A (eq (31)) and B (eq (32)) at q, numpy."""
        t1, t2, t3 = float(q[0]), float(q[1]), float(q[2])
        a, b = _legs(t1, t2, t3, selected_frame(t1, t2, t3))
        return np.array(a), np.diag(b)

    def jacobian(self, q: Sequence[float]) -> np.ndarray:
        """J = B^-1 A (eq (30)): theta_dot = J omega, the paper's (Table 1's) Jacobian."""
        a, b = self.jacobian_matrices(q)
        return np.linalg.solve(b, a)

    def jacobian_floats(self, q: Sequence[float]) -> tuple[tuple[float, float, float], ...]:
        """J = B^-1 A in plain floats (rows a_i / B_ii; a_i are unit vectors)."""
        t1, t2, t3 = q[0], q[1], q[2]
        a, b = _legs(t1, t2, t3, selected_frame(t1, t2, t3))
        return tuple((r[0] / bi, r[1] / bi, r[2] / bi) for r, bi in zip(a, b, strict=True))

    def joint_rates(self, q: Sequence[float], phi_dot: Sequence[float]) -> np.ndarray:
        """theta_dot = J R phi_dot (eq (35)) for fixed-angle rates phi_dot (rad/s)."""
        r = euler_rate_matrix(self.fixed_angles(q))
        rates: np.ndarray = self.jacobian(q) @ r @ np.asarray(phi_dot, dtype=float)
        return rates

    def tip_jacobian(self, q: Sequence[float]) -> np.ndarray:
        """d tip / d q (3x4): omega x p per actuator rate, omega = J^-1 theta_dot = A^-1 B
        theta_dot (A^-1's columns are A's cofactor triple products / det A), and h for d."""
        t1, t2, t3, d = self._check_q(q)
        v = selected_frame(t1, t2, t3)
        (a1, a2, a3), b = _legs(t1, t2, t3, v)
        h = self._axis(v)
        k = self.handle_length_m + d
        p = (k * h[0], k * h[1], k * h[2])
        det_a = a1[0] * (a2[1] * a3[2] - a2[2] * a3[1]) + a1[1] * (a2[2] * a3[0] - a2[0] * a3[2])
        det_a += a1[2] * (a2[0] * a3[1] - a2[1] * a3[0])
        if det_a == 0.0:
            raise SingularityError(f"{self.name}: A is singular (eq (31)); no tip Jacobian")
        cols = []
        for bi, c in zip(b, (_cross(a2, a3), _cross(a3, a1), _cross(a1, a2)), strict=True):
            f = bi / det_a
            cols.append(_cross((f * c[0], f * c[1], f * c[2]), p))
        return np.array([[c[i] for c in cols] + [h[i]] for i in range(3)])

    def handle_roll(self, q: Sequence[float]) -> float:
        """The roll about the handle (rad) that ``inverse`` needs to return q: the platform's
        twist about h after the shortest rotation of the home platform onto h."""
        h = self.handle_axis(q)
        rotation = np.array(self.platform_orientation(q))
        swing = np.array(self.orientation_for_handle(h)) @ np.array(self.home_rotation).T
        twist = rotation @ np.array(self.home_rotation).T @ swing.T
        e = swing[:, 1]  # swing maps y (perpendicular to x) to a vector perpendicular to h
        te = twist @ e
        return math.atan2(float(np.dot(h, np.cross(e, te))), float(np.dot(e, te)))

    # ---- statics, eq (39) --------------------------------------------------------------

    def _static(
        self, q: Sequence[float], point: Sequence[float] | None, force: Sequence[float]
    ) -> tuple[Vec3, float, tuple[float, float, float, float], float, float]:
        """(moment, handle force, torques, scale, condition) in plain floats."""
        t1, t2, t3 = q[0], q[1], q[2]
        fx, fy, fz = force
        v = self._frame(t1, t2, t3)
        p1, p2, p3 = self.handle_axis_platform
        hx = p1 * v[0] + p2 * v[3] + p3 * v[6]
        hy = p1 * v[1] + p2 * v[4] + p3 * v[7]
        hz = p1 * v[2] + p2 * v[5] + p3 * v[8]
        if point is None:
            k = self.handle_length_m + q[3]
            rx, ry, rz = k * hx, k * hy, k * hz
        else:
            rx, ry, rz = point
        # w = r x F (eq (39))
        mx = ry * fz - rz * fy
        my = rz * fx - rx * fz
        mz = rx * fy - ry * fx
        a, b = _legs(t1, t2, t3, v)
        a1, a2, a3 = a
        c23 = _cross(a2, a3)
        c31 = _cross(a3, a1)
        c12 = _cross(a1, a2)
        det_a = a1[0] * c23[0] + a1[1] * c23[1] + a1[2] * c23[2]
        cond = self._condition(a, b, (c23, c31, c12), det_a)
        scale = self.force_scale(cond)
        handle = hx * fx + hy * fy + hz * fz
        if scale == 0.0:
            return (mx, my, mz), handle, (0.0, 0.0, 0.0, 0.0), 0.0, cond
        # tau = J^-T w = B A^-T w: A^T y = w by Cramer's rule (triple products), tau_i = B_ii y_i
        f = scale / det_a
        tau = (
            b[0] * (mx * c23[0] + my * c23[1] + mz * c23[2]) * f,
            b[1] * (mx * c31[0] + my * c31[1] + mz * c31[2]) * f,
            b[2] * (mx * c12[0] + my * c12[1] + mz * c12[2]) * f,
            handle * scale,
        )
        return (mx, my, mz), handle, tau, scale, cond

    def _condition(
        self, a: Sequence[Vec3], b: Sequence[float], cof: Sequence[Vec3], det_a: float
    ) -> float:
        b1, b2, b3 = b
        if det_a == 0.0 or b1 * b2 * b3 == 0.0:
            return math.inf
        # cheap upper bound first (rows of A are unit vectors: ||J||_F^2 = sum 1/B_ii^2)
        c1, c2, c3 = cof
        fro_j = 1.0 / (b1 * b1) + 1.0 / (b2 * b2) + 1.0 / (b3 * b3)
        fro_inv = (
            b1 * b1 * (c1[0] * c1[0] + c1[1] * c1[1] + c1[2] * c1[2])
            + b2 * b2 * (c2[0] * c2[0] + c2[1] * c2[1] + c2[2] * c2[2])
            + b3 * b3 * (c3[0] * c3[0] + c3[1] * c3[1] + c3[2] * c3[2])
        ) / (det_a * det_a)
        bound_sq = fro_j * fro_inv
        if bound_sq <= self.condition_fade_start * self.condition_fade_start:
            bound: float = bound_sq**0.5
            return bound  # kappa_2 <= this bound <= fade start: no fade either way
        return _sym_cond(a, b, det_a / (b1 * b2 * b3))

    def condition_floats(self, q: Sequence[float]) -> float:
        """Exact 2-norm condition number of J in plain floats (inf at a singularity)."""
        t1, t2, t3 = q[0], q[1], q[2]
        a, b = _legs(t1, t2, t3, selected_frame(t1, t2, t3))
        b1, b2, b3 = b
        a1, a2, a3 = a
        det_a = a1[0] * (a2[1] * a3[2] - a2[2] * a3[1]) + a1[1] * (a2[2] * a3[0] - a2[0] * a3[2])
        det_a += a1[2] * (a2[0] * a3[1] - a2[1] * a3[0])
        if det_a == 0.0 or b1 * b2 * b3 == 0.0:
            return math.inf
        return _sym_cond(a, b, det_a / (b1 * b2 * b3))

    def joint_torques(self, q: Sequence[float], force: Sequence[float]) -> tuple[float, ...]:
        """Joint efforts for a force (N) at the tip: tau = J^-T (p x F) for the actuators and
        F . h for the handle, faded out near singularities (plain floats, hot path)."""
        return self._static(q, None, force)[2]

    def torques_for_force_at(
        self, q: Sequence[float], point: Sequence[float], force: Sequence[float]
    ) -> HandleLoad:
        """Section 2.3 for a force F (N) applied at the point r (m) of the handle (Table 1)."""
        t1, t2, t3, d = self._check_q(q)
        r = tuple(float(c) for c in point)
        f = tuple(float(c) for c in force)
        if len(r) != 3 or len(f) != 3:
            raise DeviceError(f"{self.name}: point and force need 3 components each")
        moment, handle, tau, scale, _ = self._static((t1, t2, t3, d), r, f)
        return HandleLoad(
            point_m=r,
            force_n=f,
            moment_nm=moment,
            handle_force_n=handle,
            torques=tau,
            force_scale=scale,
            condition=self.condition_floats((t1, t2, t3)),
        )

    # ---- workspace ---------------------------------------------------------------------

    def home(self) -> tuple[float, ...]:
        """All motor angles zero, handle at d = 0: the paper's home (tool along +x)."""
        return (0.0, 0.0, 0.0, 0.0)

    def in_workspace(self, q: Sequence[float]) -> bool:
        """Inside the joint limits, FK selects one orientation and J is not faded."""
        if not self.within_joint_limits(q):
            return False
        try:
            return self.condition_floats(q) <= self.condition_fade_start
        except NoValidSolutionError:
            return False

    def sample_joints(self, rng: np.random.Generator, n: int, margin: float = 0.1) -> np.ndarray:
        """n random configurations inside the shrunk joint limits *and* the workspace: the
        workspace of a parallel mechanism is not a box (it is bounded by the singularities
        where the selection rule changes), so boxes are drawn from and rejected."""
        out: list[np.ndarray] = []
        draws = 0
        while len(out) < n:
            batch = DeviceModel.sample_joints(self, rng, max(2 * n, 8), margin)
            draws += len(batch)
            out.extend(row for row in batch if self.in_workspace(row))
            if draws > 1000 * max(n, 1) and not out:
                raise DeviceError(f"{self.name}: no workspace configuration inside the limits")
        return np.array(out[:n])
