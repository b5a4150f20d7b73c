"""Pure control cores of the planar-robot report's 3R arm (devices/planar3.py).

- Fig. 4, section II.D: each motor's velocity closed by a PID plus a feedforward of the
  friction model of eq. (2) / Table II evaluated at the commanded velocity
  (``JointVelocityController``). The report's gains are (P, I, D) = (1.5, 10, 0) for motors
  1 and 3 and (1.5, 30, 0) for motor 2 (section III.C), in its units: the error is in
  deg/s (the unit of Table II's velocity) and the output a current in mA (the unit of
  Table II's currents, which the feedforward is added to; the report sends currents to the
  Dynamixel, section II.A). In SI on this device, with K_i = 1.487 N*m/A
  (devices/params/planar3.toml), a gain of 1 mA per deg/s is 1e-3 * (180/pi) * 1.487 =
  0.0852 N*m per rad/s, so P = 1.5 is 0.128 N*m*s/rad and I = 10 (30) is 0.852 (2.556)
  N*m/rad (``paper_velocity_gains``). Assumed: the report's I multiplies the error
  integrated over seconds (so the gains do not depend on its 40 Hz loop rate). The integral
  clamp (200 mA) is ours: the report uses integral clamping but gives no bound.
- Fig. 6, section II.E: the Jacobian-based cascade. A linear path from the start to the
  target (``LinearPath``), a task-space PID on the error to the path's current point, eq.
  (4)-(5) (damped least squares with joint weights and the clamp of the step) mapping the
  task command to joint velocities, and the velocity loop above
  (``CascadeController``). The device's task is the tip (x, y); the end effector's
  orientation phi = q1 + q2 + q3 is added here as a third task row (1, 1, 1), scaled by a
  length (the last arm's, 0.1 m) so that all three rows are in metres and eq. (4)'s damping
  k (m) and clamp d_max apply to them alike. Without a target phi the 2-row Jacobian of the
  report's appendix 2 is used and phi is left free; the arm's self-motion (the null space of
  that Jacobian) is then driven away from the joint limits (ours, ``CascadeSettings``).
- The joint velocity is not measured by the box (the Dynamixel reports one, our box only
  counts): ``VelocityEstimator`` differences the encoder angle over a time window.

Units SI: m, rad, s, N*m. Every update takes its time step; nothing here does I/O.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from devices.planar3 import Planar3R
from host.control.pid import PidBank, PidGains
from protocol.errors import ConfigurationError

#: The report's velocity-loop gains (section III.C): (P, I, D) per motor, error in deg/s,
#: output in mA
PAPER_VELOCITY_GAINS_MA: tuple[tuple[float, float, float], ...] = (
    (1.5, 10.0, 0.0),
    (1.5, 30.0, 0.0),
    (1.5, 10.0, 0.0),
)
#: integral clamp of the velocity loops, mA (ours: the report gives none)
VELOCITY_INTEGRAL_LIMIT_MA = 200.0
ZERO3 = (0.0, 0.0, 0.0)
#: the report's current limit, mA (section II.A)
CURRENT_LIMIT_MA = 500.0


def paper_velocity_gains(
    model: Planar3R,
    gains_ma: Sequence[Sequence[float]] = PAPER_VELOCITY_GAINS_MA,
    integral_limit_ma: float = VELOCITY_INTEGRAL_LIMIT_MA,
) -> tuple[PidGains, ...]:
    """The report's (P, I, D) gains in mA per deg/s (per deg, per deg/s^2) as SI gains in
    N*m per rad/s (per rad, per rad/s^2) through each motor's K_i: factor
    1e-3 A/mA * (180/pi) * K_i."""
    out = []
    for (kp, ki, kd), act in zip(gains_ma, model.actuators, strict=True):
        factor = 1e-3 * (180.0 / math.pi) * act.torque_constant_nm_per_a
        torque_per_ma = 1e-3 * act.torque_constant_nm_per_a
        out.append(
            PidGains(
                kp * factor,
                ki * factor,
                kd * factor,
                integral_limit=integral_limit_ma * torque_per_ma,
                output_limit=CURRENT_LIMIT_MA * torque_per_ma,
            )
        )
    return tuple(out)


def friction_feedforward(
    model: Planar3R, qdot: Sequence[float], smoothing_rad_s: float = 0.0
) -> tuple[float, ...]:
    """Eq. (2) at ``qdot`` (rad/s): the torques (N*m) the motors spend against friction.
    ``smoothing_rad_s`` > 0 replaces sign(qdot) by qdot / smoothing within +-smoothing (our
    choice, so that a commanded velocity crossing zero does not flip the whole Coulomb
    current at once); 0 is the report's sign()."""
    if smoothing_rad_s <= 0:
        return model.friction_torques(qdot)
    fr = model.friction
    out = []
    for c1, c2, v, act in zip(
        fr.viscous_a_per_rad_s, fr.coulomb_a, qdot, model.actuators, strict=True
    ):
        s = max(-1.0, min(1.0, v / smoothing_rad_s))
        out.append(act.torque_constant_nm_per_a * (c1 * v + c2 * s))
    return tuple(out)


