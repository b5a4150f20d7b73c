"""A box and the device on it, opened from Python: ``host.connect(...)`` returns a
``HapticDevice`` to use as ``async with``. Entering greets the box, checks that it drives the
same device, claims it, configures the packet sizes and clears a latched fault through the
no-step rule; leaving, whatever ends the block (return, exception, cancellation, Ctrl-C),
sends zero commands and releases the box. In between:

- ``await dev.run(scene, duration_s=...)``: the framework owns the loop (stability guard,
  torque limit, statistics, recording), as ``python -m host run`` does;
- ``await dev.step(force)``: the user owns the loop, one command and one sample per call
  (the ``dhdSetForce`` / ``getPosition`` habit); ``await dev.read()`` steps with zero force.

Between calls the box is idle: its watchdog latches after 20 ms without commands, and the next
``run`` or ``step`` clears that fault first (zero commands, then ``clear_fault``). A loop the
user owns must therefore call ``step`` at least every 20 ms while it renders.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import threading
import time
from pathlib import Path
from typing import Any

from devices import DEFAULT_DEVICE, DeviceModel, load_device
from devices.base import DeviceError
from host.controller import Controller, gravity_compensation_for
from host.drivers import Driver, make_driver
from host.link import DEFAULT_MAX_CONSECUTIVE_LOSSES, DEFAULT_RESEND_TIMEOUT_S, LockStepCore
from host.management_client import ManagementClient
from host.pacing import Pacer, check_rate, wait_for_gap_s
from host.rendering.scene import as_scene
from host.results import DeviceState, Outcome, RunResult
from host.telemetry import LoopSnapshot
from protocol.codes import ErrorCode, FaultCode, SampleStatus
from protocol.errors import (
    ConfigurationError,
    HapticError,
    HapticTimeoutError,
    LinkLostError,
    RemoteError,
)
from protocol.layouts import CONTROL_BASE_SIZE, SAMPLE_BASE_SIZE, control_layout, sample_layout
from protocol.management import MODE_LOCKSTEP, HelloReply, Status, normalise_secret
from runtime.realtime import (
    check_realtime_allowed,
    check_realtime_priority,
    quiet_gc,
    realtime_priority,
    spinning_refusal,
)

#: cycles run with zero force before the stability guard judges the scene at the measured rate
STABILITY_CHECK_AFTER_CYCLES = 500
#: a pause between two ``step`` calls longer than this checks the box for a latched fault
STEP_PAUSE_CHECK_S = 0.015
RAW_HINT = "for a box without a management channel use raw mode (--raw, or raw=True)"


class DeviceMismatchError(HapticError):
    """The box drives another device than the one the host was given."""

    code = ErrorCode.BAD_VALUE


def parse_das(text: str, what: str = "das") -> tuple[str, int]:
    """``"HOST:PORT"`` -> (host, port), with a message naming ``what`` was wrong."""
    if not isinstance(text, str):
        raise ConfigurationError(f"{what} wants 'HOST:PORT', got {text!r}")
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise ConfigurationError(
            f"{what} wants HOST:PORT, got {text!r} (for example 127.0.0.1:5005)"
        )
    try:
        number = int(port)
    except ValueError:
        raise ConfigurationError(f"{what} port {port!r} is not a number") from None
    check_port(number, f"{what} port")
    return host.strip("[]"), number


def check_port(number: Any, what: str) -> int:
    """A port number 1..65535, or a ConfigurationError naming ``what``."""
    if isinstance(number, bool) or not isinstance(number, int) or not 0 < number < 65536:
        raise ConfigurationError(f"{what} {number!r} is not between 1 and 65535")
    return number


def _positive_seconds(value: Any, what: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{what} must be a number of seconds, got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise ConfigurationError(f"{what} must be a positive number of seconds, got {value!r}")
    return x


def device_label(model: DeviceModel) -> str:
    """The name a box knows the device by: its parameter file's ``name``."""
    return str(model.params.get("name") or model.name)


def resolve_device(device: str | Path | DeviceModel) -> DeviceModel:
    """A device name, a TOML parameter file or a built ``DeviceModel``."""
    if isinstance(device, DeviceModel):
        return device
    if isinstance(device, (str, Path)):
        return load_device(device)
    raise ConfigurationError(
        f"device must be a name, a .toml path or a DeviceModel, got {type(device).__name__}"
    )


