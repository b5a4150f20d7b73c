"""Twin planar pantograph: the 3-DOF (x, y, rotation) redundant haptic device of the
planar-environment paper.

Two five-bar pantographs (each the linkage of the Pantograph Mk-II paper, eqs (1)-(22), reused from
``devices.pantograph``) drive the two ends of a connecting bar; the handle is pinned at
the middle of the bar. Four actuators, three task coordinates X_c = (x_c, y_c, alpha) in
(m, m, rad): the handle point and the bar's angle. The paper's figures with the link lengths
are not in the text, so the layout (the shipped parameter file) is a documented choice: the
two pantographs face each other in parallel planes and the bar can turn a full circle.

- J_c (eq (2)): joint velocities from handle velocities, qdot = J_c Xdot (4x3), so that the
  actuator torques act on the handle as u = J_c^T tau;
- redundancy: J_c^T (3x4) has a one-dimensional null space n, the torques that only stretch
  the connecting bar. Of the torques tau_p + s n that all produce the wrench u, we pick the one
  whose force along the bar is zero: both pantographs push the bar ends with the same axial
  force, which is the least internal force along the connecting bar (section "Interface
  Control");
- the simplified Nicosia observer, eq (3), on each pantograph: joint velocity and the joint
  torques of the hand force from joint angles and motor torques, combined into the hand wrench
  on the handle (section "Actuation and Sensing").

Joint order: (theta1, theta5) of pantograph A, then (theta1, theta5) of pantograph B. Each
pantograph's angles are measured in its own base frame (the Pantograph Mk-II paper's frame),
placed in the device frame by a ``Mount``.

The observer needs the pantograph's joint-space dynamics D_p, C_p of eq (1). The paper does not
give them; ``FiveBarDynamics`` is the usual lumped model: each proximal link (with its motor
rotor) an inertia about its axis, each distal link split into point masses at its two ends, and
half of the handle linkage's mass at each pantograph tip.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import null_space

from devices.base import (
    ActuatorSpec,
    DeviceError,
    DeviceModel,
    EncoderSpec,
    ForwardSolution,
    NoValidSolutionError,
)
from devices.pantograph import (
    FiveBarLinks,
    LinksMm,
    Matrix2,
    WorkspaceMm,
    WorkspaceRectangle,
    condition_2x2,
    five_bar_points,
)
from devices.params_common import DeviceFile, read_device_file
from protocol.schema import Finite, NonNegative, Positive, Strict

#: step of the central difference that gives dJ/dt along the joint velocity (rad)
JDOT_STEP_RAD = 1e-6


# ---- small plain-float linear algebra ----------------------------------------------------------


def _inverse_2x2(m: Matrix2) -> Matrix2:
    (a, b), (c, d) = m
    det = a * d - b * c
    if det == 0.0:
        raise NoValidSolutionError("singular pantograph Jacobian")
    return ((d / det, -b / det), (-c / det, a / det))


def _mat_vec(m: Matrix2, v: Sequence[float]) -> tuple[float, float]:
    return (m[0][0] * v[0] + m[0][1] * v[1], m[1][0] * v[0] + m[1][1] * v[1])


def _mat_t_vec(m: Matrix2, v: Sequence[float]) -> tuple[float, float]:
    return (m[0][0] * v[0] + m[1][0] * v[1], m[0][1] * v[0] + m[1][1] * v[1])


def symmetric_3x3_eigenvalues(s: Sequence[Sequence[float]]) -> tuple[float, float, float]:
    """Eigenvalues (ascending) of a symmetric 3x3 matrix, closed form (Smith 1961)."""
    a11, a12, a13 = s[0]
    a22, a23, a33 = s[1][1], s[1][2], s[2][2]
    p1 = a12 * a12 + a13 * a13 + a23 * a23
    q = (a11 + a22 + a33) / 3.0
    if p1 == 0.0:
        return tuple(sorted((a11, a22, a33)))  # type: ignore[return-value]
    p2 = (a11 - q) ** 2 + (a22 - q) ** 2 + (a33 - q) ** 2 + 2.0 * p1
    p = math.sqrt(p2 / 6.0)
    b11, b22, b33 = (a11 - q) / p, (a22 - q) / p, (a33 - q) / p
    b12, b13, b23 = a12 / p, a13 / p, a23 / p
    det_b = (
        b11 * (b22 * b33 - b23 * b23)
        - b12 * (b12 * b33 - b23 * b13)
        + b13 * (b12 * b23 - b22 * b13)
    )
    r = max(-1.0, min(1.0, 0.5 * det_b))
    phi = math.acos(r) / 3.0
    largest = q + 2.0 * p * math.cos(phi)
    smallest = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return (smallest, 3.0 * q - largest - smallest, largest)


def _scaled_jc_condition(ja: Matrix2, jb: Matrix2, ex: float, ey: float) -> float:
    """cond of J_c diag(1, 1, 2/L) = blockdiag(J_A^-1, J_B^-1) [[I, -e_perp], [I, e_perp]].

    Its Gram matrix is [[P + Q, (Q - P) e_perp], [., e_perp^T (P + Q) e_perp]] with
    P = J_A^-T J_A^-1 and Q = J_B^-T J_B^-1.
    """
    try:
        (a11, a12), (a21, a22) = _inverse_2x2(ja)
        (b11, b12), (b21, b22) = _inverse_2x2(jb)
    except NoValidSolutionError:
        return math.inf
    p11, p12, p22 = a11 * a11 + a21 * a21, a11 * a12 + a21 * a22, a12 * a12 + a22 * a22
    q11, q12, q22 = b11 * b11 + b21 * b21, b11 * b12 + b21 * b22, b12 * b12 + b22 * b22
    nx, ny = -ey, ex  # e_perp
    s11, s12, s22 = p11 + q11, p12 + q12, p22 + q22
    d11, d12, d22 = q11 - p11, q12 - p12, q22 - p22
    g13 = d11 * nx + d12 * ny
    g23 = d12 * nx + d22 * ny
    g33 = s11 * nx * nx + 2.0 * s12 * nx * ny + s22 * ny * ny
    lo, _, hi = symmetric_3x3_eigenvalues(((s11, s12, g13), (s12, s22, g23), (g13, g23, g33)))
    if lo <= 0.0:
        return math.inf
    return math.sqrt(hi / lo)


# ---- geometry ------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Mount:
    """Pose of a pantograph's base frame (P1 at its origin) in the device frame."""

    x_m: float
    y_m: float
    rotation_rad: float

    def to_device(self, p: Sequence[float]) -> tuple[float, float]:
        c, s = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
        return (self.x_m + c * p[0] - s * p[1], self.y_m + s * p[0] + c * p[1])

    def to_local(self, p: Sequence[float]) -> tuple[float, float]:
        c, s = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
        dx, dy = p[0] - self.x_m, p[1] - self.y_m
        return (c * dx + s * dy, -s * dx + c * dy)

    def rotate(self, j: Matrix2) -> Matrix2:
        """A local 2x2 Jacobian expressed in the device frame: R J."""
        c, s = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
        (j11, j12), (j21, j22) = j
        return ((c * j11 - s * j21, c * j12 - s * j22), (s * j11 + c * j21, s * j12 + c * j22))


