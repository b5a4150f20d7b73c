"""The per-joint plant (``--plant simple``): joint dynamics driven by the motors and the
operator's hand, with the host's device model as the mechanism's kinematics. The default plant
is the multibody one (``multibody``); this one serves a device family without a multibody
model (docs/design.md, "The emulated device's physics").

Model, per joint j (SI; rad or m, N*m or N, joint side of any transmission):

    m_j qdd_j = tau_motor_j + tau_hand_j - b_j qd_j - c_j tanh(qd_j / v_j) + tau_stop_j

- ``tau_motor`` comes from the amplifiers' currents through
  ``DeviceModel.currents_to_joint_torques`` (the board does that; the plant takes joint
  torques);
- ``tau_hand = J_tip^T F``, F = K (x_target - x) + D (v_target - v) saturated at the hand's
  maximum force, with the device's own tip and tip Jacobian; an operator without a target
  that pushes with a pure force (``Operator.hand_force``, the ``force`` operator) gives F
  itself, saturated the same way (no stiffness or damping then in the implicit part);
- friction is viscous plus Coulomb smoothed by tanh near zero velocity;
- ``tau_stop`` is a stiff spring-damper beyond each joint limit (damped only while moving into
  the stop, so it never pulls the joint back in).

Simplifications (documented, deliberate): each joint has its own constant inertia (no coupled,
configuration-dependent mass matrix); no gravity (the SPBS's ball support and the planar
devices carry it; HIPHAD's gravity torques are not emulated); the hand holds the tip position
only, so motions that do not move the tip (the SPBS handle's roll about its own axis, the
planar 3R's null space) are resisted only by friction and the stops.

Integration: fixed sub-steps of ``step_s`` on a grid anchored at the start time, the remainder
carried to the next ``advance``, so the trajectory does not depend on how often ``advance`` is
called. Each sub-step is linearly implicit (semi-implicit) Euler: the stiff, dissipative parts
(stop spring and damper, viscous and linearised Coulomb friction, the diagonal of the hand's
J^T K J and J^T D J) are taken at the end of the step, the rest explicitly, then
q += h qd_new. This is stable for any stiffness at the sub-step and never creates energy from
friction or stops. The tip and Jacobian are recomputed every ``kinematics_period_s`` and the
tip is linearised in between (error ~ curvature x (1 ms of motion)^2). A gap longer than
``max_catch_up_s`` is not simulated in full: the plant freezes for the excess and the operator's
clock jumps with wall time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from operator import mul, sub

import numpy as np

from das_emulator.plant.base import OperatedPlant, finite_joints, saturation
from das_emulator.plant.operator import Operator
from das_emulator.plant.params import PlantParams
from devices.base import DeviceError, DeviceModel
from protocol.errors import ConfigurationError

#: tolerance when counting whole sub-steps in an interval (fraction of a step)
_STEP_EPSILON = 1.0e-9
#: what a failed kinematics evaluation may raise (outside the solvable workspace)
_KINEMATICS_ERRORS = (DeviceError, ArithmeticError, ValueError)


class Plant(OperatedPlant):
    """The device's mechanism and the operator's hand, advanced with an explicit clock (the
    clock and the operator: ``OperatedPlant``)."""

    __slots__ = (
        "_coulomb",
        "_coulomb_velocity",
        "_d_diag",
        "_d_hand",
        "_dt",
        "_hi",
        "_inertia",
        "_jac",
        "_jac_t",
        "_joint_consts",
        "_k_diag",
        "_k_hand",
        "_kin_countdown",
        "_kin_every",
        "_lo",
        "_max_catch_up_steps",
        "_q",
        "_q_ref",
        "_qd",
        "_steps",
        "_stop_d",
        "_stop_k",
        "_tip_ref",
        "_viscous",
        "_zeros",
    )

    def __init__(
        self,
        device: DeviceModel,
        params: PlantParams,
        operator: Operator | None = None,
        *,
        initial_joints: Sequence[float] | None = None,
        initial_velocities: Sequence[float] | None = None,
        start_s: float | None = None,
    ) -> None:
        self._init_operated(device, params, operator)
        n = self._n
        q0 = device.home() if initial_joints is None else initial_joints
        self._q = finite_joints(q0, n, "initial joints")
        qd0 = (0.0,) * n if initial_velocities is None else initial_velocities
        self._qd = finite_joints(qd0, n, "initial velocities")
        self._inertia = [j.inertia for j in params.joints]
        self._viscous = [j.viscous for j in params.joints]
        self._coulomb = [j.coulomb for j in params.joints]
        self._coulomb_velocity = [j.coulomb_velocity for j in params.joints]
        self._lo = [lo for lo, _ in device.joint_limits]
        self._hi = [hi for _, hi in device.joint_limits]
        self._stop_k = [params.stops.stiffness(m) for m in self._inertia]
        self._stop_d = [params.stops.damping(m) for m in self._inertia]
        self._joint_consts = tuple(
            zip(
                self._inertia,
                self._viscous,
                self._coulomb,
                self._coulomb_velocity,
                self._lo,
                self._hi,
                self._stop_k,
                self._stop_d,
                strict=True,
            )
        )
        self._zeros = (0.0,) * n
        hand = params.hand
        self._k_hand = list(hand.stiffness)
        self._d_hand = list(hand.damping)
        integ = params.integration
        self._dt = integ.step_s
        self._kin_every = max(1, round(integ.kinematics_period_s / integ.step_s))
        self._kin_countdown = 0
        self._max_catch_up_steps = max(1, int(integ.max_catch_up_s / integ.step_s))
        self._tip_ref: list[float] = []
        self._q_ref: list[float] = []
        self._jac: list[list[float]] = []
        self._jac_t: list[list[float]] = []
        self._k_diag: list[float] = []
        self._d_diag: list[float] = []
        if not self._refresh_kinematics():
            raise ConfigurationError(f"the start configuration {tuple(self._q)} has no valid tip")
        self.operator.start(tuple(self._tip_ref))
        self._steps = 0
        if start_s is not None:
            self.start(start_s)

    # ---- clock ------------------------------------------------------------------------------

    def _restart(self) -> None:
        self._steps = 0

    @property
    def elapsed_s(self) -> float:
        """Seconds since start, on the sub-step grid (the frozen ones included)."""
        return self._steps * self._dt

    @property
    def step_s(self) -> float:
        return self._dt

    def _run_to(self, elapsed_s: float) -> int:
        due = math.floor(elapsed_s / self._dt + _STEP_EPSILON) - self._steps
        if not due > 0:  # also NaN
            return 0
        if due > self._max_catch_up_steps:
            skip = due - self._max_catch_up_steps
            self._steps += skip
            self._froze(skip * self._dt)
            due = self._max_catch_up_steps
        for _ in range(due):
            self._step()
        return due

    # ---- state ------------------------------------------------------------------------------

    @property
    def joint_positions(self) -> tuple[float, ...]:
        return tuple(self._q)

    @property
    def joint_velocities(self) -> tuple[float, ...]:
        return tuple(self._qd)

    def tip(self) -> tuple[float, ...]:
        """The tip now (m), from the device's forward kinematics (last valid if it fails)."""
        try:
            return tuple(self.device.tip(self._q))
        except _KINEMATICS_ERRORS:
            return self._linear_tip()

    def kinetic_energy_j(self) -> float:
        return 0.5 * sum(m * v * v for m, v in zip(self._inertia, self._qd, strict=True))

    def stop_energy_j(self) -> float:
        """Potential energy stored in the joint-limit springs."""
        e = 0.0
        for q, lo, hi, k in zip(self._q, self._lo, self._hi, self._stop_k, strict=True):
            pen = q - hi if q > hi else (lo - q if q < lo else 0.0)
            e += 0.5 * k * pen * pen
        return e

    def energy_j(self) -> float:
        """Mechanical energy of the mechanism (kinetic + stops), without the hand."""
        return self.kinetic_energy_j() + self.stop_energy_j()

    def counters(self) -> dict[str, float]:
        """Steps taken, steps coarser than the file's (never: this plant keeps its step and
        freezes instead), seconds not simulated, and the step (s)."""
        return {
            "steps": self._steps,
            "coarse_steps": 0,
            "skipped_s": self.skipped_s,
            "step_s": self._dt,
        }

    # ---- integration ------------------------------------------------------------------------

    def _refresh_kinematics(self) -> bool:
        q = self._q
        try:
            tip_list = list(self.device.tip(q))
            jac = self.device.tip_jacobian(q)
            rows = np.asarray(jac, dtype=float).tolist()
        except _KINEMATICS_ERRORS:
            return False
        # one sum is non-finite if any entry is (NaN and inf propagate)
        if not math.isfinite(sum(tip_list) + sum(map(sum, rows))):
            return False
        self._tip_ref = tip_list
        self._jac = rows
        self._jac_t = [list(col) for col in zip(*rows, strict=True)]
        self._k_diag = [
            sum(k * c * c for k, c in zip(self._k_hand, col, strict=True)) for col in self._jac_t
        ]
        self._d_diag = [
            sum(d * c * c for d, c in zip(self._d_hand, col, strict=True)) for col in self._jac_t
        ]
        self._q_ref = list(q)
        return True

    def _linear_tip(self) -> tuple[float, ...]:
        dq = [a - b for a, b in zip(self._q, self._q_ref, strict=True)]
        return tuple(
            x + sum(jij * d for jij, d in zip(row, dq, strict=True))
            for x, row in zip(self._tip_ref, self._jac, strict=True)
        )

    def _step(self) -> None:
        h = self._dt
        n = self._n
        q, qd = self._q, self._qd
        target, push = self._hand_input(self._operator_time((self._steps + 1) * h))
        if target is not None:
            tau_hand, k_diag, d_diag = self._hand(target, h)
        elif push is not None:
            tau_hand = self._push(push)
            k_diag = d_diag = self._zeros
        else:
            tau_hand = k_diag = d_diag = self._zeros
        tau_motor = self._tau_motor
        hh = h * h
        for j in range(n):
            m, b, c, v_c, lo, hi, k_stop, d_stop = self._joint_consts[j]
            v = qd[j]
            x = q[j]
            f = tau_motor[j] + tau_hand[j] - b * v
            d_eff = b + d_diag[j]
            k_eff = k_diag[j]
            if c > 0.0:
                th = math.tanh(v / v_c)
                f -= c * th
                d_eff += c / v_c * (1.0 - th * th)
            if x > hi:
                f -= k_stop * (x - hi)
                k_eff += k_stop
                if v > 0.0:
                    f -= d_stop * v
                    d_eff += d_stop
            elif x < lo:
                f += k_stop * (lo - x)
                k_eff += k_stop
                if v < 0.0:
                    f -= d_stop * v
                    d_eff += d_stop
            elif x + h * v > hi or x + h * v < lo:
                # entering a stop within this step: its damper acts over the whole step, which
                # dissipates more than the spring stores at the entry (energy-safe whenever
                # damping_ratio >= omega h / 4), and never pulls
                f -= d_stop * v
                d_eff += d_stop
            v_new = v + h * (f - h * k_eff * v) / (m + h * d_eff + hh * k_eff)
            qd[j] = v_new
            q[j] = x + h * v_new
        self._steps += 1

    def _tick_kinematics(self) -> None:
        """Recompute the tip and its Jacobian every ``kinematics_period_s`` of hand steps."""
        self._kin_countdown -= 1
        if self._kin_countdown <= 0:
            self._refresh_kinematics()  # keeps the last valid values on failure
            self._kin_countdown = self._kin_every

    def _hand(self, target: Sequence[float], h: float):
        """The hand's joint torques J^T F and the diagonals of its joint stiffness and
        damping (J^T K J, J^T D J), for the implicit part of the step."""
        self._tick_kinematics()
        qd = self._qd
        dq = list(map(sub, self._q, self._q_ref))
        prev = self._target_prev
        force = []
        norm2 = 0.0
        for row, x0, xt, k, d, i in zip(
            self._jac,
            self._tip_ref,
            target,
            self._k_hand,
            self._d_hand,
            range(self._task_dim),
            strict=True,
        ):
            x = x0 + sum(map(mul, row, dq))
            v = sum(map(mul, row, qd))
            vt = 0.0 if prev is None else (xt - prev[i]) / h
            f = k * (xt - x) + d * (vt - v)
            force.append(f)
            norm2 += f * f
        k_diag, d_diag = self._k_diag, self._d_diag
        scale = saturation(norm2, self._max_force)
        if scale < 1.0:
            force = [f * scale for f in force]
            k_diag = [k * scale for k in k_diag]
            d_diag = [d * scale for d in d_diag]
        self._hand_force = force
        self._target_prev = target
        return [sum(map(mul, col, force)) for col in self._jac_t], k_diag, d_diag

    def _push(self, force: Sequence[float]) -> list[float]:
        """The joint torques J^T F of a pure hand force (one value per task axis), saturated
        at the hand's maximum force: no stiffness or damping for the implicit part."""
        self._tick_kinematics()
        f = [float(x) for x in force]
        scale = saturation(sum(x * x for x in f), self._max_force)
        if scale < 1.0:
            f = [x * scale for x in f]
        self._hand_force = f
        return [sum(map(mul, col, f)) for col in self._jac_t]
