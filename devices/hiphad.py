"""HIPHAD v1.0: the R-CUBE translational parallel stage of the HIPHAD paper (sections 2-3).

Three limbs, one per base axis u_i. Limb i's actuator turns a parallelogram (crank, link 1,
and its passive twin, link 3) by theta_i1 about an axis perpendicular to u_i; the coupler
(link 2) translates, and a planar 2R chain (links 4 and 5, joint axes parallel to u_i) joins it
to the platform. The platform therefore moves along u_i by exactly the crank's travel along u_i:

- eq. (1)-(2):   W_ri = S + l1 sin(theta_i1)                   (forward kinematics, decoupled)
- eq. (2)-(4):   theta_i1 = atan2((W_ri - S)/l1, +sqrt(1 - ...))  (sigma = +1, unique because
                 the first link is limited to +/-68 deg; beyond it JointLimitError, beyond the
                 crank's reach NoValidSolutionError)
- eq. (5)-(7):   passive angles: theta_i2 = -theta_i1 (the coupler keeps its orientation),
                 theta_i3, theta_i4 from the 2R chain's inverse kinematics in the limb's plane,
                 theta_i5 = theta_i3 + theta_i4 (the platform does not rotate, eq. (9)-(10))
- eq. (12)-(15): quasi-static Newton-Euler: the moment balance of links 4 and 5 about their
                 joint axes gives the in-plane force F5 at the platform joint (12); the platform's
                 force balance hands each F5's components to the limbs whose axes they lie on,
                 with the external force and the platform weight (13); the loads are summed down
                 the chain (14) and their moment about the actuator axis is the motor torque (15).

Frames (eq. (11), checked by multiplying the paper's rotations out): limb i's base frame has
x = u_{i+2} (the crank's direction at theta = 0), y = u_i (the motion axis), z = u_{i+1} (the
actuator axis), indices cyclic. The plane of limb i's 2R chain is spanned by x_i along u_{i+1}
and y_i along u_{i+2} (eq. (7)); eq. (5)-(6) measure theta_i3 from x_i towards y_i and
theta_i4 relative to link 4 (eq. (6) as printed lost the "+" in l4 + l5 cos(theta_i4); fixed).

Gravity is along -u_3 (section 4), so limb 3's 2R chain is horizontal and carries no in-plane
load, and the platform's weight goes through limb 3 alone (the extra m_platform term of (15)).
The model handles any gravity vector: the weight then splits along the three axes.

Eq. (5)-(6) pick sin(theta_i4) <= 0 and sin(theta_i3) <= 0. That is the mechanism's assembly
mode only while (x_i, y_i) stays in the third quadrant of the limb plane and l4 >= l5; the
constructor checks this over the whole joint range, so a geometry file that violates it is
refused instead of giving wrong passive angles.

The homing procedure of section 4 (drive to both mechanical limits, compute the middle, go
there with a PID) is ``devices.homing``; ``Hiphad.homing()`` builds one.

Units SI: m, rad, kg, N, N*m, s.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np

from devices.base import (
    ActuatorSpec,
    DeviceError,
    DeviceModel,
    EncoderSpec,
    ForwardSolution,
    JointLimitError,
    NoValidSolutionError,
)
from devices.homing import Homing, HomingConfig, HomingResult, HomingTable
from devices.params_common import DeviceFile, check_fields, read_device_file
from protocol.schema import Finite, NonNegative, Positive, Strict

#: standard gravity, m/s^2; the default gravity vector is (0, 0, -STANDARD_GRAVITY) (-u_3)
STANDARD_GRAVITY = 9.80665

Vec3 = tuple[float, float, float]
#: gravity along -u_3 (section 4)
DEFAULT_GRAVITY_M_S2: Vec3 = (0.0, 0.0, -STANDARD_GRAVITY)


# ---- parameters -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class HiphadGeometry:
    """Dimensions of Fig. 1-4, metres.

    ``s_m`` is S, where each actuator axis crosses its base axis; ``l1_m`` the crank
    (parallelogram) length; ``l2_m`` the coupler's offset from the crank tip to the 2R chain's
    first joint P_i3 along the crank's rest direction (the l2 of C_y^i in eq. (7));
    ``l4_m``, ``l5_m`` the 2R chain's links; ``cx_m`` the constant shift C_x of P_i3 along the
    actuator axis and ``cp_m`` the platform dimension C_p of eq. (7).
    """

    s_m: float
    l1_m: float
    l2_m: float
    l4_m: float
    l5_m: float
    cx_m: float
    cp_m: float

    def __post_init__(self) -> None:
        check_fields(self, GeometryTable, "hiphad geometry")
        if self.l4_m < self.l5_m:
            raise DeviceError(
                f"hiphad geometry: eq. (6) needs l4 >= l5 (got l4 = {self.l4_m}, l5 = {self.l5_m})"
            )


@dataclass(frozen=True, slots=True)
class HiphadMasses:
    """Link masses (kg) and mass-centre distances (m) of Fig. 2-3, and gravity (m/s^2).

    Links 1 and 3 (the two parallelogram legs) turn by theta_i1 about their own pivots, with
    their mass centres at ``link1_com_m`` / ``link3_com_m`` from the pivot along the leg; the
    coupler (link 2) translates, its mass centre half-way along l2; links 4 and 5 have their
    mass centres at ``link4_com_m`` / ``link5_com_m`` from their inner joint along the link.
    ``platform_kg`` is the moving platform with everything it carries (serial wrist, handle).
    """

    link1_kg: float
    link1_com_m: float
    link2_kg: float
    link3_kg: float
    link3_com_m: float
    link4_kg: float
    link4_com_m: float
    link5_kg: float
    link5_com_m: float
    platform_kg: float
    gravity_m_s2: Vec3 = DEFAULT_GRAVITY_M_S2

    def __post_init__(self) -> None:
        check_fields(self, MassesTable, "hiphad masses")


# ---- the parameter file ----------------------------------------------------------------------


class GeometryTable(Strict, frozen=True, kw_only=True):
    """``[geometry]``: ``HiphadGeometry``'s fields and their bounds (m)."""

    s_m: Finite
    l1_m: Positive
    l2_m: Finite
    l4_m: Positive
    l5_m: Positive
    cx_m: Finite
    cp_m: Finite