@dataclass(frozen=True, slots=True)
class MountedPantograph:
    """One of the two five-bars and where it sits."""

    links: FiveBarLinks
    mount: Mount

    def tip(self, theta1: float, theta5: float) -> tuple[float, float]:
        return self.mount.to_device(self.links.tip(theta1, theta5))

    def inverse(self, p: Sequence[float]) -> tuple[float, float]:
        return self.links.inverse(*self.mount.to_local(p))

    def jacobian(self, theta1: float, theta5: float) -> Matrix2:
        """d(tip in the device frame)/d(theta1, theta5)."""
        return self.mount.rotate(self.links.jacobian(theta1, theta5))


# ---- dynamics and the Nicosia observer (eq (3)) --------------------------------------------


@dataclass(frozen=True, slots=True)
class FiveBarDynamics:
    """Lumped joint-space dynamics D_p(theta) thetaddot + C_p(theta, thetadot) thetadot of eq (1).

    ``proximal_inertia_kgm2``: each proximal link with its motor rotor, about its axis;
    ``elbow_mass_kg``: the share of a distal link lumped at its elbow (P2 or P4);
    ``tip_mass_kg``: the distal links' shares plus the handle load lumped at the tip P3.
    Then D_p = diag(I + m_e a1^2, I + m_e a4^2) + m_t J^T J and C_p thetadot = m_t J^T Jdot
    thetadot (with this C_p, Ddot - 2 C is skew-symmetric).
    """

    proximal_inertia_kgm2: float
    elbow_mass_kg: float
    tip_mass_kg: float

    def __post_init__(self) -> None:
        if min(self.proximal_inertia_kgm2, self.elbow_mass_kg, self.tip_mass_kg) < 0.0:
            raise DeviceError(f"negative mass or inertia in {self}")

    def mass_matrix(self, links: FiveBarLinks, theta: Sequence[float]) -> Matrix2:
        (j11, j12), (j21, j22) = links.jacobian(theta[0], theta[1])
        m = self.tip_mass_kg
        d11 = self.proximal_inertia_kgm2 + self.elbow_mass_kg * links.a1**2
        d22 = self.proximal_inertia_kgm2 + self.elbow_mass_kg * links.a4**2
        off = m * (j11 * j12 + j21 * j22)
        return (
            (d11 + m * (j11 * j11 + j21 * j21), off),
            (off, d22 + m * (j12 * j12 + j22 * j22)),
        )

    def velocity_torques(
        self, links: FiveBarLinks, theta: Sequence[float], thetadot: Sequence[float]
    ) -> tuple[float, float]:
        """C_p(theta, thetadot) thetadot: Coriolis and centrifugal joint torques (N*m)."""
        speed = math.hypot(thetadot[0], thetadot[1])
        if speed == 0.0:
            return (0.0, 0.0)
        u0, u1 = thetadot[0] / speed, thetadot[1] / speed
        h = JDOT_STEP_RAD
        jp = links.jacobian(theta[0] + h * u0, theta[1] + h * u1)
        jm = links.jacobian(theta[0] - h * u0, theta[1] - h * u1)
        k = speed / (2.0 * h)
        jdot = (
            ((jp[0][0] - jm[0][0]) * k, (jp[0][1] - jm[0][1]) * k),
            ((jp[1][0] - jm[1][0]) * k, (jp[1][1] - jm[1][1]) * k),
        )
        acc = _mat_vec(jdot, thetadot)  # Jdot thetadot, the tip's velocity-product acceleration
        force = (self.tip_mass_kg * acc[0], self.tip_mass_kg * acc[1])
        return _mat_t_vec(links.jacobian(theta[0], theta[1]), force)


