"""Drive the planar-robot report's 3R arm with its controllers (``host.control.planar3``):

- ``goto(device, x, y, phi)``: the Jacobian-based cascade of Fig. 6 moves the tip along a
  straight line to (x, y) m, at orientation phi (rad; None leaves it free), until the task
  error stays within the tolerance for ``hold_s``; then, as in the report's final version
  (section III.D, Fig. 11), the controller is switched off (zero torques) and the final
  error is measured after ``settle_s``. The report reached 1.55 +- 0.73 mm (0.4-2.9 mm) over
  10 targets, switching off below 5 mm.
- ``velocity_test(device)``: the experiment of section III.C / Fig. 10: each motor in turn
  commanded from 0 to 5 deg/s by its velocity PID with the friction feedforward (Fig. 4),
  the others held at 0 deg/s, and its steady-state velocity error (the report: at most
  0.5347, 0.1895 and 0.431 deg/s for motors 1, 2, 3).

Both take an open ``HapticDevice`` and run the loop through ``step(torques=...)``; they send
zero torques when they end, however they end. Ctrl-C (SIGINT) stops them: the result says
``interrupted``.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from devices.planar3 import Planar3R
from host.control.planar3 import (
    CascadeController,
    CascadeSettings,
    JointVelocityController,
    LinearPath,
    VelocityEstimator,
    plan_target,
    pose,
    wrap_angle,
)
from protocol.codes import FaultCode
from protocol.errors import ConfigurationError
from runtime.aio import stop_on_signals

ZERO = (0.0, 0.0, 0.0)


def planar3_model(device: Any, what: str = "goto") -> Planar3R:
    """The device's model if it is the planar-robot report's arm, else ConfigurationError."""
    model = device.model
    if not isinstance(model, Planar3R):
        raise ConfigurationError(
            f"{what} drives the planar-robot report's 3R arm (device planar3); "
            f"this device is {model.name!r}"
        )
    return model


@contextlib.contextmanager
def _sigint_flag():
    """A flag set by SIGINT/SIGTERM while the block runs (the default handler outside)."""
    flag = asyncio.Event()
    with stop_on_signals(flag.set):
        yield flag


class _Clock:
    """Time since the procedure started, and the step since the last controller update."""

    def __init__(self, t0: float, control_rate_hz: float | None) -> None:
        if control_rate_hz is not None and not (
            math.isfinite(control_rate_hz) and control_rate_hz > 0
        ):
            raise ConfigurationError(f"control rate must be positive, got {control_rate_hz}")
        self.t0 = t0
        self.period = 0.0 if control_rate_hz is None else 1.0 / control_rate_hz
        self.last: float | None = None

    def due(self, t_abs: float) -> tuple[float, float] | None:
        """(t, dt) when the controller should update at ``t_abs``, else None (hold)."""
        t = t_abs - self.t0
        if self.last is None:
            self.last = t
            return None
        dt = t - self.last
        if dt <= 0 or dt < self.period:
            return None
        self.last = t
        return t, dt


class _BoxWatch:
    """Polls the box's latched fault every ``period_s`` of run time (the 8-byte sample has
    no status field). A box whose watchdog tripped though the host kept stepping (an
    emulator descheduled on a busy machine for longer than its timeout) holds its outputs
    at zero until the fault is cleared: the arm stops while the controller integrates on.
    ``cleared`` clears such a fault (zeros first, ``HapticDevice.clear_fault``) and says
    so; the caller starts over."""

    def __init__(self, device: Any, period_s: float = 0.1) -> None:
        self.device = device
        self.enabled = device.box is not None
        self.period_s = period_s
        self.next_s = -math.inf
        self.faults: list[dict[str, Any]] = []

    async def cleared(self, t: float) -> bool:
        if not self.enabled or t < self.next_s:
            return False
        self.next_s = t + self.period_s
        status = await self.device.status()
        if status.fault is None:
            return False
        try:
            code = FaultCode(status.fault.code).name
        except ValueError:
            code = str(status.fault.code)
        self.faults.append({"code": code, "cause": status.fault.cause, "t_s": t})  # t: run time
        await self.device.clear_fault()
        return True


async def _coast(device, settle_s: float, stop: asyncio.Event):
    """Zero torques for ``settle_s`` (the controller switched off); the last state."""
    state = await device.step(torques=ZERO)
    t_end = state.t + settle_s
    while state.t < t_end and not stop.is_set():
        state = await device.step(torques=ZERO)
    return state


@dataclass
class GotoResult:
    """What ``goto`` did. Positions m, angles rad, times s."""

    target: tuple[float, float, float | None]
    start: tuple[float, float, float]
    final: tuple[float, float, float]
    #: ||(x, y) - target|| after the controller was switched off and ``settle_s``
    position_error_m: float
    #: |phi - target phi| wrapped, or None when phi was left free
    orientation_error_rad: float | None
    #: the error within the tolerance for ``hold_s`` before the timeout
    reached: bool
    #: from the start to the controller being switched off
    time_s: float
    path_duration_s: float
    cycles: int
    interrupted: bool = False
    #: the largest distance from the path's current point while moving
    max_tracking_error_m: float = 0.0
    tolerance_m: float = 0.0
    tolerance_rad: float = 0.0
    #: faults the box latched meanwhile (its outputs then zero): each was cleared and the
    #: move started over from where the arm was
    box_faults: list[dict[str, Any]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.reached and not self.interrupted

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ok"] = self.ok
        d["position_error_mm"] = self.position_error_m * 1e3
        d["orientation_error_deg"] = (
            None if self.orientation_error_rad is None else math.degrees(self.orientation_error_rad)
        )
        return d


async def goto(
    device: Any,
    x: float,
    y: float,
    phi: float | None = None,
    *,
    speed_m_s: float = 0.05,
    angular_speed_rad_s: float = math.radians(30.0),
    tolerance_m: float = 1e-3,
    tolerance_rad: float = math.radians(1.0),
    hold_s: float = 0.1,
    settle_s: float = 0.2,
    timeout_s: float | None = None,
    settings: CascadeSettings | None = None,
    velocity: JointVelocityController | None = None,
    control_rate_hz: float | None = None,
    null_space: bool = True,
    handle_signals: bool = True,
) -> GotoResult:
    """Move the tip of the planar3 arm on ``device`` (open) to (x, y) m, the end effector at
    orientation ``phi`` = q1 + q2 + q3 (rad; None: free, and the redundant arm's
    self-motion drives it away from its joint limits unless ``null_space`` is False, the
    report's law), along a straight line at ``speed_m_s`` (Fig. 6). Refused
    (ConfigurationError) on another device and for a target or a straight path out of
    reach. ``timeout_s`` (default: the path's duration + 10 s)
    bounds the attempt; ``control_rate_hz`` updates the controller at that rate (the
    report's loop ran at 40 Hz) instead of at every sample. The box is left at zero torque."""
    model = planar3_model(device)
    positive = {
        "tolerance_m": tolerance_m,
        "tolerance_rad": tolerance_rad,
        "speed_m_s": speed_m_s,
        "angular_speed_rad_s": angular_speed_rad_s,
    }
    for name, value in positive.items():
        if not (math.isfinite(value) and value > 0):
            raise ConfigurationError(f"{name} must be a positive number, got {value}")
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ConfigurationError(f"target must be finite, got ({x}, {y})")
    x, y = float(x), float(y)
    if not null_space:
        settings = replace(settings or CascadeSettings(), null_space_gain_rad_s=0.0)

    def plan(q: Sequence[float]) -> CascadeController:
        start = pose(model, q)
        goal_phi = plan_target(model, q, x, y, phi)
        control_phi = goal_phi is not None
        path = LinearPath(
            start,
            (x, y, goal_phi if goal_phi is not None else start[2]),
            speed_m_s,
            angular_speed_rad_s,
        )
        return CascadeController(
            model, path, control_phi=control_phi, settings=settings, velocity=velocity
        )

    state = await device.read()
    start = pose(model, state.q)
    ctrl = plan(state.q)
    path_duration_s = ctrl.path.duration_s
    if timeout_s is None:
        timeout_s = path_duration_s + 10.0
    t_start = state.t
    clock = _Clock(state.t, control_rate_hz)
    watch = _BoxWatch(device)
    tau: tuple[float, ...] = ZERO
    in_tol_since: float | None = None
    reached = False
    cycles = 0
    max_track = 0.0
    flag_ctx = _sigint_flag() if handle_signals else contextlib.nullcontext(asyncio.Event())
    with flag_ctx as stop:
        try:
            while not stop.is_set() and state.t - t_start < timeout_s:
                if await watch.cleared(state.t - t_start):  # outputs zeroed: start over
                    if velocity is not None:
                        velocity.reset()
                    ctrl = plan(state.q)
                    clock = _Clock(state.t, control_rate_hz)
                    tau, in_tol_since = ZERO, None
                due = clock.due(state.t)
                if due is not None:
                    t, dt = due
                    tau = ctrl.update(t, dt, state.q)
                    e = ctrl.error
                    pos_err = math.hypot(e[0], e[1])
                    if t < ctrl.path.duration_s:
                        max_track = max(max_track, pos_err)
                    else:  # at the goal: within the tolerance for hold_s?
                        ok = pos_err <= tolerance_m and (
                            not ctrl.control_phi
                            or abs(e[2]) / ctrl.settings.orientation_length_m <= tolerance_rad
                        )
                        if not ok:
                            in_tol_since = None
                        elif in_tol_since is None:
                            in_tol_since = t
                        if in_tol_since is not None and t - in_tol_since >= hold_s:
                            reached = True
                            break
                state = await device.step(torques=tau)
                cycles += 1
            switched_off_s = state.t - t_start
            state = await _coast(device, settle_s, stop)
        finally:
            with contextlib.suppress(Exception):
                await device.step(torques=ZERO)
    final = pose(model, state.q)
    return GotoResult(
        target=(x, y, phi),
        start=start,
        final=final,
        position_error_m=math.hypot(final[0] - x, final[1] - y),
        orientation_error_rad=None if phi is None else abs(wrap_angle(final[2] - phi)),
        reached=reached,
        time_s=switched_off_s,
        path_duration_s=path_duration_s,
        cycles=cycles,
        interrupted=stop.is_set(),
        max_tracking_error_m=max_track,
        tolerance_m=tolerance_m,
        tolerance_rad=tolerance_rad,
        box_faults=watch.faults,
    )


# ---- the velocity-loop experiment (section III.C) ------------------------------------------


@dataclass
class MotorVelocityResult:
    """One motor's run: velocities rad/s, times s. ``max_error`` is the largest
    |velocity - target| over the steady window, the velocity differenced over
    ``measure_window_s`` (the report's metric); ``mean_error`` the slope of the angle fitted
    over the window minus the target (free of the encoder's quantum)."""

    motor: int
    target_rad_s: float
    max_error_rad_s: float
    mean_error_rad_s: float
    rms_error_rad_s: float
    #: first time the measured velocity came within 10 % of the target
    rise_time_s: float | None
    #: largest velocity of the other motors over the steady window (held at 0)
    others_max_rad_s: float
    samples: int

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("target", "max_error", "mean_error", "rms_error", "others_max"):
            d[f"{k}_deg_s"] = math.degrees(d[f"{k}_rad_s"])
        return d


@dataclass
class VelocityTestResult:
    motors: list[MotorVelocityResult] = field(default_factory=list)
    duration_s: float = 0.0
    steady_s: float = 0.0
    measure_window_s: float = 0.0
    feedforward: bool = True
    control_rate_hz: float | None = None
    interrupted: bool = False
    #: faults the box latched meanwhile; the motor's run was started again
    box_faults: list[dict[str, Any]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.interrupted

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["motors"] = [m.as_dict() for m in self.motors]
        d["ok"] = self.ok
        return d


async def velocity_test(
    device: Any,
    velocity_rad_s: float = math.radians(5.0),
    *,
    motors: Sequence[int] = (0, 1, 2),
    duration_s: float = 4.0,
    steady_s: float = 2.0,
    measure_window_s: float = 0.1,
    rest_s: float = 0.5,
    velocity: JointVelocityController | None = None,
    feedforward: bool = True,
    control_rate_hz: float | None = None,
    handle_signals: bool = True,
) -> VelocityTestResult:
    """Section III.C: each motor in ``motors`` in turn steps from 0 to ``velocity_rad_s``
    (> 0; toward the farther of its joint limits, the sign in the result) for
    ``duration_s`` under Fig. 4's controller (the others held at 0 rad/s), then rests
    ``rest_s`` at zero torque; its error is measured over the last ``steady_s``. The
    controller's own velocity estimate uses its 40 ms window (``VelocityEstimator``)."""
    model = planar3_model(device, "the velocity test")
    if not (0 < steady_s <= duration_s and math.isfinite(duration_s)):
        raise ConfigurationError("need 0 < steady_s <= duration_s")
    if not (math.isfinite(velocity_rad_s) and velocity_rad_s > 0):
        raise ConfigurationError(f"test velocity must be positive, got {velocity_rad_s}")
    for m in motors:
        if m not in (0, 1, 2):
            raise ConfigurationError(f"motor index must be 0, 1 or 2, got {m}")
    result = VelocityTestResult(
        duration_s=duration_s,
        steady_s=steady_s,
        measure_window_s=measure_window_s,
        feedforward=feedforward,
        control_rate_hz=control_rate_hz,
    )
    watch = _BoxWatch(device)
    flag_ctx = _sigint_flag() if handle_signals else contextlib.nullcontext(asyncio.Event())
    with flag_ctx as stop:
        try:
            for motor in motors:
                for _ in range(3):  # a run the box's fault cut short is run again
                    if stop.is_set():
                        break
                    ctrl = velocity if velocity is not None else JointVelocityController(model)
                    ctrl.feedforward = feedforward
                    ctrl.reset()
                    run = _MotorRun(model, motor, velocity_rad_s, duration_s, steady_s,
                                    measure_window_s)  # fmt: skip
                    done = await run.go(device, ctrl, control_rate_hz, watch, stop)
                    await _coast(device, rest_s, stop)
                    if done:
                        if (found := run.result()) is not None:
                            result.motors.append(found)
                        break
        finally:
            with contextlib.suppress(Exception):
                await device.step(torques=ZERO)
    result.interrupted = stop.is_set()
    result.box_faults = watch.faults
    return result


class _MotorRun:
    """One motor of ``velocity_test``: the run and its figures."""

    def __init__(self, model, motor, speed, duration_s, steady_s, measure_window_s) -> None:
        self.model, self.motor, self.speed = model, motor, speed
        self.duration_s, self.steady_s = duration_s, steady_s
        self.measure_window_s = measure_window_s
        self.ts: list[float] = []
        self.qs: list[float] = []
        self.vs: list[float] = []
        self.others: list[float] = []
        self.rise: float | None = None
        self.v_test = speed

    async def go(self, device, ctrl, control_rate_hz, watch: _BoxWatch, stop) -> bool:
        """Run it; False if the box latched a fault meanwhile (cleared: run it again)."""
        motor = self.motor
        est = VelocityEstimator()
        meas = VelocityEstimator(self.measure_window_s)
        state = await device.read()
        lo, hi = self.model.joint_limits[motor]  # toward the farther limit
        farther_up = hi - state.q[motor] >= state.q[motor] - lo
        v_test = self.v_test = self.speed if farther_up else -self.speed
        ref = tuple(v_test if j == motor else 0.0 for j in range(3))
        clock = _Clock(state.t, control_rate_hz)
        watch.next_s = -math.inf  # this run's time starts at 0
        tau = ZERO
        while not stop.is_set():
            if await watch.cleared(state.t - clock.t0):
                return False
            due = clock.due(state.t)
            if due is not None:
                t, dt = due
                if t >= self.duration_s:
                    break
                tau = ctrl.update(ref, est.update(t, state.q), dt)
            t_now = state.t - clock.t0
            v = meas.update(t_now, state.q)
            if (
                self.rise is None
                and t_now > self.measure_window_s
                and abs(v[motor] - v_test) <= 0.1 * self.speed
            ):
                self.rise = t_now
            if t_now >= self.duration_s - self.steady_s:
                self.ts.append(t_now)
                self.qs.append(state.q[motor])
                self.vs.append(v[motor])
                self.others.append(max(abs(v[j]) for j in range(3) if j != motor))
            state = await device.step(torques=tau)
        return True

    def result(self) -> MotorVelocityResult | None:
        if len(self.ts) < 3:
            return None
        ts = np.array(self.ts)
        slope = float(np.polyfit(ts - ts[0], np.array(self.qs), 1)[0])
        err = np.array(self.vs) - self.v_test
        return MotorVelocityResult(
            motor=self.motor,
            target_rad_s=self.v_test,
            max_error_rad_s=float(np.max(np.abs(err))),
            mean_error_rad_s=slope - self.v_test,
            rms_error_rad_s=float(np.sqrt(np.mean(err**2))),
            rise_time_s=self.rise,
            others_max_rad_s=float(max(self.others)),
            samples=len(self.ts),
        )
