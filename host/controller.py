"""The control loop's pure core: ``cycle(counts, now) -> volts`` (docs/design.md, the host
row of the data flow; the SPBS paper, section 4: counts, kinematics, collision, force mapping).

One cycle: unwrap the 16-bit counts, counts to joint coordinates, forward kinematics to the
tip, a filtered tip velocity, the scene's force at the tip, the joint torques of that force
(the device's static map, e.g. tau = J^-T (r x F) for SPBS, eq (39)), a direction-preserving
torque limit (all joints scaled by one factor so that no motor exceeds its limit, default
100 mNm per motor), torques to currents to amplifier volts. No I/O and no clock: the adapter
passes ``now``.

Safety: if anything non-finite comes out of the kinematics or the scene, or forward
kinematics has no valid solution, the cycle commands zero and says why (``last_fault``);
it never raises on the hot path.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from devices.base import CountUnwrapper, DeviceError, DeviceModel

NAN = float("nan")
ZERO_VOLTS = (0.0, 0.0, 0.0, 0.0)
#: cut-off of the first-order filter on the finite-difference tip velocity
DEFAULT_VELOCITY_CUTOFF_HZ = 100.0


class SceneLike:
    """What the controller needs of a scene (``host.rendering.scene.Scene``)."""

    name: str
    dim: int

    def force(self, x: tuple, v: tuple, dt: float) -> tuple: ...  # pragma: no cover


def limit_torques(tau: Sequence[float], limits: Sequence[float]) -> tuple[tuple[float, ...], float]:
    """Scale every joint by the same factor so that |tau_i| <= limit_i for all i (keeps the
    direction of the torque vector, hence of the rendered force). Returns (torques, factor);
    factor 1 means no clamping."""
    scale = 1.0
    for t, lim in zip(tau, limits, strict=False):
        a = abs(t)
        if a * scale > lim:
            scale = lim / a
    if scale == 1.0:
        return tuple(tau), 1.0
    return tuple(t * scale for t in tau), scale


class Controller:
    """The haptic loop's pure core for one device and one scene."""

    def __init__(
        self,
        device: DeviceModel,
        scene: SceneLike,
        *,
        torque_limits: Sequence[float] | None = None,
        velocity_cutoff_hz: float = DEFAULT_VELOCITY_CUTOFF_HZ,
        record: Callable[[tuple], object] | None = None,
    ) -> None:
        self.device = device
        self.scene = scene
        self.n_joints = device.n_joints
        self.position_dim = getattr(device, "position_dim", None) or device.task_dim
        if scene.dim != self.position_dim:
            raise DeviceError(
                f"scene {scene.name!r} is {scene.dim}-D but device {device.name!r} moves its "
                f"tip in {self.position_dim}-D"
            )
        self.torque_limits = tuple(
            torque_limits if torque_limits is not None else device.motor_torque_limits_as_joint()
        )
        if len(self.torque_limits) != self.n_joints or not all(
            math.isfinite(x) and x > 0 for x in self.torque_limits
        ):
            raise DeviceError(f"torque limits must be {self.n_joints} positive numbers")
        self.velocity_cutoff_hz = velocity_cutoff_hz
        self._velocity_tau_s = 1.0 / (2.0 * math.pi * velocity_cutoff_hz)
        self._record = record
        self._unwrapper = CountUnwrapper(4)
        self._volts_of = device.joint_torques_to_volts
        self._pad = (0.0,) * (4 - self.n_joints)
        extra = device.task_dim - self.position_dim  # e.g. the twin pantograph's moment
        self._force_pad = (0.0,) * extra if extra else None
        self.reset()

    def reset(self) -> None:
        """Forget the motion history (call before a new run)."""
        self._prev_tip: tuple[float, ...] | None = None
        self._prev_t: float | None = None
        self.velocity: tuple[float, ...] = (0.0,) * self.position_dim
        self.q: tuple[float, ...] = (NAN,) * self.n_joints
        self.tip: tuple[float, ...] = (NAN,) * self.position_dim
        self.force: tuple[float, ...] = (0.0,) * self.position_dim
        self.torques: tuple[float, ...] = (0.0,) * self.n_joints
        self.clamped = False
        self.cycles = 0
        self.clamped_cycles = 0
        self.max_force_n = 0.0
        self.max_torques = [0.0] * self.n_joints
        self.last_fault: str | None = None
        self.faulted_cycles = 0

    def cycle(self, counts: Sequence[int], now: float, rtt_us: float = NAN) -> tuple[float, ...]:
        """One haptic cycle: raw 16-bit counts (4 channels) at time ``now`` (s) -> the four
        amplifier input voltages to send."""
        self.cycles += 1
        device = self.device
        total = self._unwrapper.update(counts)
        try:
            q = device.counts_to_joints(total)
            tip_full = device.tip(q)
        except DeviceError as exc:
            return self._zero(f"forward kinematics: {exc}", total, now, rtt_us)
        pdim = self.position_dim
        tip = tip_full if self._force_pad is None else tuple(tip_full[:pdim])
        prev_t = self._prev_t
        dt = 0.0 if prev_t is None else now - prev_t
        if dt > 0.0:
            a = dt / (dt + self._velocity_tau_s)  # first-order low-pass of the difference
            old = zip(self.velocity, tip, self._prev_tip, strict=True)
            self.velocity = tuple([v + a * ((x - p) / dt - v) for v, x, p in old])
        self._prev_tip = tip
        self._prev_t = now
        force = self.scene.force(tip, self.velocity, dt)
        if len(force) != pdim:
            return self._zero(f"scene returned {len(force)} components", total, now, rtt_us)
        full_force = force if self._force_pad is None else (*force, *self._force_pad)
        try:
            tau = device.joint_torques(q, full_force)
        except DeviceError as exc:
            return self._zero(f"force mapping: {exc}", total, now, rtt_us)
        tau, scale = limit_torques(tau, self.torque_limits)
        volts = self._volts_of(tau)
        if not math.isfinite(sum(volts) + sum(force)):
            return self._zero("non-finite force or torque", total, now, rtt_us)
        self.q, self.tip, self.force, self.torques = q, tip, force, tau
        self.clamped = scale < 1.0
        if self.clamped:
            self.clamped_cycles += 1
        self.last_fault = None
        fmag = math.hypot(*force)
        if fmag > self.max_force_n:
            self.max_force_n = fmag
        mt = self.max_torques
        for i, t in enumerate(tau):
            if abs(t) > mt[i]:
                mt[i] = abs(t)
        if self._record is not None:
            self._record(self._row(now, total, q, tip, force, tau, rtt_us))
        return (*volts, *self._pad)

    def _zero(self, why: str, total, now: float, rtt_us: float) -> tuple[float, ...]:
        self.last_fault = why
        self.faulted_cycles += 1
        self.force = (0.0,) * self.position_dim
        self.torques = (0.0,) * self.n_joints
        self.clamped = False
        if self._record is not None:
            self._record(self._row(now, total, self.q, self.tip, self.force, self.torques, rtt_us))
        return ZERO_VOLTS

    def _row(self, now, total, q, tip, force, tau, rtt_us) -> tuple:
        nan = NAN
        q4 = (*q, nan, nan, nan, nan)[:4]
        tip3 = (*tip, 0.0, 0.0, 0.0)[:3]
        f3 = (*force, 0.0, 0.0, 0.0)[:3]
        t4 = (*tau, nan, nan, nan, nan)[:4]
        return (now, *total, *q4, *tip3, *f3, *t4, rtt_us)