@dataclass(frozen=True, slots=True)
class ObserverGains:
    """k_p (2x2, N*m/rad) and k_v (1/s) of eq (3)."""

    k_p: Matrix2
    k_v: float

    @classmethod
    def for_bandwidth(
        cls, mass_matrix: Matrix2, bandwidth_hz: float, damping: float = 1.0
    ) -> ObserverGains:
        """Gains that give the error dynamics D e'' + k_v D e' + k_p e = tau_env the natural
        frequency ``bandwidth_hz`` and damping ratio ``damping`` at ``mass_matrix``."""
        if bandwidth_hz <= 0.0 or damping <= 0.0:
            raise DeviceError("observer bandwidth and damping must be positive")
        w = 2.0 * math.pi * bandwidth_hz
        (d11, d12), (d21, d22) = mass_matrix
        return cls(
            k_p=((w * w * d11, w * w * d12), (w * w * d21, w * w * d22)), k_v=2.0 * damping * w
        )


@dataclass(frozen=True, slots=True)
class ObserverEstimate:
    """One observer output: joint velocity (rad/s) and the joint torques the hand produces
    (N*m, tau_env = k_p theta_tilde at steady state)."""

    joint_velocity: tuple[float, float]
    hand_torque: tuple[float, float]


class NicosiaObserver:
    """The simplified Nicosia observer of the planar-environment paper, eq (3), for one pantograph;
    pure, the time
    step is passed in. With theta_tilde = theta - theta_hat_p:

        d theta_hat_p / dt = theta_hat_v + k_v theta_tilde            (= velocity estimate)
        d theta_hat_v / dt = D_p(theta)^-1 (-C_p(theta, w) w + k_p theta_tilde + tau_p)

    where w is the velocity estimate; the hand's joint torques are k_p theta_tilde. Integrated
    by explicit Euler: keep 2 pi bandwidth * dt below about 0.5.
    """

    __slots__ = ("_theta_hat", "_vel_hat", "dynamics", "gains", "links")

    def __init__(
        self,
        links: FiveBarLinks,
        dynamics: FiveBarDynamics,
        gains: ObserverGains,
        theta0: Sequence[float],
        velocity0: Sequence[float] = (0.0, 0.0),
    ) -> None:
        self.links = links
        self.dynamics = dynamics
        self.gains = gains
        self._theta_hat = (float(theta0[0]), float(theta0[1]))
        self._vel_hat = (float(velocity0[0]), float(velocity0[1]))

    def step(self, theta: Sequence[float], tau: Sequence[float], dt: float) -> ObserverEstimate:
        """Feed one sample (measured joint angles, applied motor torques) and advance by dt."""
        e0 = theta[0] - self._theta_hat[0]
        e1 = theta[1] - self._theta_hat[1]
        k_v = self.gains.k_v
        w = (self._vel_hat[0] + k_v * e0, self._vel_hat[1] + k_v * e1)
        hand = _mat_vec(self.gains.k_p, (e0, e1))
        c = self.dynamics.velocity_torques(self.links, theta, w)
        d_inv = _inverse_2x2(self.dynamics.mass_matrix(self.links, theta))
        acc = _mat_vec(d_inv, (tau[0] + hand[0] - c[0], tau[1] + hand[1] - c[1]))
        self._theta_hat = (self._theta_hat[0] + dt * w[0], self._theta_hat[1] + dt * w[1])
        self._vel_hat = (self._vel_hat[0] + dt * acc[0], self._vel_hat[1] + dt * acc[1])
        return ObserverEstimate(joint_velocity=w, hand_torque=hand)