class HapticDevice:
    """One box and its device; see the module docstring. Built by ``host.connect``."""

    def __init__(
        self,
        das: str,
        *,
        device: str | Path | DeviceModel = DEFAULT_DEVICE,
        transport: str = "udp",
        driver: str | Driver = "asyncio",
        rx_bytes: int = SAMPLE_BASE_SIZE,
        tx_bytes: int = CONTROL_BASE_SIZE,
        raw: bool = False,
        mgmt_port: int | None = None,
        torque_limit_nm: float | None = None,
        connect_timeout_s: float = 1.0,
        resend_timeout_s: float = DEFAULT_RESEND_TIMEOUT_S,
        max_consecutive_losses: int = DEFAULT_MAX_CONSECUTIVE_LOSSES,
        check_device: bool = True,
        secret: bytes | str | None = None,
        web: bool | int | str | None = None,
        gravity_compensation: bool | None = None,
    ) -> None:
        self.host, self.port = parse_das(das)
        self.mgmt_port = self.port + 1 if mgmt_port is None else check_port(mgmt_port, "mgmt_port")
        if transport not in ("udp", "tcp"):
            raise ConfigurationError(f"transport must be udp or tcp, got {transport!r}")
        self.transport = transport
        self.driver_name = driver
        try:
            self.rx = sample_layout(rx_bytes)
            self.tx = control_layout(tx_bytes)
        except HapticError as exc:
            raise ConfigurationError(str(exc)) from None
        self.raw = bool(raw)
        self.connect_timeout_s = _positive_seconds(connect_timeout_s, "connect_timeout_s")
        self.resend_timeout_s = _positive_seconds(resend_timeout_s, "resend_timeout_s")
        if not (isinstance(max_consecutive_losses, int) and max_consecutive_losses > 0):
            raise ConfigurationError("max_consecutive_losses must be a positive whole number")
        self.max_consecutive_losses = max_consecutive_losses
        self.check_device = check_device
        #: the box's shared secret (bytes or str, surrounding whitespace stripped): a claim
        #: then carries the MAC of the box's nonce; None for a box without one
        self._secret = None if secret is None else normalise_secret(secret, "secret")
        if self._secret is not None and self.raw:
            raise ConfigurationError("a secret needs the management channel: raw mode never claims")
        self.model = resolve_device(device)
        if gravity_compensation not in (None, True, False):
            raise ConfigurationError(
                f"gravity_compensation must be True, False or None, got {gravity_compensation!r}"
            )
        try:  # None: on for a device that carries its weight (HIPHAD)
            self.gravity_compensation = gravity_compensation_for(self.model, gravity_compensation)
        except DeviceError as exc:
            raise ConfigurationError(str(exc)) from None
        self.torque_limits = self._torque_limits(torque_limit_nm)
        #: per motor (N*m, motor side): the device's, or ``torque_limit_nm`` for every motor
        self.motor_torque_limits = tuple(
            float(torque_limit_nm) if torque_limit_nm is not None else a.torque_limit_nm
            for a in self.model.actuators
        )
        self.joint_units = tuple(
            "N" if e.metres_per_turn is not None else "N*m" for e in self.model.encoders
        )
        if isinstance(driver, str):
            self._driver: Driver = make_driver(driver, transport, self.host, self.port)
        elif isinstance(driver, Driver):  # a built driver: it must speak the transport
            if driver.kind != transport:
                raise ConfigurationError(
                    f"the driver given speaks {driver.kind}, but transport is {transport!r}"
                )
            self._driver = driver
            self.driver_name = type(driver).__name__
        else:
            raise ConfigurationError(
                f"driver must be a name or a Driver, got {type(driver).__name__}"
            )
        self.box: ManagementClient | None = None
        self.hello: HelloReply | None = None
        #: faults seen since the device was opened, each ``{"source", "code", "cause"}``
        self.faults: list[dict[str, Any]] = []
        self._core: LockStepCore | None = None
        self._opened = False
        self._closed = False
        self._running = False
        self._stepping = False
        #: when this host last commanded the box (perf_counter s): a watchdog trip after it
        #: is the box doing its job while idle, not a fault of the run
        self._last_command_s: float | None = None
        self._last_exchange_s = 0.0
        self._t0: float | None = None
        self._stop: asyncio.Event | None = None
        self._run: _Run | None = None
        #: the live browser view (``host.web``), served while the device is open
        self._web_bind = None if web is None or web is False else _web_bind(web)
        self.web = None

    # ---- opening and closing ----------------------------------------------------------------

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    @property
    def device_name(self) -> str:
        return device_label(self.model)

    def _torque_limits(self, torque_limit_nm: float | None) -> tuple[float, ...] | None:
        """Joint-side limits for a per-motor limit in N*m (None: the device's own)."""
        if torque_limit_nm is None:
            return None
        try:
            x = float(torque_limit_nm)
        except (TypeError, ValueError):
            x = math.nan
        if not (math.isfinite(x) and x > 0):
            raise ConfigurationError(
                f"torque_limit_nm must be a positive number of N*m, got {torque_limit_nm!r}"
            )
        model = self.model
        return tuple(
            lim * x / act.torque_limit_nm
            for lim, act in zip(model.motor_torque_limits_as_joint(), model.actuators, strict=True)
        )

    async def __aenter__(self) -> HapticDevice:
        await self.open()
        return self

    async def __aexit__(self, *exc_info) -> None:
        await self.close()

    def __await__(self):
        """``dev = await host.connect(...)`` opens the device (close it with ``close()``)."""
        return self._open_and_return().__await__()

    async def _open_and_return(self) -> HapticDevice:
        await self.open()
        return self

    async def open(self) -> None:
        """Connect, greet, check the device, claim, configure, clear a latched fault."""
        if self._opened:
            return
        timeout = self.connect_timeout_s
        try:
            await self._driver.connect(timeout)
            self._core = LockStepCore(
                Controller(self.model, None, torque_limits=self.torque_limits),
                self.rx,
                self.tx,
                resend_timeout_s=self.resend_timeout_s,
                max_consecutive_losses=self.max_consecutive_losses,
                peer=f"the box at {self.address}",
                clock=time.perf_counter,
                resend=self.transport == "udp",
            )
            if not self.raw:
                self.box = await ManagementClient.connect(
                    self.host, self.mgmt_port, timeout_s=timeout, hint=RAW_HINT
                )
                self.hello = await self.box.hello("host")
                self._check_device(self.hello)
                await self.box.claim(data_port=self._driver.local_port, secret=self._secret)
                await self.box.configure(
                    rx_bytes=self.rx.size, tx_bytes=self.tx.size, mode=MODE_LOCKSTEP
                )
                await self._clear_latched_fault("before the run")
            if self._web_bind is not None:
                from host.web import WebView

                self.web = WebView(self, *self._web_bind).start()
        except BaseException:
            await self._teardown(send_zeros=False)
            raise
        self._opened = True

    @property
    def web_url(self) -> str | None:
        """The address of the live browser view while it is served (``web=``), else None."""
        return None if self.web is None else self.web.url

    def _check_device(self, hello: HelloReply) -> None:
        box_device = getattr(hello, "device", None)
        if not self.check_device or box_device is None:
            return
        if box_device != self.device_name:
            raise DeviceMismatchError(
                f"the box at {self.address} drives device {box_device!r} but the host was "
                f"given {self.device_name!r}: give the host the box's device (--device "
                f"{box_device}), or start the box with this one"
            )

    async def close(self) -> None:
        """Zero commands and release the box; idempotent, never raises."""
        if self._closed:
            return
        self._closed = True
        if self._stop is not None:
            self._stop.set()
        await self._teardown(send_zeros=True)

    async def _teardown(self, *, send_zeros: bool) -> None:
        driver, box, core = self._driver, self.box, self._core
        if send_zeros and core is not None:
            driver.send_final(core.stop_commands(time.perf_counter()))
            await asyncio.sleep(0.005)
        if box is not None:
            with contextlib.suppress(HapticError, OSError):
                if send_zeros:
                    # a watchdog that tripped while the box idled after our last command is
                    # ours to clear: leave the box as it was found (other faults stay latched)
                    status = await box.status()
                    if self._idle_watchdog(status):
                        await box.clear_fault()
                await box.release()
            await box.close()
            self.box = None
        with contextlib.suppress(OSError):
            await driver.close()
        if self.web is not None:  # after the zeros and the release: the view can wait
            await asyncio.to_thread(self.web.stop)
            self.web = None

    # ---- the box's state ----------------------------------------------------------------------

    async def status(self) -> Status:
        """The box's status (fault, currents, counters) over the management channel."""
        return await self._require_box("status").status()

    async def clear_fault(self) -> None:
        """Leave a latched fault without a torque step: zero commands first, then clear."""
        await self._clear_latched_fault("cleared on request")

    def _require_box(self, what: str) -> ManagementClient:
        if self.box is None:
            raise ConfigurationError(
                f"{what} needs the box's management channel (not available in raw mode or "
                "before the device is opened)"
            )
        return self.box

    async def _clear_latched_fault(self, when: str) -> None:
        box = self.box
        if box is None:
            return
        status = await box.status()
        if status.fault is None:
            return
        if not self._idle_watchdog(status):  # an idle box's watchdog is not a fault to report
            self.faults.append(_box_fault(status.fault, when))
        try:
            await box.clear_fault()
        except RemoteError as exc:
            if exc.code != ErrorCode.CANNOT_CLEAR:
                raise
            self._driver.send_final(self._core.stop_commands(time.perf_counter(), count=1))
            await asyncio.sleep(0.01)
            await box.clear_fault()

    def _idle_watchdog(self, status: Status) -> bool:
        """The box's latched fault is a watchdog trip that came after this host's last
        command: the box idling, not a failure (box and host clocks are compared by the time
        elapsed since each event, so they need not agree)."""
        fault, last = status.fault, self._last_command_s
        if fault is None or last is None or fault.code != FaultCode.WATCHDOG:
            return False
        return status.uptime_s - fault.at_s < time.perf_counter() - last

    def _check_open(self, what: str) -> LockStepCore:
        if not self._opened or self._closed or self._core is None:
            raise ConfigurationError(
                f"{what}() needs an open device: use 'async with host.connect(...) as dev'"
            )
        if self._running:
            raise ConfigurationError(f"{what}() while run() is in progress")
        return self._core

    # ---- the loop the framework owns ------------------------------------------------------------

    async def run(
        self,
        scene: Any = "wall",
        *,
        duration_s: float | None = None,
        record: str | Path | None = None,
        overwrite: bool = False,
        stability: str = "refuse",
        handle_signals: bool = True,
        rate_hz: float | None = None,
        controller: str = "direct",
        teleop: Any = None,
        realtime_priority: int | None = None,
    ) -> RunResult:
        """Run the haptic loop over ``scene`` until ``duration_s`` is over, ``stop()`` is
        called, or (with ``handle_signals``) Ctrl-C / SIGTERM. ``scene``: a ``Scene``, an
        ``Effect``, a list of effects, a scene name or TOML path, or a callable
        ``force(x, v, dt)``. The stability guard runs the loop with zero force for its first
        cycles, judges the scene at the loop's rate (the set ``rate_hz`` if there is one and
        the loop keeps up with it, else the measured rate), and then renders it
        (``stability`` "warn": render anyway and warn). ``record``: a ``.csv`` or ``.npz``
        file written at the end (an existing file only with ``overwrite``). Failures of the
        box or the link come back as the result's ``outcome`` and ``error``; a bug in a scene
        re-raises after the box has been sent zeros.

        ``rate_hz``: a fixed-rate servo (``host.pacing``): command k leaves at its deadline
        t0 + k / rate_hz (the loop sleeps until shortly before it, then spins to it). A cycle
        whose reply comes after the next deadline is an overrun; the loop then skips to the
        next deadline still in the future and never sends early to catch up. The result
        reports ``rate_set_hz``, ``overruns`` and the absolute ``period_error_us``
        percentiles, and a recording the signed ``period_error_us`` of every cycle. None (the
        default): free-running, each command leaves as soon as the previous reply has been
        computed.

        ``controller``: ``"direct"`` (the default) renders the scene's force at the tip;
        ``"impedance"``, ``"two-channel"`` and ``"four-channel"`` (a device with a hand-force
        observer and a dynamic model: the twin pantograph) shape the device to the target
        tool by interface control and render the scene on a virtual slave block, fed straight
        back or through Lawrence's teleoperation architecture (``host.control.teleop``), with
        gains, target and slave from the teleoperation file ``teleop`` (None: the shipped
        one, the planar-environment paper's values).

        ``realtime_priority``: run the loop's thread under Linux's SCHED_FIFO at this priority
        (1-99; ``runtime.realtime``) for the run, so that no normal thread, the kernel's
        included, takes its CPU between a reply and the next command; the policy it had is
        given back at the end. Refused (a ``RealtimeError``, before the run) where the system
        does not allow it (not root, no CAP_SYS_NICE, no rtprio limit) and with a driver that
        spins (busy-poll), which would take its core from everything else. None (the
        default): the normal policy."""
        core = self._check_open("run")
        rate_hz = check_rate(rate_hz)
        realtime = check_realtime_priority(realtime_priority)
        if realtime is not None and getattr(self._driver, "spins", False):
            raise spinning_refusal("realtime_priority", f"the {self.driver_name} driver")
        check_realtime_allowed(realtime)
        from host.control.teleop import check_controller, make_law

        check_controller(controller)
        if duration_s is not None:
            duration_s = _positive_seconds(duration_s, "duration_s")
        if stability not in ("refuse", "warn"):
            raise ConfigurationError(f"stability must be refuse or warn, got {stability!r}")
        dim = getattr(self.model, "position_dim", None) or self.model.task_dim
        built_scene = as_scene(scene, dim)
        try:
            law = make_law(controller, self.model, built_scene, teleop, rate_hz)
        except DeviceError as exc:
            raise ConfigurationError(str(exc)) from None
        recorder = None
        if record is not None:
            from host.recorder import Recorder

            recorder = Recorder(
                Path(record),
                metadata={
                    "device": self.device_name,
                    "scene": built_scene.name,
                    "controller": controller,
                    "transport": self.transport,
                    "rx_bytes": self.rx.size,
                    "tx_bytes": self.tx.size,
                    "rate_set_hz": "free-running" if rate_hz is None else f"{rate_hz:g}",
                    "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                },
                overwrite=overwrite,
            )
        self._running = True
        self._stepping = False
        try:
            run = _Run(
                self,
                core,
                built_scene,
                recorder,
                stability,
                rate_hz,
                law,
                realtime_priority=realtime,
            )
            return await run.go(duration_s, handle_signals)
        finally:
            self._running = False
            self._stop = None

    def stop(self) -> None:
        """End a run in progress (from a callback, another task or another thread's
        ``loop.call_soon_threadsafe``); it returns with outcome ``stopped``."""
        if self._stop is not None:
            self._stop.set()

    def set_scene(self, scene: Any) -> str:
        """Replace the scene of the run in progress without stopping it; safe to call from
        another thread (the live view's). ``scene`` is anything ``run`` takes; it goes
        through the same checks as a scene file and the stability guard at the rate the
        guard judged the running scene at. Refused: ConfigurationError with the reason, and
        the loop keeps its scene. The loop picks the new scene up at its next cycle (one
        reference swap). Returns the new scene's name."""
        run = self._run
        if run is None or not self._running:
            raise ConfigurationError("set_scene() needs a run in progress")
        dim = getattr(self.model, "position_dim", None) or self.model.task_dim
        return run.replace_scene(as_scene(scene, dim))

    def snapshot(self) -> LoopSnapshot:
        """The loop as the dashboard shows it (the run in progress, else the last one); safe
        to call from another thread."""
        run = self._run
        if run is None:
            return LoopSnapshot(transport=self.transport, device=self.device_name)
        return run.snapshot()

    # ---- the papers' procedures (each a module of host.procedures; the CLI calls the same) ------

    async def home(self, **options: Any):
        """HIPHAD homing (``host.procedures.homing.home``): each limb to both stops, the zero
        in the middle, held there; returns a ``HomingReport``."""
        from host.procedures.homing import home

        return await home(self, **options)

    async def calibrate_edges(self, **options: Any):
        """The Pantograph's edge calibration (``host.procedures.calibration.calibrate_edges``);
        returns an ``EdgeCalibration`` (offsets and their uncertainty in counts)."""
        from host.procedures.calibration import calibrate_edges

        return await calibrate_edges(self, **options)

    async def goto(self, x: float, y: float, phi: float | None = None, **options: Any):
        """The planar 3R to (x, y) m and, if given, orientation ``phi`` rad with the cascade
        task-space controller (``host.procedures.goto.goto``); returns a ``GotoResult``."""
        from host.procedures.goto import goto

        return await goto(self, x, y, phi, **options)

    async def velocity_test(self, velocity_rad_s: float | None = None, **options: Any):
        """The planar 3R's velocity-loop experiment (``host.procedures.goto.velocity_test``)."""
        from host.procedures.goto import velocity_test

        if velocity_rad_s is not None:
            options["velocity_rad_s"] = velocity_rad_s
        return await velocity_test(self, **options)

    async def wall_experiment(self, **options: Any):
        """The SPBS wall with the torque measured through the current monitors
        (``host.measured_torque.wall_experiment``): (RunResult, per-joint comparisons)."""
        from host.measured_torque import wall_experiment

        return await wall_experiment(self, **options)

    # ---- the loop the user owns ------------------------------------------------------------------

    async def step(
        self,
        force: Any = None,
        *,
        torques: Any = None,
    ) -> DeviceState:
        """Send the command for a Cartesian ``force`` (N) at the tip, or for joint ``torques``
        (N*m, or N for a prismatic joint), through the same torque limit and direction-keeping
        saturation as ``run``; return the state at the reply. Neither: zero force."""
        core = self._check_open("step")
        if force is not None and torques is not None:
            raise ConfigurationError("step() takes a force or joint torques, not both")
        driver = self._driver
        timeout = self.connect_timeout_s
        now = time.perf_counter()
        if not self._stepping or now - self._last_exchange_s > STEP_PAUSE_CHECK_S:
            if not self._stepping:
                core.new_run(
                    Controller(
                        self.model,
                        None,
                        torque_limits=self.torque_limits,
                        gravity_compensation=self.gravity_compensation,
                    )
                )
            await self._clear_latched_fault("before stepping")
            await driver.exchange(
                core, core.start(time.perf_counter()), first_reply_timeout_s=timeout
            )
            if self._t0 is None:
                self._t0 = core.controller.t
            self._stepping = True
        controller = core.controller
        if torques is not None:
            volts = controller.command_torques(tuple(float(x) for x in torques))
        else:
            zero = (0.0,) * controller.position_dim
            volts = controller.command_force(
                zero if force is None else tuple(float(x) for x in force)
            )
        await driver.exchange(
            core, core.command(volts, time.perf_counter()), first_reply_timeout_s=timeout
        )
        self._last_exchange_s = self._last_command_s = time.perf_counter()
        return self._state(core)

    async def read(self) -> DeviceState:
        """The latest state, commanding nothing new (a zero-force step)."""
        return await self.step()

    def _state(self, core: LockStepCore) -> DeviceState:
        c = core.controller
        box_fault = None
        if core.rx.has("status"):
            box_fault = bool(core.last_status & SampleStatus.FAULT)
        return DeviceState(
            t=c.t - (self._t0 if self._t0 is not None else c.t),
            counts=c.counts,
            q=tuple(c.q),
            tip=tuple(c.tip),
            velocity=tuple(c.velocity),
            force=tuple(c.force),
            torques=tuple(c.torques),
            clamped=c.clamped,
            rtt_us=c.rtt_us,
            box_fault=box_fault,
            fault=c.last_fault,
        )


class _Run:
    """One ``HapticDevice.run``: controller, recorder, stability guard, signals, result."""

    #: a fixed-rate run is judged at its set rate if its first cycles ran at this share of it
    GUARD_KEEPS_UP = 0.95

    def __init__(
        self,
        dev: HapticDevice,
        core: LockStepCore,
        scene,
        recorder,
        stability: str,
        rate_hz: float | None = None,
        law=None,
        *,
        realtime_priority: int | None = None,
    ):
        self.dev = dev
        #: the SCHED_FIFO priority of the loop's thread during the run (None: the normal policy)
        self.realtime_priority = realtime_priority
        #: the set rate of a fixed-rate run; None: free-running
        self.rate_hz = rate_hz
        self.core = core
        self.scene = scene
        self.recorder = recorder
        self.stability = stability
        self.controller = Controller(
            dev.model,
            scene,
            torque_limits=dev.torque_limits,
            record=recorder.append if recorder is not None else None,
            armed=False,
            gravity_compensation=dev.gravity_compensation,
            law=law,
        )
        self.faults: list[dict[str, Any]] = []
        self.warnings: list[str] = []
        self.refusal: str | None = None
        self.started_s: float | None = None
        self.duration_s: float | None = None
        #: the thread of the run's event loop (``snapshot`` never waits in it)
        self._loop_thread: int | None = None
        #: the rate the guard judged the scene at, and how it named it; None until then
        self.judged: tuple[float, str] | None = None
        #: bumped at every scene applied with ``set_scene``
        self.scene_version = 0
        self._scene_lock = threading.Lock()

    async def go(self, duration_s: float | None, handle_signals: bool) -> RunResult:
        dev, core = self.dev, self.core
        self.duration_s = duration_s
        self._loop_thread = threading.get_ident()
        loop = asyncio.get_running_loop()
        stop = dev._stop = asyncio.Event()
        dev._run = self
        signals: list[int] = []
        if handle_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                    loop.add_signal_handler(sig, stop.set)
                    signals.append(sig)
        error: HapticError | None = None
        interrupted = False
        gc_quiet = contextlib.ExitStack()
        before = len(dev.faults)
        try:
            # the collector's start-up pass first: once a latched fault is cleared, the
            # box's watchdog gives 20 ms until the first command
            gc_quiet.enter_context(quiet_gc())
            gc_quiet.enter_context(realtime_priority(self.realtime_priority))
            await dev._clear_latched_fault("before the run")
            self.faults.extend(dev.faults[before:])
            pacer = None if self.rate_hz is None else Pacer(self.rate_hz)
            core.new_run(self.controller, pacer=pacer)
            self.started_s = time.perf_counter()
            guard = asyncio.create_task(self._stability_guard(stop))
            recovery = asyncio.create_task(self._fault_recovery())
            try:
                await dev._driver.run(
                    core,
                    duration_s=duration_s,
                    stop=stop,
                    first_reply_timeout_s=dev.connect_timeout_s,
                )
            finally:
                guard.cancel()
                recovery.cancel()
                await asyncio.gather(guard, recovery, return_exceptions=True)
            interrupted = stop.is_set()
        except HapticError as exc:
            error = exc
        finally:
            # zeros first: the box's watchdog gives 20 ms after the last command
            dev._driver.send_final(core.stop_commands(time.perf_counter()))
            dev._last_command_s = time.perf_counter()
            gc_quiet.close()
            for sig in signals:
                loop.remove_signal_handler(sig)
            # the box's state at the end, before anything slow (the recording) can let its
            # watchdog trip: a fault latched now happened during the run
            end_fault = await self._end_fault()
            if self.recorder is not None:
                self.recorder.close()
        return await self._result(error, interrupted, end_fault)

    async def _end_fault(self):
        box = self.dev.box
        if box is None:
            return None
        try:
            status = await box.status()
        except (HapticError, OSError):
            return None
        return None if self.dev._idle_watchdog(status) else status.fault

    async def _fault_recovery(self) -> None:
        """A fault the box latched mid-run (its samples say FAULT: a watchdog trip while the
        link was cut, say): the core already commands zeros; once the box has had them, clear
        the fault over the management channel, and the loop renders again from the next
        sample (the no-step rule). A raw box leaves its fault on the zero commands alone."""
        core, box = self.core, self.dev.box
        if box is None:
            return
        while True:
            await asyncio.sleep(0.002)
            if not (core.box_faulted and core.fault_zero_commands):
                continue
            try:
                status = await box.status()
                if status.fault is not None:
                    await box.clear_fault()
                    self.faults.append(
                        _box_fault(status.fault, "latched during the run, cleared after zeros")
                    )
            except RemoteError as exc:
                if exc.code != ErrorCode.CANNOT_CLEAR:
                    return
                continue  # the box has not had a zero command yet: try again
            except (HapticError, OSError):
                return
            for _ in range(100):  # until a sample says the fault is gone (or 0.2 s)
                if not core.box_faulted:
                    break
                await asyncio.sleep(0.002)

    async def _stability_guard(self, stop: asyncio.Event) -> None:
        from host.rendering.stability import check_stability

        core = self.core
        while core.stats.cycles < STABILITY_CHECK_AFTER_CYCLES:
            await asyncio.sleep(0.01)
        rate, which = self._guard_rate(core.stats.rate_hz)
        law = self.controller.law
        if law is not None and callable(getattr(law, "slave_findings", None)):
            # the scene acts on the simulated slave, not on the device: judge its contacts
            # at the slave's step; the channels' gains are the controller's design
            problems = law.slave_findings(self.scene)
            if problems and self.stability == "refuse":
                self.refusal = f"scene refused for the virtual slave: {'; '.join(problems)}"
                stop.set()
                return
            self.warnings.extend(f"virtual slave: {p}" for p in problems)
            self.judged = (rate, which)
            self.controller.armed = True
            return
        with self._scene_lock:  # a scene applied meanwhile waits for the verdict
            findings = check_stability(self.scene, rate)
            self.warnings.extend(findings.notes)  # effects the guard could not judge
            if findings:
                text = "; ".join(str(f) for f in findings)
                if self.stability == "refuse":
                    self.refusal = f"scene refused at {which}: {text}"
                    stop.set()
                    return
                self.warnings.append(f"at {which}: {text}")
            self.judged = (rate, which)
            self.controller.armed = True

    def replace_scene(self, scene) -> str:
        """``HapticDevice.set_scene``: judge ``scene`` as the guard judged the running one,
        then swap it in (the controller reads its scene once per cycle)."""
        from host.rendering.stability import check_stability

        if self.controller.law is not None:
            raise ConfigurationError(
                f"scene not applied: the {self.controller.law.name} controller renders its "
                "scene on the virtual slave; start a new run for another scene"
            )
        with self._scene_lock:
            if self.judged is None:
                raise ConfigurationError(
                    "scene not applied: the stability guard is still measuring the loop rate "
                    f"(its first {STABILITY_CHECK_AFTER_CYCLES} cycles); apply it again then"
                )
            rate, which = self.judged
            findings = check_stability(scene, rate)
            if findings:
                text = "; ".join(str(f) for f in findings)
                if self.stability == "refuse":
                    raise ConfigurationError(f"scene {scene.name!r} refused at {which}: {text}")
                self.warnings.append(f"scene {scene.name!r} at {which}: {text}")
            self.warnings.extend(n for n in findings.notes if n not in self.warnings)
            reset = getattr(scene, "reset", None)
            if callable(reset):
                reset()
            self.scene = scene
            self.controller.scene = scene
            self.scene_version += 1
        return scene.name

    def _guard_rate(self, measured_hz: float) -> tuple[float, str]:
        """The rate the guard judges the scene at, and how its message names it: the set
        rate when there is one and the loop kept up with it over the first cycles (within
        ``GUARD_KEEPS_UP``), else the measured rate (a slower loop is the stricter case)."""
        rate_set = self.rate_hz
        if rate_set is None:
            return measured_hz, f"the measured rate of {measured_hz:.0f} Hz"
        if measured_hz >= self.GUARD_KEEPS_UP * rate_set:
            return rate_set, f"the configured rate of {rate_set:g} Hz"
        return measured_hz, (
            f"the measured rate of {measured_hz:.0f} Hz (the loop did not keep up with the "
            f"configured {rate_set:g} Hz)"
        )

    async def _result(self, error: HapticError | None, interrupted: bool, end_fault) -> RunResult:
        core, ctl, dev = self.core, self.controller, self.dev
        stats = core.stats
        outcome = Outcome.STOPPED if interrupted else Outcome.COMPLETED
        message: str | None = None
        if self.refusal is not None:
            outcome, message = Outcome.REFUSED, self.refusal
            self.warnings.append(self.refusal)
        elif error is not None:
            message = str(error)
            if isinstance(error, LinkLostError):
                outcome = Outcome.LINK_LOST
            elif not core.got_first_sample and isinstance(error, HapticTimeoutError):
                outcome = Outcome.NO_SAMPLES
            else:
                outcome = Outcome.FAILED
        if stats.cycles == 0 and outcome in (
            Outcome.COMPLETED,
            Outcome.STOPPED,
            Outcome.NO_SAMPLES,
        ):
            outcome = Outcome.NO_SAMPLES
            message = await self._no_sample_reason()
        if error is not None:
            kind = "link_lost" if outcome is Outcome.LINK_LOST else "error"
            self.faults.append({"source": "host", "code": kind, "cause": str(error)})
        if ctl.faulted_cycles:
            self.faults.append(
                {
                    "source": "host",
                    "code": "zero_command",
                    "cause": f"{ctl.faulted_cycles} cycles commanded zero: {ctl.last_fault}",
                }
            )
        if end_fault is not None:
            self.faults.append(_box_fault(end_fault, "latched at the end of the run"))
        if dev.box is None and core.box_fault_seen:
            self.faults.append(
                {"source": "box", "code": "FAULT", "cause": "the box reported a latched fault"}
            )
        dev.faults.extend(f for f in self.faults if f not in dev.faults)
        return RunResult(
            transport=dev.transport,
            rx_bytes=dev.rx.size,
            tx_bytes=dev.tx.size,
            cycles=stats.cycles,
            rate_hz=stats.rate_hz,
            rtt_us=stats.rtt().as_dict(),
            period_us=stats.period().as_dict(),
            lost=stats.lost,
            late=stats.late,
            duplicates=stats.duplicates,
            reordered=stats.reordered,
            resends=stats.resends,
            max_force_n=ctl.max_force_n,
            max_torque_nm=list(ctl.max_torques),
            rate_set_hz=core.rate_hz,
            overruns=core.overruns,
            period_error_us=stats.period_error().as_dict(),
            faults=self.faults,
            warnings=self.warnings,
            elapsed_s=stats.elapsed_s,
            error=message,
            outcome=outcome,
        )

    async def _no_sample_reason(self) -> str:
        dev, core = self.dev, self.core
        why = []
        if core.malformed:
            why.append(
                f"{core.malformed} replies were not {dev.rx.size} bytes long: the box sends "
                "other packet sizes (give the box's sizes with --rx-bytes/--tx-bytes)"
            )
        if dev.box is not None:
            with contextlib.suppress(HapticError, OSError):
                counters = (await dev.box.status()).counters
                if counters.get("foreign"):
                    why.append(
                        f"the box dropped {counters['foreign']} commands as foreign: another "
                        "host owns it"
                    )
                if counters.get("malformed"):
                    why.append(
                        f"the box dropped {counters['malformed']} commands of the wrong size: "
                        "it expects other packet sizes"
                    )
        if not why:
            why.append(
                "no reply to any command (is the box running, and is this its data port? a "
                "raw box may be owned by another host or expect other packet sizes)"
            )
        return f"no sample received from the box at {dev.address}: " + "; ".join(why)

    def snapshot(self) -> LoopSnapshot:
        """The loop's state now. At a fixed rate, called from another thread than the
        loop's (the dashboard's), it first waits (at most about a period) for the loop's
        idle gap just after a command left, so that computing it, and the frame the caller
        builds from it, do not hold the GIL across the loop's next deadline."""

        core, ctl, stats, dev = self.core, self.controller, self.core.stats, self.dev
        pacer = core.pacer
        if pacer is not None and dev._running and threading.get_ident() != self._loop_thread:
            wait = wait_for_gap_s(pacer, time.perf_counter())
            if 0.0 < wait <= 2.0 * pacer.period_s:
                time.sleep(wait)
        fault = self.refusal or ctl.last_fault
        if fault is None and core.box_fault_seen and core.last_status & SampleStatus.FAULT:
            fault = "box fault latched (outputs zero)"
        return LoopSnapshot(
            elapsed_s=(time.perf_counter() - self.started_s) if self.started_s else 0.0,
            duration_s=self.duration_s,
            cycles=stats.cycles,
            rate_hz=stats.live_rate_hz(),
            rtt_us=stats.rtt(live=True),
            period_us=stats.period(live=True),
            lost=stats.lost,
            late=stats.late,
            duplicates=stats.duplicates,
            reordered=stats.reordered,
            resends=stats.resends,
            rate_set_hz=core.rate_hz,
            overruns=core.overruns,
            period_error_us=stats.period_error(live=True),
            tip=tuple(ctl.tip),
            q=tuple(ctl.q),
            force=tuple(ctl.force),
            torques=tuple(ctl.torques),
            torque_limits=tuple(ctl.torque_limits),
            joint_units=dev.joint_units,
            motor_torque_limits=dev.motor_torque_limits,
            clamped=ctl.clamped,
            fault=fault,
            transport=dev.transport,
            device=dev.device_name,
            scene=self.scene.name,
            scene_version=self.scene_version,
            pose=tuple(ctl.pose),
            hand=tuple(ctl.hand),
            handle_velocity=tuple(ctl.handle_velocity),
            controller="direct" if ctl.law is None else ctl.law.name,
            slave=tuple(ctl.law.columns) if ctl.law is not None else (),
            objects=tuple(ctl.law.outlines()) if ctl.law is not None else (),
        )


def _web_bind(web: Any) -> tuple[str, int]:
    """``web=``: True (127.0.0.1 and the default port), a port (0: any free one) or
    ``"HOST:PORT"`` -> (host, port)."""
    from host.web import DEFAULT_WEB_PORT, WEB_HOST

    if web is True:
        return WEB_HOST, DEFAULT_WEB_PORT
    if isinstance(web, int) and not isinstance(web, bool):
        return WEB_HOST, 0 if web == 0 else check_port(web, "web port")
    if isinstance(web, str):
        if web.isdigit():
            return _web_bind(int(web))
        host, port = parse_das(web, "web") if not web.endswith(":0") else (web[:-2], 0)
        return host, port
    raise ConfigurationError(f"web wants True, a port or 'HOST:PORT', got {web!r}")


def _box_fault(fault, when: str) -> dict[str, Any]:
    return {
        "source": "box",
        "code": FaultCode(fault.code).name,
        "cause": f"{fault.cause} ({when})",
    }


def connect(
    das: str,
    *,
    device: str | Path | DeviceModel = DEFAULT_DEVICE,
    transport: str = "udp",
    driver: str | Driver = "asyncio",
    rx_bytes: int = SAMPLE_BASE_SIZE,
    tx_bytes: int = CONTROL_BASE_SIZE,
    raw: bool = False,
    mgmt_port: int | None = None,
    torque_limit_nm: float | None = None,
    connect_timeout_s: float = 1.0,
    **options: Any,
) -> HapticDevice:
    """A ``HapticDevice`` for the box at ``das`` ("HOST:PORT", its data port), opened by
    ``async with`` (or ``await``). ``device``: a name, a TOML path or a ``DeviceModel``;
    ``transport`` "udp" or "tcp"; ``driver`` "asyncio" or "busy-poll", a registered
    name, or a built ``Driver`` for this box; ``rx_bytes``/``tx_bytes`` the packet sizes;
    ``raw`` for a box without a management channel; ``mgmt_port`` default the data port +
    1; ``torque_limit_nm`` per motor (default the device's); ``connect_timeout_s`` for
    every answer while opening.
    Further options: ``resend_timeout_s``, ``max_consecutive_losses``, ``check_device``,
    ``secret``, ``gravity_compensation`` (add the device's gravity torques to the rendered
    force's torques; default: on for a device that carries its weight, HIPHAD), and
    ``web``: serve the live browser view while the device is open (True: 127.0.0.1:8765; a
    port, 0 for any free one; or ``"HOST:PORT"``), at ``dev.web_url`` (``docs/web.md``)."""
    return HapticDevice(
        das,
        device=device,
        transport=transport,
        driver=driver,
        rx_bytes=rx_bytes,
        tx_bytes=tx_bytes,
        raw=raw,
        mgmt_port=mgmt_port,
        torque_limit_nm=torque_limit_nm,
        connect_timeout_s=connect_timeout_s,
        **options,
    )
