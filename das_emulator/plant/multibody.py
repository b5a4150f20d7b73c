"""The emulated mechanism as a multibody simulation in MuJoCo (docs/design.md, "Data flow").

The device is the MJCF model of ``das_emulator.plant.models`` (built from its parameter file,
never from the host's kinematics): links with their masses and inertias, closed chains as
equality constraints, gravity where the device carries it, each motor's rotor inertia as its
joint's armature, viscous and Coulomb joint friction, joint stops as limit constraints.

Per time step, on the joints' dofs:

    M(q) qdd + c(q, qd) = tau_motor + J_tip^T F_hand + constraint, friction and limit forces

- ``tau_motor`` comes from the amplifiers' currents (the board maps them to joint torques);
- ``F_hand = K (x_target - x) + D (v_target - v)``, saturated at the hand's maximum force,
  with x and v the ``tip`` site's position (and, for an ``rz`` task axis, its angle) and
  velocity as MuJoCo computes them; it is applied at the site (``mj_applyFT``). An operator
  without a target that pushes with a pure force (``Operator.hand_force``, the ``force``
  operator) has that force applied the same way, saturated at the same maximum.

Integration: MuJoCo's ``implicitfast`` integrator at the fixed ``[plant.integration] step_s``,
on a grid anchored at the start time, the remainder carried to the next ``advance`` (so the
trajectory does not depend on how often ``advance`` is called). A gap longer than
``max_catch_up_s`` is not simulated in full: the plant freezes for the excess (``skipped_s``)
and the operator's clock jumps with wall time. With ``keep_up=True`` (the box's server) the
plant watches its own cost: when simulating the last interval took more than ``LOAD_LIMIT``
of its length it doubles its step (up to ``MAX_STEP_S``) and counts every step so taken in
``coarse_steps``; it returns to the file's step when it has room again. It never freezes
silently.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import mujoco
import numpy as np

from das_emulator.plant.base import OperatedPlant, finite_joints, saturation
from das_emulator.plant.closure import Loops, assemble
from das_emulator.plant.mjcf import MultibodySpec
from das_emulator.plant.operator import Operator
from das_emulator.plant.params import PlantParams
from devices.base import DeviceModel
from protocol.errors import ConfigurationError

#: tolerance when counting whole steps in an interval (fraction of a step)
_STEP_EPSILON = 1.0e-9
#: with keep_up: the fraction of wall time the plant may take before it coarsens its step
LOAD_LIMIT = 0.5
#: the coarsest step it takes when it cannot keep up (s)
MAX_STEP_S = 1.0e-3
_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class MultibodyPlant(OperatedPlant):
    """The device's mechanism (a MuJoCo model) and the operator's hand, advanced with an
    explicit clock (the clock and the operator: ``OperatedPlant``). Same interface as the
    per-joint ``Plant``."""

    def __init__(
        self,
        device: DeviceModel,
        params: PlantParams,
        operator: Operator | None = None,
        *,
        spec: MultibodySpec | None = None,
        initial_joints: Sequence[float] | None = None,
        initial_velocities: Sequence[float] | None = None,
        start_s: float | None = None,
        keep_up: bool = False,
    ) -> None:
        from das_emulator.plant.models import build_spec

        self._init_operated(device, params, operator)
        n = self._n
        self.spec = spec if spec is not None else build_spec(device, params)
        if len(self.spec.task_axes) != device.task_dim:
            raise ConfigurationError(
                f"the multibody model of {device.name!r} has {len(self.spec.task_axes)} task "
                f"axes, the device {device.task_dim}"
            )
        try:
            self.model = mujoco.MjModel.from_xml_string(self.spec.xml)
        except ValueError as exc:
            raise ConfigurationError(
                f"the MJCF model of {device.name!r} is invalid: {exc}"
            ) from None
        self.data = mujoco.MjData(self.model)
        m, d = self.model, self.data
        self.loops = Loops.of(m, n)
        self._tip_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip")
        if self._tip_site < 0:
            raise ConfigurationError(f"the MJCF model of {device.name!r} has no site 'tip'")
        self._tip_body = int(m.site_bodyid[self._tip_site])
        guess = {}
        for name, value in self.spec.assembly_guess.items():
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0:
                raise ConfigurationError(f"assembly guess names no joint {name!r}")
            guess[int(m.jnt_qposadr[j])] = float(value)
        #: qpos address -> value of the assembly mode (``closure.assemble``'s guess)
        self.assembly_guess = guess
        q0 = finite_joints(
            device.home() if initial_joints is None else initial_joints, n, "initial joints"
        )
        home = [float(x) for x in device.home()]
        assemble(m, d, self.loops, home, guess=guess)
        #: qpos of the assembled home (where ``assemble`` paths start from)
        self.home_qpos = d.qpos.copy()
        if q0 != home:  # along a path from home: the same assembly mode
            assemble(m, d, self.loops, q0, steps=50)
        if initial_velocities is not None:
            self._set_actuated_velocities(
                finite_joints(initial_velocities, n, "initial velocities")
            )
        self._act_q = self.loops.actuated_qpos
        self._act_d = self.loops.actuated_dof
        self._qfrc_motor = np.zeros(m.nv)
        hand = params.hand
        self._k_hand = np.array(hand.stiffness, dtype=float)
        self._d_hand = np.array(hand.damping, dtype=float)
        self._axes = self.spec.task_axes
        self._base_dt = float(m.opt.timestep)
        self._max_catch_up_s = params.integration.max_catch_up_s
        self._keep_up = keep_up
        self._time = 0.0  # plant time since start (s), on the step grid
        self.steps = 0
        self.coarse_steps = 0
        self._vel6 = np.zeros(6)
        self._force3 = np.zeros(3)
        self._torque3 = np.zeros(3)
        self.operator.start(self.tip())
        if start_s is not None:
            self.start(start_s)

    def _set_actuated_velocities(self, qd: Sequence[float]) -> None:
        """Actuated velocities, the passive ones following the closure."""
        m, d, loops = self.model, self.data, self.loops
        dq = np.zeros(m.nv)
        dq[loops.actuated_dof] = qd
        if loops.site_pairs:
            mujoco.mj_forward(m, d)
            c = loops.jacobian(m, d)
            dq[loops.passive_dof] = (
                -np.linalg.pinv(c[:, loops.passive_dof]) @ c[:, loops.actuated_dof] @ np.asarray(qd)
            )
        d.qvel[:] = dq
        mujoco.mj_forward(m, d)

    # ---- clock ------------------------------------------------------------------------------

    def _restart(self) -> None:
        self._time = 0.0

    @property
    def elapsed_s(self) -> float:
        """Seconds since start, on the step grid (the frozen ones included)."""
        return self._time

    @property
    def step_s(self) -> float:
        return float(self.model.opt.timestep)

    def _run_to(self, elapsed_s: float) -> int:
        span = elapsed_s - self._time
        if not span > 0.0:
            return 0
        if span > self._max_catch_up_s:
            skip = span - self._max_catch_up_s
            self._time += skip
            self._froze(skip)
            span = self._max_catch_up_s
        dt = float(self.model.opt.timestep)
        due = math.floor(span / dt + _STEP_EPSILON)
        if due <= 0:
            return 0
        began = time.perf_counter() if self._keep_up else 0.0
        self._run(due, dt)
        if self._keep_up:
            self._adapt(time.perf_counter() - began, due * dt)
        return due

    def _adapt(self, cost_s: float, simulated_s: float) -> None:
        opt = self.model.opt
        if cost_s > LOAD_LIMIT * simulated_s and opt.timestep < MAX_STEP_S:
            opt.timestep = min(opt.timestep * 2.0, MAX_STEP_S)
        elif cost_s < 0.25 * LOAD_LIMIT * simulated_s and opt.timestep > self._base_dt * 1.5:
            opt.timestep = max(opt.timestep / 2.0, self._base_dt)

    def _run(self, due: int, dt: float) -> None:
        m, d = self.model, self.data
        coarse = dt > self._base_dt * 1.5
        t = self._time
        hand_input, operator_time = self._hand_input, self._operator_time
        for _ in range(due):
            t += dt
            target, push = hand_input(operator_time(t))
            d.qfrc_applied[:] = self._qfrc_motor
            if target is not None:
                self._apply_hand(target, dt)
            elif push is not None:
                self._apply_force(push)
            mujoco.mj_step(m, d)
        self._time = t
        self.steps += due
        if coarse:
            self.coarse_steps += due

    # ---- the hand ---------------------------------------------------------------------------

    def _task_state(self) -> tuple[list[float], list[float]]:
        """The tip's task coordinates and their rates, from MuJoCo's site."""
        m, d = self.model, self.data
        s = self._tip_site
        vel = self._vel6
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, s, vel, 0)
        pos = d.site_xpos[s]
        x, v = [], []
        for axis in self._axes:
            if axis == "rz":
                mat = d.site_xmat[s]
                x.append(math.atan2(mat[3], mat[0]))
                v.append(float(vel[2]))
            else:
                i = _AXIS_INDEX[axis]
                x.append(float(pos[i]))
                v.append(float(vel[3 + i]))
        return x, v

    def _apply_hand(self, target: Sequence[float], h: float) -> None:
        x, v = self._task_state()
        prev = self._target_prev
        force = []
        for i, axis in enumerate(self._axes):
            err = target[i] - x[i]
            if axis == "rz":
                err = _wrap(err)
            vt = 0.0 if prev is None else (target[i] - prev[i]) / h
            if axis == "rz" and prev is not None:
                vt = _wrap(target[i] - prev[i]) / h
            force.append(self._k_hand[i] * err + self._d_hand[i] * (vt - v[i]))
        self._apply_force(force)
        self._target_prev = target

    def _apply_force(self, force: Sequence[float]) -> None:
        """The hand's force (one value per task axis: the spring's, or a pure force) at the
        tip site, saturated (direction kept) at the hand's maximum force; it is what
        ``hand_force`` reports."""
        norm2 = 0.0
        for f in force:
            norm2 += f * f
        scale = saturation(norm2, self._max_force)
        if scale < 1.0:
            force = [f * scale for f in force]
        f3, t3 = self._force3, self._torque3
        f3[:] = 0.0
        t3[:] = 0.0
        for fi, axis in zip(force, self._axes, strict=True):
            if axis == "rz":
                t3[2] = fi
            else:
                f3[_AXIS_INDEX[axis]] = fi
        d = self.data
        mujoco.mj_applyFT(
            self.model, d, f3, t3, d.site_xpos[self._tip_site], self._tip_body, d.qfrc_applied
        )
        self._hand_force = tuple(force)

    # ---- inputs -----------------------------------------------------------------------------

    def _torques_changed(self) -> None:
        self._qfrc_motor[self._act_d] = self._tau_motor

    # ---- state ------------------------------------------------------------------------------

    @property
    def joint_positions(self) -> tuple[float, ...]:
        """The actuated joints (what the encoders measure)."""
        return tuple(self.data.qpos[self._act_q].tolist())

    @property
    def joint_velocities(self) -> tuple[float, ...]:
        return tuple(self.data.qvel[self._act_d].tolist())

    def tip(self) -> tuple[float, ...]:
        """The tip's task coordinates now (m; rad for an rz axis), MuJoCo's site."""
        mujoco.mj_kinematics(self.model, self.data)
        return tuple(self._task_state()[0])

    def task_inertia(self) -> np.ndarray:
        """The tip's task-space inertia now (kg; kg*m^2 for an rz axis), the loops held
        closed: Lambda = (J P J^T)^-1 with P = M^-1 - M^-1 C^T (C M^-1 C^T)^+ C M^-1, M the
        joint-space inertia (armature included), C the loops' Jacobian, J the tip's."""
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        m_inv = np.linalg.inv(full)
        c = self.loops.jacobian(m, d)
        if c.shape[0]:
            cm = c @ m_inv
            m_inv = m_inv - cm.T @ np.linalg.pinv(cm @ c.T) @ cm
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, self._tip_site)
        rows = [jr[2] if axis == "rz" else jp[_AXIS_INDEX[axis]] for axis in self._axes]
        j = np.vstack(rows)
        return np.linalg.inv(j @ m_inv @ j.T)

    def closure_error_m(self) -> float:
        """The largest loop-closure error now (m)."""
        mujoco.mj_kinematics(self.model, self.data)
        return self.loops.max_error_m(self.data)

    def kinetic_energy_j(self) -> float:
        mujoco.mj_energyVel(self.model, self.data)
        return float(self.data.energy[1])

    def energy_j(self) -> float:
        """Kinetic plus gravitational (and spring) potential energy (J), without the hand."""
        mujoco.mj_energyPos(self.model, self.data)
        mujoco.mj_energyVel(self.model, self.data)
        return float(self.data.energy[0] + self.data.energy[1])

    def counters(self) -> dict[str, float]:
        """Steps taken, steps taken coarser than the file's step, and seconds not
        simulated (frozen) since start."""
        return {
            "steps": self.steps,
            "coarse_steps": self.coarse_steps,
            "skipped_s": self.skipped_s,
            "step_s": self.step_s,
        }