class VelocityEstimator:
    """Joint velocity (rad/s) from encoder angles: (q(t) - q(t - T)) / T over the samples of
    the last ``window_s`` seconds (one quantum of 4096 counts/turn over 40 ms is 2.2 deg/s;
    a longer window is finer and slower)."""

    __slots__ = ("_samples", "window_s")

    def __init__(self, window_s: float = 0.04) -> None:
        if not (window_s > 0 and math.isfinite(window_s)):
            raise ConfigurationError(f"velocity window must be a positive time, got {window_s}")
        self.window_s = window_s
        self._samples: deque[tuple[float, tuple[float, ...]]] = deque()

    def update(self, t: float, q: Sequence[float]) -> tuple[float, ...]:
        samples = self._samples
        samples.append((t, tuple(q)))
        while len(samples) > 2 and t - samples[1][0] >= self.window_s:
            samples.popleft()
        t0, q0 = samples[0]
        if t <= t0:
            return (0.0,) * len(q)
        return tuple((a - b) / (t - t0) for a, b in zip(q, q0, strict=True))


class JointVelocityController:
    """Fig. 4: per motor, torque = friction(qdot_ref) + PID(qdot_ref - qdot)."""

    def __init__(
        self,
        model: Planar3R,
        gains: Sequence[PidGains] | None = None,
        *,
        feedforward: bool = True,
        smoothing_rad_s: float = 0.01,
    ) -> None:
        self.model = model
        self.gains = tuple(paper_velocity_gains(model) if gains is None else gains)
        if len(self.gains) != model.n_joints:
            raise ConfigurationError(f"need {model.n_joints} velocity gains, got {len(self.gains)}")
        self.pid = PidBank(self.gains)
        self.feedforward = feedforward
        self.smoothing_rad_s = smoothing_rad_s

    def reset(self) -> None:
        self.pid.reset()

    def update(
        self, qdot_ref: Sequence[float], qdot: Sequence[float], dt: float
    ) -> tuple[float, ...]:
        ff = (
            friction_feedforward(self.model, qdot_ref, self.smoothing_rad_s)
            if self.feedforward
            else None
        )
        errors = [r - v for r, v in zip(qdot_ref, qdot, strict=True)]
        return self.pid.update(errors, dt, ff)


# ---- the task: (x, y) and the orientation phi ----------------------------------------------


def wrap_angle(a: float) -> float:
    """``a`` in (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


def pose(model: Planar3R, q: Sequence[float]) -> tuple[float, float, float]:
    """(x, y, phi): the tip (appendix 1) and the end effector's orientation q1 + q2 + q3."""
    x, y = model.tip(q)
    return x, y, float(q[0] + q[1] + q[2])


def inverse_pose(
    model: Planar3R, x: float, y: float, phi: float
) -> tuple[tuple[float, float, float], ...]:
    """Closed-form inverse of (x, y, phi): the wrist (x, y) - l3 (cos phi, sin phi) by the
    two-link solution (both elbows), then q3 = phi - q1 - q2; only the solutions inside the
    joint limits (possibly none)."""
    l1, l2, l3 = model.link_lengths
    wx, wy = x - l3 * math.cos(phi), y - l3 * math.sin(phi)
    c2 = (wx * wx + wy * wy - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if not -1.0 <= c2 <= 1.0:
        return ()
    out = []
    for q2 in {math.acos(c2), -math.acos(c2)}:
        q1 = wrap_angle(math.atan2(wy, wx) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2)))
        q3 = phi - q1 - q2
        for q3k in (q3 - 2 * math.pi, q3, q3 + 2 * math.pi):
            q = (q1, q2, q3k)
            if all(lo <= v <= hi for v, (lo, hi) in zip(q, model.joint_limits, strict=True)):
                out.append(q)
    return tuple(out)