@dataclass(frozen=True, slots=True)
class TwinEstimate:
    """The twin observer's output: joint velocities (rad/s), handle velocity
    (m/s, m/s, rad/s), the hand wrench on the handle (N, N, N*m) and the per-joint hand
    torques it was combined from (N*m)."""

    joint_velocity: tuple[float, float, float, float]
    handle_velocity: tuple[float, float, float]
    hand_wrench: tuple[float, float, float]
    hand_torque: tuple[float, float, float, float]


class TwinObserver:
    """One Nicosia observer per pantograph; their hand torques are combined into the wrench on
    the handle, u_h = J_c^T tau_env (the internal bar force drops out: it is in the null space
    of J_c^T)."""

    __slots__ = ("device", "observers")

    def __init__(
        self,
        device: TwinPantograph,
        q0: Sequence[float],
        bandwidth_hz: float | None = None,
        damping: float | None = None,
    ) -> None:
        self.device = device
        bw = device.observer_bandwidth_hz if bandwidth_hz is None else bandwidth_hz
        zeta = device.observer_damping if damping is None else damping
        self.observers = tuple(
            NicosiaObserver(
                p.links,
                device.dynamics,
                ObserverGains.for_bandwidth(device.dynamics.mass_matrix(p.links, qi), bw, zeta),
                qi,
            )
            for p, qi in ((device.pantograph_a, q0[0:2]), (device.pantograph_b, q0[2:4]))
        )

    def step(self, q: Sequence[float], tau: Sequence[float], dt: float) -> TwinEstimate:
        ea = self.observers[0].step(q[0:2], tau[0:2], dt)
        eb = self.observers[1].step(q[2:4], tau[2:4], dt)
        qdot = ea.joint_velocity + eb.joint_velocity
        hand_torque = ea.hand_torque + eb.hand_torque
        return TwinEstimate(
            joint_velocity=qdot,
            handle_velocity=self.device.handle_velocity(q, qdot),
            hand_wrench=self.device.wrench(q, hand_torque),
            hand_torque=hand_torque,
        )


# ---- the parameter file ------------------------------------------------------------------


class PantographTable(Strict, frozen=True, kw_only=True):
    """``[pantograph_a]`` / ``[pantograph_b]``: one five-bar (mm) and its mount."""

    links_mm: LinksMm
    #: where its P1 sits in the device frame (mm) ...
    mount_mm: tuple[Finite, Finite]
    #: ... and the turn of its base frame (deg)
    mount_deg: Finite

    def mounted(self) -> MountedPantograph:
        x_mm, y_mm = self.mount_mm
        return MountedPantograph(
            FiveBarLinks(*(a * 1e-3 for a in self.links_mm)),
            Mount(x_mm * 1e-3, y_mm * 1e-3, math.radians(self.mount_deg)),
        )


class DynamicsTable(Strict, frozen=True, kw_only=True):
    """``[dynamics]``: the lumped masses of ``FiveBarDynamics``."""

    proximal_inertia_kgm2: NonNegative
    elbow_mass_kg: NonNegative
    tip_mass_kg: NonNegative