class MassesTable(Strict, frozen=True, kw_only=True):
    """``[masses]``: ``HiphadMasses``'s fields and their bounds (kg, m, m/s^2)."""

    link1_kg: NonNegative
    link1_com_m: Finite
    link2_kg: NonNegative
    link3_kg: NonNegative
    link3_com_m: Finite
    link4_kg: NonNegative
    link4_com_m: Finite
    link5_kg: NonNegative
    link5_com_m: Finite
    platform_kg: NonNegative
    gravity_m_s2: tuple[Finite, Finite, Finite] = DEFAULT_GRAVITY_M_S2


class HiphadFile(DeviceFile, frozen=True, kw_only=True):
    """A HIPHAD parameter file: three direct-drive revolute joints."""

    n_joints = 3

    geometry: GeometryTable
    masses: MassesTable
    homing: HomingTable = HomingTable()


@dataclass(frozen=True, slots=True)
class LimbAngles:
    """Active and passive joint angles of one limb, rad (eq. (4)-(6), Fig. 2-3)."""

    theta1: float
    theta2: float
    theta3: float
    theta4: float
    theta5: float


@dataclass(frozen=True, slots=True)
class LimbPoints:
    """Joint points of one limb in the base frame, m: actuator axis point A (= P_i1), crank tip
    P_i2, the 2R chain's joints P_i3 and P_i4, and the platform joint P_i5."""

    axis: Vec3
    crank_tip: Vec3
    p3: Vec3
    p4: Vec3
    p5: Vec3


def _limb_vector(k: int, along_u: float, along_n: float, along_r: float) -> Vec3:
    """World vector from components along limb k's (u, n, r) = (u_k, u_{k+1}, u_{k+2})."""
    v = [0.0, 0.0, 0.0]
    v[k] = along_u
    v[(k + 1) % 3] = along_n
    v[(k + 2) % 3] = along_r
    return (v[0], v[1], v[2])


def _add(*vs: Vec3) -> Vec3:
    return (sum(v[0] for v in vs), sum(v[1] for v in vs), sum(v[2] for v in vs))


def _scale(a: float, v: Vec3) -> Vec3:
    return (a * v[0], a * v[1], a * v[2])


# ---- the device model -------------------------------------------------------------------------