def reachable(model: Planar3R, x: float, y: float, phi: float | None) -> bool:
    """Inside the half-disc workspace (Fig. 1) and reachable within the joint limits, at
    ``phi`` or (None) at some orientation in 5 deg steps."""
    if not (math.isfinite(x) and math.isfinite(y)) or not model.in_workspace((x, y)):
        return False
    phis = (phi,) if phi is not None else [math.radians(a) for a in range(-180, 180, 5)]
    return any(inverse_pose(model, x, y, p) for p in phis)


def _limit_margin(model: Planar3R, q: Sequence[float]) -> float:
    return min(min(v - lo, hi - v) for v, (lo, hi) in zip(q, model.joint_limits, strict=True))


def _path_margin(
    model: Planar3R,
    q_start: Sequence[float],
    start: tuple[float, float, float],
    goal: tuple[float, float, float],
    samples: int,
) -> float | None:
    """Follow the straight path in (x, y, phi) by the closed-form inverse, keeping the start's
    elbow side and the solution nearest the previous one: the smallest distance of a joint
    to its limit on the way (rad), or None if the path leaves the reach. From a start
    outside the joint limits only the goal is checked."""
    inside = _limit_margin(model, q_start) >= 0
    q_prev = tuple(q_start)
    margin = math.inf
    for k in range(1, samples + 1) if inside else (samples,):
        s = k / samples
        via = tuple(a + s * (b - a) for a, b in zip(start, goal, strict=True))
        sols = inverse_pose(model, *via)
        if inside and q_prev[1] != 0:
            sols = tuple(q for q in sols if q[1] * q_prev[1] >= 0)  # no elbow flip
        if not sols:
            return None
        q_prev = min(sols, key=lambda q: max(abs(a - b) for a, b in zip(q, q_prev, strict=True)))
        margin = min(margin, _limit_margin(model, q_prev))
    return margin


def out_of_reach(model: Planar3R, x: float, y: float, phi: float | None) -> ConfigurationError:
    """The error for a target (x, y) m (at ``phi`` rad) the arm cannot reach."""
    what = f"({x:.4g}, {y:.4g}) m" + ("" if phi is None else f" at {math.degrees(phi):.4g} deg")
    return ConfigurationError(
        f"target {what} is out of reach of the planar3 arm (the half-disc x >= 0 of radius "
        f"{model.workspace_radius:g} m, its joint limits, arms "
        f"{', '.join(f'{l:g}' for l in model.link_lengths)} m)"
    )


def plan_target(
    model: Planar3R,
    q_start: Sequence[float],
    x: float,
    y: float,
    phi: float | None,
    samples: int = 40,
) -> float | None:
    """Check a target before moving: ConfigurationError for (x, y) out of reach or, with
    ``phi``, for no straight path in (x, y, phi) within the joint limits (on the start's
    elbow side); the goal orientation, phi + 2 pi k nearest to the start's whose path
    stays within the limits (None without ``phi``)."""
    if not reachable(model, x, y, None):
        raise out_of_reach(model, x, y, None)
    if phi is None:
        return None
    if not math.isfinite(phi):
        raise ConfigurationError(f"target orientation must be finite, got {phi}")
    start = pose(model, q_start)
    near = start[2] + wrap_angle(phi - start[2])
    candidates = sorted(
        (near + 2 * math.pi * k for k in (-1, 0, 1)), key=lambda p: abs(p - start[2])
    )
    if not any(inverse_pose(model, x, y, p) for p in candidates):
        raise out_of_reach(model, x, y, phi)
    for p in candidates:
        if _path_margin(model, q_start, start, (x, y, p), samples) is not None:
            return p
    raise ConfigurationError(
        f"the straight path from the tip at ({start[0]:.4g}, {start[1]:.4g}) m, "
        f"{math.degrees(start[2]):.4g} deg to the target at {math.degrees(phi):.4g} deg leaves "
        "the planar3 arm's reach within its joint limits: go there through an intermediate "
        "target, or leave the orientation free"
    )