class ObserverTable(Strict, frozen=True, kw_only=True):
    """``[observer]``: the Nicosia observer's bandwidth and damping (eq (3))."""

    bandwidth_hz: Positive = 10.0
    damping: Positive = 1.0


class TwinPantographFile(DeviceFile, frozen=True, kw_only=True):
    """A twin pantograph parameter file: (theta1, theta5) of A, then of B."""

    n_joints = 4

    pantograph_a: PantographTable
    pantograph_b: PantographTable
    bar_length_mm: Positive
    handle_workspace_mm: WorkspaceMm
    dynamics: DynamicsTable
    observer: ObserverTable = ObserverTable()


# ---- the device model ----------------------------------------------------------------------


class TwinPantograph(DeviceModel):
    """Twin planar pantograph: joints (A theta1, A theta5, B theta1, B theta5), task
    (x_c, y_c, alpha). ``tip`` returns the task vector; ``jacobian`` is the paper's J_c."""

    name = "twin_pantograph"
    n_joints = 4
    task_dim = 3
    position_dim = 2  # (x, y) in metres; the third task component is the rotation (rad)

    def __init__(
        self,
        pantograph_a: MountedPantograph,
        pantograph_b: MountedPantograph,
        bar_length_m: float,
        handle_workspace: WorkspaceRectangle,
        dynamics: FiveBarDynamics,
        encoders: Sequence[EncoderSpec],
        actuators: Sequence[ActuatorSpec],
        joint_limits: Sequence[tuple[float, float]],
        observer_bandwidth_hz: float = 10.0,
        observer_damping: float = 1.0,
        name: str | None = None,
    ) -> None:
        super().__init__(encoders, actuators, joint_limits)
        if not (math.isfinite(bar_length_m) and bar_length_m > 0.0):
            raise DeviceError(f"bar length must be positive, got {bar_length_m}")
        self.pantograph_a = pantograph_a
        self.pantograph_b = pantograph_b
        self.bar_length_m = float(bar_length_m)
        self.handle_workspace = handle_workspace
        self.dynamics = dynamics
        self.observer_bandwidth_hz = float(observer_bandwidth_hz)
        self.observer_damping = float(observer_damping)
        if name is not None:
            self.name = name

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> TwinPantograph:
        """Build from a parameter table (see ``params/twin_pantograph.toml``,
        ``TwinPantographFile``); a DeviceError names the key."""
        f = read_device_file(params, TwinPantographFile)
        panto_a, panto_b = f.pantograph_a.mounted(), f.pantograph_b.mounted()
        bar_length_m = f.bar_length_mm * 1e-3
        workspace = f.handle_workspace_mm.rectangle()
        d = f.dynamics
        dynamics = FiveBarDynamics(d.proximal_inertia_kgm2, d.elbow_mass_kg, d.tip_mass_kg)
        bandwidth_hz, damping = f.observer.bandwidth_hz, f.observer.damping
        encoders, actuators, limits = f.joint_parts()
        return cls(
            panto_a,
            panto_b,
            bar_length_m,
            workspace,
            dynamics,
            encoders,
            actuators,
            limits,
            observer_bandwidth_hz=bandwidth_hz,
            observer_damping=damping,
            name=f.name,
        )

    # ---- kinematics ---------------------------------------------------------------------

    def bar_ends(self, q: Sequence[float]) -> tuple[tuple[float, float], tuple[float, float]]:
        """Tips of pantographs A and B (the two ends of the connecting bar), device frame."""
        return (self.pantograph_a.tip(q[0], q[1]), self.pantograph_b.tip(q[2], q[3]))

    def link_points(self, q: Sequence[float]) -> list[list[tuple[float, float]]]:
        """Both five-bars (P1 .. P5 each, device frame) and the bar between their tips (m)."""
        out = []
        for pan, (t1, t5) in ((self.pantograph_a, q[0:2]), (self.pantograph_b, q[2:4])):
            out.append([pan.mount.to_device(p) for p in five_bar_points(pan.links, t1, t5)])
        out.append(list(self.bar_ends(q)))
        return out

    def tip(self, q: Sequence[float]) -> tuple[float, float, float]:
        """(x_c, y_c, alpha): mid-point of the bar ends and the bar's angle (hot path)."""
        (xa, ya), (xb, yb) = self.bar_ends(q)
        return (0.5 * (xa + xb), 0.5 * (ya + yb), math.atan2(yb - ya, xb - xa))

    def forward(self, q: Sequence[float]) -> ForwardSolution:
        x, y, alpha = self.tip([float(v) for v in q])
        c, s = math.cos(alpha), math.sin(alpha)
        return ForwardSolution(
            tip=(x, y, alpha), rotation=((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))
        )

    def inverse(self, tip: Sequence[float]) -> tuple[float, float, float, float]:
        x, y, alpha = (float(v) for v in tip)
        half = 0.5 * self.bar_length_m
        ca, sa = half * math.cos(alpha), half * math.sin(alpha)
        qa = self.pantograph_a.inverse((x - ca, y - sa))
        qb = self.pantograph_b.inverse((x + ca, y + sa))
        return qa + qb

    def tip_jacobian(self, q: Sequence[float]) -> np.ndarray:
        """d(x_c, y_c, alpha)/dq (3x4) of ``tip``; a left inverse of J_c."""
        (xa, ya), (xb, yb) = self.bar_ends(q)
        ja = np.array(self.pantograph_a.jacobian(q[0], q[1]))
        jb = np.array(self.pantograph_b.jacobian(q[2], q[3]))
        dx, dy = xb - xa, yb - ya
        r2 = dx * dx + dy * dy
        normal = np.array([-dy, dx]) / r2  # d alpha / d(P_B - P_A)
        return np.vstack([np.hstack([0.5 * ja, 0.5 * jb]), np.hstack([-normal @ ja, normal @ jb])])

    def handle_velocity(
        self, q: Sequence[float], qdot: Sequence[float]
    ) -> tuple[float, float, float]:
        """``tip_jacobian(q) @ qdot`` in plain floats (hot path): the mid-point's velocity is
        the mean of the bar ends' J_A qdot_A and J_B qdot_B, the bar's rate their difference
        across the bar, e_perp . (v_B - v_A) / |P_B - P_A|."""
        (xa, ya), (xb, yb) = self.bar_ends(q)
        va = _mat_vec(self.pantograph_a.jacobian(q[0], q[1]), qdot[0:2])
        vb = _mat_vec(self.pantograph_b.jacobian(q[2], q[3]), qdot[2:4])
        dx, dy = xb - xa, yb - ya
        r2 = dx * dx + dy * dy
        if r2 == 0.0:
            raise NoValidSolutionError("twin pantograph: the bar ends coincide")
        omega = (-dy * (vb[0] - va[0]) + dx * (vb[1] - va[1])) / r2
        return (0.5 * (va[0] + vb[0]), 0.5 * (va[1] + vb[1]), omega)

    def _unit_bar(self, q: Sequence[float]) -> tuple[float, float]:
        (xa, ya), (xb, yb) = self.bar_ends(q)
        r = math.hypot(xb - xa, yb - ya)
        if r == 0.0:
            raise NoValidSolutionError("twin pantograph: the bar ends coincide")
        return ((xb - xa) / r, (yb - ya) / r)

    def jacobian(self, q: Sequence[float]) -> np.ndarray:
        """The paper's J_c (4x3): qdot = J_c Xdot_c, u = J_c^T tau (eq (2))."""
        ex, ey = self._unit_bar(q)
        half = 0.5 * self.bar_length_m
        ja_inv = np.array(_inverse_2x2(self.pantograph_a.jacobian(q[0], q[1])))
        jb_inv = np.array(_inverse_2x2(self.pantograph_b.jacobian(q[2], q[3])))
        # d P_A / d X_c and d P_B / d X_c: P = (x, y) -/+ (L/2) (cos alpha, sin alpha)
        ga = np.array([[1.0, 0.0, half * ey], [0.0, 1.0, -half * ex]])
        gb = np.array([[1.0, 0.0, -half * ey], [0.0, 1.0, half * ex]])
        return np.vstack([ja_inv @ ga, jb_inv @ gb])

    def jacobian_floats(self, q: Sequence[float]) -> tuple[tuple[float, float, float], ...]:
        """J_c of ``jacobian(q)`` as four rows of plain floats (hot path)."""
        ex, ey = self._unit_bar(q)
        half = 0.5 * self.bar_length_m
        rows = []
        for panto, qi, sign in (
            (self.pantograph_a, q[0:2], 1.0),
            (self.pantograph_b, q[2:4], -1.0),
        ):
            gx, gy = sign * half * ey, -sign * half * ex  # d P / d alpha
            for r0, r1 in _inverse_2x2(panto.jacobian(float(qi[0]), float(qi[1]))):
                rows.append((r0, r1, r0 * gx + r1 * gy))
        return tuple(rows)

    def condition_number(self, q: Sequence[float]) -> float:
        """cond(J_c diag(1, 1, 2/L)) in plain floats: alpha measured as the arc (L/2) alpha the
        bar ends travel, so that all three columns are rad per metre. Infinite at a singularity
        of either pantograph."""
        try:
            ex, ey = self._unit_bar(q)
            ja = self.pantograph_a.jacobian(q[0], q[1])
            jb = self.pantograph_b.jacobian(q[2], q[3])
        except NoValidSolutionError:
            return math.inf
        return _scaled_jc_condition(ja, jb, ex, ey)

    # ---- dynamics -------------------------------------------------------------------------

    def joint_inertia(self, q: Sequence[float]) -> np.ndarray:
        """D = blockdiag(D_A, D_B) (4x4, kg*m^2): both pantographs' D_p of eq (1)."""
        d = np.zeros((4, 4))
        d[:2, :2] = self.dynamics.mass_matrix(self.pantograph_a.links, q[0:2])
        d[2:, 2:] = self.dynamics.mass_matrix(self.pantograph_b.links, q[2:4])
        return d

    def task_inertia(self, q: Sequence[float]) -> np.ndarray:
        """M_c of eq (2) (3x3; kg, and kg*m^2 for alpha): J_c^T D J_c, the handle's inertia
        with both pantographs' lumped masses."""
        jc = self.jacobian(q)
        inertia: np.ndarray = jc.T @ self.joint_inertia(q) @ jc
        return inertia

    def task_inertia_rows(self, q: Sequence[float]) -> tuple[tuple[float, float, float], ...]:
        """``task_inertia(q)`` as three rows of plain floats (hot path)."""
        rows = self.jacobian_floats(q)
        out = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
        for k, (panto, qi) in enumerate(((self.pantograph_a, q[0:2]), (self.pantograph_b, q[2:4]))):
            (d00, d01), (d10, d11) = self.dynamics.mass_matrix(panto.links, qi)
            j0, j1 = rows[2 * k], rows[2 * k + 1]
            for i in range(3):
                a0 = d00 * j0[i] + d10 * j1[i]  # (J^T D)[i][0]
                a1 = d01 * j0[i] + d11 * j1[i]  # (J^T D)[i][1]
                row = out[i]
                for j in range(3):
                    row[j] += a0 * j0[j] + a1 * j1[j]
        return tuple(tuple(r) for r in out)  # type: ignore[misc]  # 3 rows of 3, as built

    def hand_observer(self, q0: Sequence[float]) -> TwinObserver:
        """A fresh eq (3) observer of both pantographs started at joints ``q0``."""
        return TwinObserver(self, q0)

    # ---- statics: wrench, redundancy and the bar's internal force ----------------------

    def internal_force_torques(self, q: Sequence[float]) -> tuple[float, float, float, float]:
        """n: the joint torques that put 1 N of tension in the connecting bar (pantograph A
        pushes its end along -e, B along +e, e the unit vector from A's end to B's); they span
        the null space of J_c^T."""
        ex, ey = self._unit_bar(q)
        na = _mat_t_vec(self.pantograph_a.jacobian(q[0], q[1]), (-ex, -ey))
        nb = _mat_t_vec(self.pantograph_b.jacobian(q[2], q[3]), (ex, ey))
        return na + nb

    def bar_end_forces(
        self, q: Sequence[float], tau: Sequence[float]
    ) -> tuple[tuple[float, float], tuple[float, float]]:
        """Forces (N, device frame) the two pantograph tips exert on the bar ends under the
        joint torques ``tau``: f = J^-T tau for each pantograph."""
        ja = self.pantograph_a.jacobian(q[0], q[1])
        jb = self.pantograph_b.jacobian(q[2], q[3])
        return (
            _mat_t_vec(_inverse_2x2(ja), tau[0:2]),
            _mat_t_vec(_inverse_2x2(jb), tau[2:4]),
        )

    def bar_internal_force(self, q: Sequence[float], tau: Sequence[float]) -> float:
        """Longitudinal internal force of the connecting bar under ``tau`` (N, tension > 0):
        the axial force the two ends are pulled apart with, (e.f_B - e.f_A) / 2. Adding s n
        (``internal_force_torques``) adds exactly s; the wrench does not change."""
        ex, ey = self._unit_bar(q)
        (fax, fay), (fbx, fby) = self.bar_end_forces(q, tau)
        return 0.5 * ((ex * fbx + ey * fby) - (ex * fax + ey * fay))

    def wrench(self, q: Sequence[float], tau: Sequence[float]) -> tuple[float, float, float]:
        """The wrench (Fx, Fy, Mz) on the handle produced by joint torques: u = J_c^T tau."""
        ex, ey = self._unit_bar(q)
        half = 0.5 * self.bar_length_m
        (fax, fay), (fbx, fby) = self.bar_end_forces(q, tau)
        moment = half * (-ey * (fbx - fax) + ex * (fby - fay))
        return (fax + fbx, fay + fby, moment)

    def joint_torques(self, q: Sequence[float], force: Sequence[float]) -> tuple[float, ...]:
        """Joint torques for the handle wrench ``force`` = (Fx, Fy, Mz) with zero internal force
        along the bar, faded out near singularities; plain floats (hot path).

        Of all tau = tau_p + s n with J_c^T tau = u, the one with bar_internal_force = 0 has, in
        closed form, f_A = F/2 - (M/L) e_perp and f_B = F/2 + (M/L) e_perp at the bar ends
        (each pantograph takes half the force, the moment is a couple across the bar), and
        tau = (J_A^T f_A, J_B^T f_B). ``minimum_internal_force_torques`` computes the same by
        the null space of J_c^T. (It is also ``tip_jacobian(q).T @ u``: the mid-point and the
        bar angle weigh both ends alike. The minimum-norm torques pinv(J_c^T) u differ: they
        stretch or squeeze the bar wherever the two pantographs' Jacobians differ.)
        """
        try:
            ex, ey = self._unit_bar(q)
            ja = self.pantograph_a.jacobian(q[0], q[1])
            jb = self.pantograph_b.jacobian(q[2], q[3])
        except NoValidSolutionError:
            return (0.0, 0.0, 0.0, 0.0)
        scale = self.force_scale(_scaled_jc_condition(ja, jb, ex, ey))
        k = float(force[2]) / self.bar_length_m
        hx, hy = 0.5 * float(force[0]), 0.5 * float(force[1])
        ta = _mat_t_vec(ja, (hx + k * ey, hy - k * ex))
        tb = _mat_t_vec(jb, (hx - k * ey, hy + k * ex))
        return (ta[0] * scale, ta[1] * scale, tb[0] * scale, tb[1] * scale)

    def minimum_internal_force_torques(
        self, q: Sequence[float], wrench: Sequence[float]
    ) -> np.ndarray:
        """The same torques as ``joint_torques`` (without fade-out), the long way: a particular
        solution of J_c^T tau = u (least squares), plus the multiple of the null-space vector of
        J_c^T that cancels the bar's internal force."""
        jct = self.jacobian(q).T
        tau_p = np.linalg.lstsq(jct, np.asarray(wrench, dtype=float), rcond=None)[0]
        n = null_space(jct)[:, 0]
        t_p = self.bar_internal_force(q, tau_p)
        t_n = self.bar_internal_force(q, n)
        if abs(t_n) < 1e-12:
            raise NoValidSolutionError("the null space of J_c^T does not load the bar")
        torques: np.ndarray = tau_p - (t_p / t_n) * n
        return torques

    # ---- workspace ----------------------------------------------------------------------

    def home(self) -> tuple[float, float, float, float]:
        """Joints with the handle at the centre of its workspace and the bar along +x."""
        x, y = self.handle_workspace.centre
        return self.inverse((x, y, 0.0))

    def sample_joints(self, rng: np.random.Generator, n: int, margin: float = 0.1) -> np.ndarray:
        """n consistent configurations: the handle uniform in its workspace shrunk by
        ``margin``, the bar at any angle (a box in joint space would break the bar)."""
        box = self.handle_workspace.shrunk(margin)
        xs = rng.uniform(box.x_left_m, box.x_right_m, size=n)
        ys = rng.uniform(box.y_bottom_m, box.y_top_m, size=n)
        alphas = rng.uniform(-math.pi, math.pi, size=n)
        return np.array([self.inverse(p) for p in zip(xs, ys, alphas, strict=True)])

    def pantograph_conditions(self, q: Sequence[float]) -> tuple[float, float]:
        """cond of each pantograph's own Jacobian at q."""
        return (
            condition_2x2(self.pantograph_a.links.jacobian(q[0], q[1])),
            condition_2x2(self.pantograph_b.links.jacobian(q[2], q[3])),
        )