class Hiphad(DeviceModel):
    """HIPHAD v1.0's translational stage: 3 direct-drive actuated joints, platform position in
    metres (HIPHAD paper)."""

    name = "hiphad"
    n_joints = 3
    task_dim = 3
    #: the motors carry the mechanism's weight (gravity along -u_3, section 4): the host adds
    #: ``gravity_torques`` (eq. (12)-(15)) to the rendered torques unless told not to
    carries_weight = True

    def __init__(
        self,
        encoders: Sequence[EncoderSpec],
        actuators: Sequence[ActuatorSpec],
        joint_limits: Sequence[tuple[float, float]],
        geometry: HiphadGeometry,
        masses: HiphadMasses,
        homing: HomingConfig | None = None,
    ) -> None:
        super().__init__(encoders, actuators, joint_limits)
        for i, (lo, hi) in enumerate(self.joint_limits):
            if not (-math.pi / 2 < lo < hi < math.pi / 2):
                raise DeviceError(
                    f"hiphad: joint {i} limits must lie inside (-90, 90) deg for eq. (3) with "
                    f"sigma = +1 to be unique, got [{math.degrees(lo):.1f}, {math.degrees(hi):.1f}]"
                )
        self.geometry = geometry
        self.masses = masses
        self.homing_config = homing if homing is not None else HomingConfig()
        self._check_assembly_mode()

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> Hiphad:
        """Build from a parameter table (see ``params/hiphad.toml``, ``HiphadFile``); a
        DeviceError names the key (a geometry the model refuses says why)."""
        f = read_device_file(params, HiphadFile)
        encoders, actuators, limits = f.joint_parts()
        geometry = HiphadGeometry(**msgspec.structs.asdict(f.geometry))
        masses = HiphadMasses(**msgspec.structs.asdict(f.masses))
        return cls(encoders, actuators, limits, geometry, masses, f.homing.config())

    def _check_assembly_mode(self) -> None:
        """Refuse a geometry for which eq. (5)-(6)'s sign choices are not the assembly mode or
        the 2R chains cannot reach, anywhere in the joint range (see module docstring)."""
        g = self.geometry
        l4, l5 = g.l4_m, g.l5_m
        for k in range(3):
            w_next = [g.s_m + g.l1_m * math.sin(t) for t in self.joint_limits[(k + 1) % 3]]
            w_last = [g.s_m + g.l1_m * math.sin(t) for t in self.joint_limits[(k + 2) % 3]]
            lo, hi = self.joint_limits[k]
            cos_range = [math.cos(lo), math.cos(hi)] + ([1.0] if lo < 0 < hi else [])
            x_max = max(w_next) - g.cx_m - g.cp_m
            x_min = min(w_next) - g.cx_m - g.cp_m
            y_max = max(w_last) - g.cp_m - (g.l1_m * min(cos_range) + g.l2_m)
            y_min = min(w_last) - g.cp_m - (g.l1_m * max(cos_range) + g.l2_m)
            if x_max >= 0 or y_max >= 0:
                raise DeviceError(
                    f"hiphad geometry: limb {k + 1}'s platform joint leaves the third quadrant of "
                    f"its plane (x up to {x_max:.4f} m, y up to {y_max:.4f} m); eq. (5)-(6)'s "
                    "sign choices would then give the wrong assembly mode"
                )
            r_min, r_max = math.hypot(x_max, y_max), math.hypot(x_min, y_min)
            if r_min <= l4 - l5 or r_max >= l4 + l5:
                raise DeviceError(
                    f"hiphad geometry: limb {k + 1}'s 2R chain (l4 = {l4}, l5 = {l5}) cannot "
                    f"reach distances {r_min:.4f}..{r_max:.4f} m over the joint range"
                )

    # ---- kinematics, eq. (1)-(4) -------------------------------------------------------------

    def tip(self, q: Sequence[float]) -> Vec3:
        """Platform (wrist point) position, eq. (1): W_ri = S + l1 sin(theta_i1). Hot path."""
        s, l1 = self.geometry.s_m, self.geometry.l1_m
        return (s + l1 * math.sin(q[0]), s + l1 * math.sin(q[1]), s + l1 * math.sin(q[2]))

    def forward(self, q: Sequence[float]) -> ForwardSolution:
        tip = self.tip(q)
        return ForwardSolution(tip=tip, candidates=(tip,))

    def inverse(self, tip: Sequence[float]) -> tuple[float, ...]:
        """Eq. (2)-(4) with sigma = +1. Raises NoValidSolutionError beyond the crank's reach
        (|W_ri - S| > l1) and JointLimitError beyond the first link's +/-68 deg."""
        if len(tip) != 3:
            raise DeviceError(f"hiphad: a platform position has 3 coordinates, got {len(tip)}")
        s, l1 = self.geometry.s_m, self.geometry.l1_m
        q = []
        for i, w in enumerate(tip):
            sin_t = (float(w) - s) / l1  # eq. (2)
            if not abs(sin_t) <= 1.0:
                raise NoValidSolutionError(
                    f"hiphad: W_r{i + 1} = {w:.6g} m is out of reach: |W_r{i + 1} - S| must not "
                    f"exceed l1 = {l1:.6g} m (S = {s:.6g} m)"
                )
            theta = math.atan2(sin_t, math.sqrt(1.0 - sin_t * sin_t))  # eq. (3)-(4), sigma = 1
            lo, hi = self.joint_limits[i]
            if not (lo <= theta <= hi):
                raise JointLimitError(
                    f"hiphad: W_r{i + 1} = {w:.6g} m needs theta_{i + 1}1 = "
                    f"{math.degrees(theta):.2f} deg, beyond the first link's limits "
                    f"[{math.degrees(lo):.1f}, {math.degrees(hi):.1f}] deg; along u_{i + 1} the "
                    f"workspace is [{s + l1 * math.sin(lo):.6g}, {s + l1 * math.sin(hi):.6g}] m"
                )
            q.append(theta)
        return tuple(q)

    def tip_jacobian(self, q: Sequence[float]) -> np.ndarray:
        """d W / d theta = diag(l1 cos(theta_i1)): the axes are decoupled."""
        l1 = self.geometry.l1_m
        return np.diag([l1 * math.cos(t) for t in q[:3]])

    def joint_torques(self, q: Sequence[float], force: Sequence[float]) -> tuple[float, ...]:
        """Motor torques that make the platform push with ``force`` (N): tau_i = l1
        cos(theta_i1) F_i (J^T F with the diagonal J), faded out near a singularity like every
        device (``force_scale`` of cond(J) = max |cos| / min |cos|). Inside the +/-68 deg
        limits cond(J) is at most 1/cos(68 deg) = 2.7, so the fade only acts on a joint driven
        past its limit towards +/-90 deg. Plain floats, hot path."""
        l1 = self.geometry.l1_m
        c0, c1, c2 = math.cos(q[0]), math.cos(q[1]), math.cos(q[2])
        a0, a1, a2 = abs(c0), abs(c1), abs(c2)
        lo, hi = min(a0, a1, a2), max(a0, a1, a2)
        k = l1
        if hi > self.condition_fade_start * lo:
            k = l1 * self.force_scale(hi / lo if lo > 0.0 else math.inf)
        return (k * c0 * force[0], k * c1 * force[1], k * c2 * force[2])

    # ---- passive joints, eq. (5)-(7) -----------------------------------------------------------

    def limb_plane_target(
        self, k: int, q: Sequence[float], tip: Sequence[float]
    ) -> tuple[float, float]:
        """(x_k, y_k) of eq. (7): P_k5 relative to P_k3 in limb k's plane (k = 0, 1, 2)."""
        g = self.geometry
        c_y = g.l1_m * math.cos(q[k]) + g.l2_m  # C_y^k = u1^(k0) . (l1 u1^(k1) + l2 u1^(k2))
        return (tip[(k + 1) % 3] - g.cx_m - g.cp_m, tip[(k + 2) % 3] - c_y - g.cp_m)

    def _chain_angles(self, x: float, y: float, limb: int) -> tuple[float, float]:
        """Eq. (5) and (6): theta_3, theta_4 of the 2R chain reaching (x, y)."""
        l4, l5 = self.geometry.l4_m, self.geometry.l5_m
        r2 = x * x + y * y
        cos4 = (r2 - l4 * l4 - l5 * l5) / (2.0 * l4 * l5)
        if not abs(cos4) <= 1.0:
            raise NoValidSolutionError(
                f"hiphad: limb {limb + 1}'s 2R chain cannot reach ({x:.6g}, {y:.6g}) m"
            )
        theta4 = math.atan2(-math.sqrt(1.0 - cos4 * cos4), cos4)  # eq. (5)
        cos3 = (x * (l4 + l5 * math.cos(theta4)) + y * l5 * math.sin(theta4)) / r2
        cos3 = min(1.0, max(-1.0, cos3))
        theta3 = math.atan2(-math.sqrt(1.0 - cos3 * cos3), cos3)  # eq. (6)
        return theta3, theta4

    def passive_joint_angles(self, q: Sequence[float]) -> tuple[LimbAngles, LimbAngles, LimbAngles]:
        """All five joint angles of each limb (eq. (4)-(7)); raises NoValidSolutionError if a
        2R chain cannot close."""
        tip = self.tip(q)
        out = []
        for k in range(3):
            theta3, theta4 = self._chain_angles(*self.limb_plane_target(k, q, tip), k)
            out.append(LimbAngles(q[k], -q[k], theta3, theta4, theta3 + theta4))
        return (out[0], out[1], out[2])

    def limb_points(self, q: Sequence[float]) -> tuple[LimbPoints, LimbPoints, LimbPoints]:
        """Joint points of every limb, built link by link from the joint angles (so that the
        loop closure P_i5 = W - C_p (u_{i+1} + u_{i+2}) is a check, not an identity)."""
        g = self.geometry
        out = []
        for k, angles in enumerate(self.passive_joint_angles(q)):
            t1, t3, t35 = angles.theta1, angles.theta3, angles.theta3 + angles.theta4
            axis = _limb_vector(k, g.s_m, g.cx_m, 0.0)
            crank_tip = _add(
                axis, _limb_vector(k, g.l1_m * math.sin(t1), 0.0, g.l1_m * math.cos(t1))
            )
            p3 = _add(crank_tip, _limb_vector(k, 0.0, 0.0, g.l2_m))
            p4 = _add(p3, _limb_vector(k, 0.0, g.l4_m * math.cos(t3), g.l4_m * math.sin(t3)))
            p5 = _add(p4, _limb_vector(k, 0.0, g.l5_m * math.cos(t35), g.l5_m * math.sin(t35)))
            out.append(LimbPoints(axis, crank_tip, p3, p4, p5))
        return (out[0], out[1], out[2])

    def link_points(self, q: Sequence[float]) -> list[list[Vec3]]:
        """The mechanism for drawing (m): each limb's joint points A, P_i2 .. P_i5
        (``limb_points``), then the platform through the three P_i5 and the wrist point W."""
        limbs = self.limb_points(q)
        out = [[p.axis, p.crank_tip, p.p3, p.p4, p.p5] for p in limbs]
        w = self.tip(q)
        out.append([limbs[0].p5, w, limbs[1].p5, w, limbs[2].p5])
        return out

    # ---- quasi-static equilibrium, eq. (12)-(15) --------------------------------------------

    def static_torques(
        self, q: Sequence[float], external_force: Sequence[float] = (0.0, 0.0, 0.0)
    ) -> tuple[float, float, float]:
        """Motor torques (N*m) that hold the device still under gravity and a force
        ``external_force`` (N) the operator applies to the platform, by the Newton-Euler
        recursion of eq. (12)-(15). With no external force these are the gravity-compensation
        torques; the operator's force adds -J^T F."""
        g, m = self.geometry, self.masses
        grav = m.gravity_m_s2
        l4, l5 = g.l4_m, g.l5_m
        tip = self.tip(q)

        # eq. (12): per limb, the in-plane force F5 (on link 5 at P_k5, from the platform) that
        # makes the moments about joint 4's and joint 3's axes (both along u_k) vanish.
        f5 = []  # (along u_{k+1}, along u_{k+2})
        for k in range(3):
            t3, t4 = self._chain_angles(*self.limb_plane_target(k, q, tip), k)
            c3, s3, c35, s35 = math.cos(t3), math.sin(t3), math.cos(t3 + t4), math.sin(t3 + t4)
            gn, gr = grav[(k + 1) % 3], grav[(k + 2) % 3]  # gravity in the limb plane
            # 2-D moment of a weight at (a_n, a_r): a_n g_r - a_r g_n
            m5_about_4 = m.link5_kg * m.link5_com_m * (c35 * gr - s35 * gn)
            m_about_3 = m.link5_kg * (
                (l4 * c3 + m.link5_com_m * c35) * gr - (l4 * s3 + m.link5_com_m * s35) * gn
            ) + m.link4_kg * m.link4_com_m * (c3 * gr - s3 * gn)
            # solve  cross(a1, F) = -m5_about_4,  cross(a2, F) = -m_about_3  for F = (fn, fr)
            a1n, a1r = l5 * c35, l5 * s35
            a2n, a2r = l4 * c3 + a1n, l4 * s3 + a1r
            det = (
                a1n * a2r - a1r * a2n
            )  # = -l4 l5 sin(theta_4), nonzero off the chain's singularity
            b1, b2 = -m5_about_4, -m_about_3
            fn = (a2n * b1 - a1n * b2) / det
            fr = (a2r * b1 - a1r * b2) / det
            f5.append((fn, fr))

        # eq. (13): the platform's force balance. Limb k's chain transmits an axial force a_k
        # along u_k; the F5 components of the other limbs that lie along u_k, the external force
        # and the platform weight must be balanced by it.
        f5_world = [_limb_vector(k, 0.0, fn, fr) for k, (fn, fr) in enumerate(f5)]
        f5_sum = _add(*f5_world)
        out = []
        chain_kg = m.link5_kg + m.link4_kg + m.link2_kg
        legs_moment = m.link1_kg * m.link1_com_m + m.link3_kg * m.link3_com_m
        for k in range(3):
            axial = f5_sum[k] - m.platform_kg * grav[k] - external_force[k]
            # eq. (13)-(14): load the coupler puts on the crank tip, limb-k components (u, r)
            load_u = -axial + chain_kg * grav[k]
            load_r = f5[k][1] + chain_kg * grav[(k + 2) % 3]
            # eq. (15): moment about the actuator axis u_{k+1} of the crank-tip load and of the
            # two parallelogram legs' weights; the motor supplies its opposite.
            c1, s1 = math.cos(q[k]), math.sin(q[k])
            moment = g.l1_m * (c1 * load_u - s1 * load_r) + legs_moment * (
                c1 * grav[k] - s1 * grav[(k + 2) % 3]
            )
            out.append(-moment)
        return (out[0], out[1], out[2])

    def gravity_torques(self, q: Sequence[float]) -> tuple[float, float, float]:
        """Motor torques that hold the device against gravity alone (eq. (12)-(15))."""
        return self.static_torques(q)

    def mass_centres(self, q: Sequence[float]) -> list[tuple[float, Vec3]]:
        """(mass, position) of every moving body, for the potential-energy self-test."""
        g, m = self.geometry, self.masses
        bodies: list[tuple[float, Vec3]] = []
        for k, (angles, pts) in enumerate(
            zip(self.passive_joint_angles(q), self.limb_points(q), strict=True)
        ):
            t1, t3, t35 = angles.theta1, angles.theta3, angles.theta3 + angles.theta4
            crank_dir = _limb_vector(k, math.sin(t1), 0.0, math.cos(t1))
            bodies.append((m.link1_kg, _add(pts.axis, _scale(m.link1_com_m, crank_dir))))
            # link 3 turns about its own pivot; where that pivot sits does not change the
            # torques, so it is placed on the same axis
            bodies.append((m.link3_kg, _add(pts.axis, _scale(m.link3_com_m, crank_dir))))
            bodies.append(
                (m.link2_kg, _add(pts.crank_tip, _limb_vector(k, 0.0, 0.0, 0.5 * g.l2_m)))
            )
            bodies.append(
                (
                    m.link4_kg,
                    _add(
                        pts.p3,
                        _limb_vector(
                            k, 0.0, m.link4_com_m * math.cos(t3), m.link4_com_m * math.sin(t3)
                        ),
                    ),
                )
            )
            bodies.append(
                (
                    m.link5_kg,
                    _add(
                        pts.p4,
                        _limb_vector(
                            k, 0.0, m.link5_com_m * math.cos(t35), m.link5_com_m * math.sin(t35)
                        ),
                    ),
                )
            )
        bodies.append((m.platform_kg, self.tip(q)))
        return bodies

    def potential_energy(self, q: Sequence[float]) -> float:
        """Gravitational potential energy (J), up to a constant: -sum m g . c."""
        grav = self.masses.gravity_m_s2
        return -sum(
            mass * (grav[0] * c[0] + grav[1] * c[1] + grav[2] * c[2])
            for mass, c in self.mass_centres(q)
        )

    # ---- homing ----------------------------------------------------------------------------

    def homing(self) -> Homing:
        """A fresh homing state machine for this device's joints (section 4)."""
        return Homing(self.homing_config, tuple(hi - lo for lo, hi in self.joint_limits))

    def rezeroed(self, result: HomingResult) -> Hiphad:
        """A copy whose encoder offsets put joint angle 0 at the middle homing found."""
        encoders = tuple(
            dataclasses.replace(enc, offset_counts=enc.to_counts(middle))
            for enc, middle in zip(self.encoders, result.middle_rad, strict=True)
        )
        return Hiphad(
            encoders,
            self.actuators,
            self.joint_limits,
            self.geometry,
            self.masses,
            self.homing_config,
        )


# ---- homing: section 4 ------------------------------------------------------------------------