@dataclass(frozen=True, slots=True)
class LinearPath:
    """Fig. 6's path generation: the straight line from ``start`` to ``goal`` (x, y, phi),
    run at constant speed; ``at(t)`` is the via point at time t and its velocity. The
    duration is the longer of the distance at ``speed_m_s`` and the turn at
    ``angular_speed_rad_s``."""

    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    speed_m_s: float = 0.05
    angular_speed_rad_s: float = math.radians(30.0)

    def __post_init__(self) -> None:
        if not (self.speed_m_s > 0 and self.angular_speed_rad_s > 0):
            raise ConfigurationError("path speeds must be positive")

    @property
    def duration_s(self) -> float:
        d = math.hypot(self.goal[0] - self.start[0], self.goal[1] - self.start[1])
        return max(d / self.speed_m_s, abs(self.goal[2] - self.start[2]) / self.angular_speed_rad_s)

    def at(self, t: float) -> tuple[float, float, float]:
        T = self.duration_s
        s = 1.0 if T <= 0 or t >= T else max(0.0, t / T)
        return tuple(a + s * (b - a) for a, b in zip(self.start, self.goal, strict=True))  # type: ignore[return-value]

    def velocity(self, t: float) -> tuple[float, float, float]:
        """d at(t) / dt: constant on the way, zero before and after."""
        T = self.duration_s
        if T <= 0 or not 0 <= t < T:
            return ZERO3
        return tuple((b - a) / T for a, b in zip(self.start, self.goal, strict=True))  # type: ignore[return-value]


def dls_velocity(
    model: Planar3R,
    q: Sequence[float],
    u: Sequence[float],
    *,
    orientation_length_m: float | None,
    max_speed_m_s: float,
    locked: Sequence[bool] = (False, False, False),
    null_space: Sequence[float] | None = None,
) -> tuple[float, float, float]:
    """Eq. (4)-(5) on a task velocity ``u``: qdot = J* clamp(u), J* = W^-1 J^T
    (J W^-1 J^T + k^2 I)^-1. ``u`` is (xdot, ydot) in m/s, or (xdot, ydot, L phidot) with
    the orientation row L (1, 1, 1) when ``orientation_length_m`` L is given; clamp bounds
    ||u|| by ``max_speed_m_s``; W and k are the device's (``[ik]``). A locked joint gets
    W^-1 = 0. ``null_space`` (rad/s, ours) adds (I - J* J) qdot_0: a joint motion that
    leaves the tip where it is (up to the damping)."""
    rows = list(model._jacobian_rows(q))
    if orientation_length_m is not None:
        rows.append((orientation_length_m,) * 3)
    J = np.array(rows)
    v = np.array(u[: len(rows)], dtype=float)
    norm = float(np.linalg.norm(v))
    if norm >= max_speed_m_s:  # eq. (5)
        v *= max_speed_m_s / norm
    winv = np.array(
        [0.0 if lock else 1.0 / w for w, lock in zip(model.dls.joint_weights, locked, strict=True)]
    )
    k2 = model.dls.damping_m**2
    JW = J * winv  # J W^-1
    A = JW @ J.T + k2 * np.eye(len(rows))
    Jstar = JW.T @ np.linalg.inv(A)
    qdot = Jstar @ v
    if null_space is not None:
        q0 = np.array(null_space, dtype=float) * (winv > 0)
        qdot += q0 - Jstar @ (J @ q0)
    return tuple(float(x) for x in qdot)  # type: ignore[return-value]


def limit_avoidance(model: Planar3R, q: Sequence[float], gain_rad_s: float) -> tuple[float, ...]:
    """The self-motion away from the joint limits (ours; the redundancy resolution of
    Liegeois 1977): -gain * (q - mid) / half-range per joint, rad/s."""
    return tuple(
        -gain_rad_s * (v - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
        for v, (lo, hi) in zip(q, model.joint_limits, strict=True)
    )


#: the task-space PID (ours): 4 /s, 2 /s^2, 0; the integral term clamped to 10 mm/s
TASK_GAINS = PidGains(4.0, 2.0, 0.0, integral_limit=0.01)


@dataclass(frozen=True, slots=True)
class CascadeSettings:
    """The task-space loop's settings (all ours: the report gives no values). Task gains
    are per second (kp), per second^2 (ki), 1 (kd), on the error in m (and L * rad);
    ``max_speed_m_s`` is eq. (5)'s d_max on the task command; joints within
    ``limit_margin_rad`` of a limit and driven outward are locked.
    ``path_feedforward`` adds the path's own velocity to the task PID's output (ours: Fig. 6
    is not legible on this point; without it the integral clamp leaves a lag of
    (speed - integral_limit) / kp behind the moving via point).
    ``null_space_gain_rad_s`` (ours): without a target orientation the arm is redundant and
    the report's 2-row law lets it drift into its joint limits (on the emulator, one of
    the 10 targets of ``python -m bench planar3-control`` stayed 7.8 mm short with joints 1
    and 2 on their limits); its self-motion is then driven away from them
    (``limit_avoidance``); 0 is the report's law."""

    task_gains: PidGains = TASK_GAINS
    max_speed_m_s: float = 0.1
    orientation_length_m: float = 0.1
    limit_margin_rad: float = math.radians(2.0)
    velocity_window_s: float = 0.04
    path_feedforward: bool = True
    null_space_gain_rad_s: float = 0.5


class CascadeController:
    """Fig. 6: linear path -> task PID -> eq. (4)-(5) -> joint velocity PID with friction
    feedforward -> torques. ``update(t, dt, q)`` with t the time since the start (s), dt the
    step (s) and q the joint angles (rad) returns the joint torques (N*m)."""

    def __init__(
        self,
        model: Planar3R,
        path: LinearPath,
        *,
        control_phi: bool,
        settings: CascadeSettings | None = None,
        velocity: JointVelocityController | None = None,
    ) -> None:
        self.model = model
        self.path = path
        self.control_phi = control_phi
        self.settings = settings if settings is not None else CascadeSettings()
        self.velocity = velocity if velocity is not None else JointVelocityController(model)
        self.estimator = VelocityEstimator(self.settings.velocity_window_s)
        n = 3 if control_phi else 2
        self.task_pid = PidBank((self.settings.task_gains,) * n)
        self.qdot_ref: tuple[float, ...] = (0.0, 0.0, 0.0)
        self.qdot: tuple[float, ...] = (0.0, 0.0, 0.0)
        self.error: tuple[float, ...] = (0.0,) * n

    def task_error(self, t: float, q: Sequence[float]) -> tuple[float, ...]:
        """Path point minus pose: (dx, dy) m, and L * dphi with the orientation."""
        ref = self.path.at(t)
        x, y, phi = pose(self.model, q)
        err = [ref[0] - x, ref[1] - y]
        if self.control_phi:
            err.append(self.settings.orientation_length_m * (ref[2] - phi))
        return tuple(err)

    def update(self, t: float, dt: float, q: Sequence[float]) -> tuple[float, ...]:
        s = self.settings
        self.qdot = self.estimator.update(t, q)
        self.error = self.task_error(t, q)
        ff = None
        if s.path_feedforward:
            vx, vy, vphi = self.path.velocity(t)
            ff = (vx, vy, s.orientation_length_m * vphi)[: len(self.error)]
        u = self.task_pid.update(self.error, dt, ff)
        L = s.orientation_length_m if self.control_phi else None
        locked = [False, False, False]
        null = None
        if not self.control_phi and s.null_space_gain_rad_s > 0:
            null = limit_avoidance(self.model, q, s.null_space_gain_rad_s)
        qdot_ref = dls_velocity(
            self.model, q, u, orientation_length_m=L, max_speed_m_s=s.max_speed_m_s,
            null_space=null,
        )  # fmt: skip
        for _ in range(3):  # joint limits: lock a joint at its limit driven outward
            newly = False
            for i, (qi, v, (lo, hi)) in enumerate(
                zip(q, qdot_ref, self.model.joint_limits, strict=True)
            ):
                if not locked[i] and (
                    (qi >= hi - s.limit_margin_rad and v > 0)
                    or (qi <= lo + s.limit_margin_rad and v < 0)
                ):
                    locked[i] = newly = True
            if not newly:
                break
            qdot_ref = dls_velocity(
                self.model, q, u, orientation_length_m=L, max_speed_m_s=s.max_speed_m_s,
                locked=locked, null_space=null,
            )  # fmt: skip
        self.qdot_ref = qdot_ref
        return self.velocity.update(qdot_ref, self.qdot, dt)
