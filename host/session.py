"""A box and the device on it, opened from Python: the session (docs/api.md).

``host.connect(...)`` returns a ``HapticDevice`` to use as ``async with``. Entering greets the
box, checks that it drives the same device, claims it, configures the packet sizes and clears
a latched fault through the no-step rule; leaving, whatever ends the block (return,
exception, cancellation, Ctrl-C), sends zero commands and releases the box. In between:

- ``await dev.run(scene, duration_s=...)``: the framework owns the loop (``host.run``:
  stability guard, torque limit, statistics, recording), as ``python -m host run`` does;
- ``await dev.step(force)``: the user owns the loop, one command and one sample per call
  (the ``dhdSetForce`` / ``getPosition`` habit); ``dev.command(force)`` builds that command
  without sending it, to inspect; ``await dev.read()`` steps with zero force.
- the papers' procedures, free functions of ``host.procedures`` taking an open device (also
  reachable as methods: ``dev.home(...)``, ``dev.calibrate_edges(...)``, ``dev.goto(...)``).

Between calls the box is idle: its watchdog latches after 20 ms without commands, and the next
``run`` or ``step`` clears that fault first (zero commands, then ``clear_fault``). A loop the
user owns must therefore call ``step`` at least every 20 ms while it renders.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from devices import DEFAULT_DEVICE, DeviceModel
from host.controller import Controller
from host.cycle import Command
from host.drivers import Driver, make_driver
from host.link import DEFAULT_MAX_CONSECUTIVE_LOSSES, DEFAULT_RESEND_TIMEOUT_S, LockStepCore
from host.management_client import ManagementClient
from host.measured_torque import wall_experiment
from host.options import LinkOptions, OptionError
from host.procedures.calibration import calibrate_edges
from host.procedures.goto import goto, velocity_test
from host.procedures.homing import home
from host.rendering.scene import as_scene
from host.results import DeviceState, RunResult
from host.run import Run, box_fault
from host.telemetry import LoopSnapshot
from protocol.codes import ErrorCode, FaultCode, SampleStatus
from protocol.errors import ConfigurationError, HapticError, RemoteError
from protocol.layouts import CONTROL_BASE_SIZE, SAMPLE_BASE_SIZE
from protocol.management import MODE_LOCKSTEP, HelloReply, Status

if TYPE_CHECKING:
    from host.web.server import WebView

#: a pause between two ``step`` calls longer than this checks the box for a latched fault
STEP_PAUSE_CHECK_S = 0.015
RAW_HINT = "for a box without a management channel use raw mode (--raw, or raw=True)"


class DeviceMismatchError(HapticError):
    """The box drives another device than the one the host was given."""

    code = ErrorCode.BAD_VALUE


class HapticDevice:
    """One box and its device, reached as ``options`` say; see the module docstring. Built by
    ``host.connect``."""

    def __init__(self, options: LinkOptions) -> None:
        if not isinstance(options, LinkOptions):
            raise ConfigurationError(
                "HapticDevice takes a LinkOptions: open a box with host.connect(das, ...)"
            )
        self.options = options
        driver = options.driver
        if isinstance(driver, str):
            self._driver: Driver = make_driver(
                driver, options.transport, options.host, options.port
            )
            self.driver_name = driver
        else:
            self._driver = driver
            self.driver_name = type(driver).__name__
        self.box: ManagementClient | None = None
        self.hello: HelloReply | None = None
        #: faults seen since the device was opened, each ``{"source", "code", "cause"}``
        self.faults: list[dict[str, Any]] = []
        self._core: LockStepCore | None = None
        self._opened = False
        self._closed = False
        self._stepping = False
        #: when this host last commanded the box (perf_counter s): a watchdog trip after it
        #: is the box doing its job while idle, not a fault of the run
        self.last_command_s: float | None = None
        self._last_exchange_s = 0.0
        self._t0: float | None = None
        #: the run in progress (None between runs)
        self.current_run: Run | None = None
        #: the last run (its snapshot is what the dashboard shows after it)
        self.last_run: Run | None = None
        #: the live browser view (``host.web.serve``), served while the device is open
        self.web: WebView | None = None

    # ---- what the options say -------------------------------------------------------------

    @property
    def model(self) -> DeviceModel:
        return self.options.model

    @property
    def host(self) -> str:
        return self.options.host

    @property
    def port(self) -> int:
        return self.options.port

    @property
    def mgmt_port(self) -> int:
        return self.options.mgmt_port

    @property
    def transport(self) -> str:
        return self.options.transport

    @property
    def rx(self):
        return self.options.rx

    @property
    def tx(self):
        return self.options.tx

    @property
    def raw(self) -> bool:
        return self.options.raw

    @property
    def connect_timeout_s(self) -> float:
        return self.options.connect_timeout_s

    @property
    def gravity_compensation(self) -> bool:
        return self.options.gravity_compensation

    @property
    def torque_limits(self) -> tuple[float, ...] | None:
        return self.options.torque_limits

    @property
    def motor_torque_limits(self) -> tuple[float, ...]:
        return self.options.motor_torque_limits

    @property
    def joint_units(self) -> tuple[str, ...]:
        return self.options.joint_units

    @property
    def address(self) -> str:
        return self.options.address

    @property
    def device_name(self) -> str:
        return self.options.device_name

    @property
    def driver(self) -> Driver:
        """The driver that moves the core's bytes (``host.drivers``)."""
        return self._driver

    @property
    def running(self) -> bool:
        return self.current_run is not None

    # ---- opening and closing ----------------------------------------------------------------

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
        o = self.options
        timeout = o.connect_timeout_s
        try:
            await self._driver.connect(timeout)
            self._core = LockStepCore(
                Controller(o.model, None, torque_limits=o.torque_limits),
                o.rx,
                o.tx,
                resend_timeout_s=o.resend_timeout_s,
                max_consecutive_losses=o.max_consecutive_losses,
                peer=f"the box at {o.address}",
                clock=time.perf_counter,
                resend=o.transport == "udp",
            )
            if not o.raw:
                self.box = await ManagementClient.connect(
                    o.host, o.mgmt_port, timeout_s=timeout, hint=RAW_HINT
                )
                self.hello = await self.box.hello("host")
                self._check_device(self.hello)
                await self.box.claim(data_port=self._driver.local_port, secret=o.secret)
                await self.box.configure(rx_bytes=o.rx.size, tx_bytes=o.tx.size, mode=MODE_LOCKSTEP)
                await self.clear_latched_fault("before the run")
            if o.web is not None:
                from host.web import serve

                self.web = serve(self, *o.web)
        except BaseException:
            await self._teardown(send_zeros=False)
            raise
        self._opened = True

    @property
    def web_url(self) -> str | None:
        """The address of the live browser view while it is served (``web=``), else None."""
        return None if self.web is None else self.web.url

    def _check_device(self, hello: HelloReply) -> None:
        box_device = hello.device
        if not self.options.check_device or box_device is None:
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
        run = self.current_run
        if run is not None:
            run.stop()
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
                    if self.idle_watchdog(status):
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
        await self.clear_latched_fault("cleared on request")

    def _require_box(self, what: str) -> ManagementClient:
        if self.box is None:
            raise ConfigurationError(
                f"{what} needs the box's management channel (not available in raw mode or "
                "before the device is opened)"
            )
        return self.box

    async def clear_latched_fault(self, when: str) -> list[dict[str, Any]]:
        """Clear the box's latched fault, if any, by the no-step rule (a zero command first
        when the box asks for one); returns the fault as ``faults`` lists it (none for a
        watchdog trip of the idle box, which is not a fault of anyone's)."""
        box = self.box
        if box is None:
            return []
        status = await box.status()
        if status.fault is None:
            return []
        found = [] if self.idle_watchdog(status) else [box_fault(status.fault, when)]
        self.faults.extend(found)
        try:
            await box.clear_fault()
        except RemoteError as exc:
            if exc.code != ErrorCode.CANNOT_CLEAR or self._core is None:
                raise
            self._driver.send_final(self._core.stop_commands(time.perf_counter(), count=1))
            await asyncio.sleep(0.01)
            await box.clear_fault()
        return found

    def idle_watchdog(self, status: Status) -> bool:
        """The box's latched fault is a watchdog trip that came after this host's last
        command: the box idling, not a failure (box and host clocks are compared by the time
        elapsed since each event, so they need not agree)."""
        fault, last = status.fault, self.last_command_s
        if fault is None or last is None or fault.code != FaultCode.WATCHDOG:
            return False
        return status.uptime_s - fault.at_s < time.perf_counter() - last

    def _check_open(self, what: str) -> LockStepCore:
        if not self._opened or self._closed or self._core is None:
            raise ConfigurationError(
                f"{what}() needs an open device: use 'async with host.connect(...) as dev'"
            )
        if self.current_run is not None:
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
        called, or (with ``handle_signals``) Ctrl-C / SIGTERM: ``prepare_run`` then
        ``run_prepared``. ``host.run.Run`` says what each argument does."""
        run = self.prepare_run(
            scene,
            duration_s=duration_s,
            record=record,
            overwrite=overwrite,
            stability=stability,
            rate_hz=rate_hz,
            controller=controller,
            teleop=teleop,
            realtime_priority=realtime_priority,
        )
        return await self.run_prepared(run, handle_signals=handle_signals)

    def prepare_run(
        self,
        scene: Any = "wall",
        *,
        duration_s: float | None = None,
        record: str | Path | None = None,
        overwrite: bool = False,
        stability: str = "refuse",
        rate_hz: float | None = None,
        controller: str = "direct",
        teleop: Any = None,
        realtime_priority: int | None = None,
    ) -> Run:
        """A run with these arguments, checked and built but not started (nothing is sent;
        the device need not be open yet): the command line refuses a bad request this way
        before it connects."""
        return Run.prepare(
            self,
            scene,
            duration_s=duration_s,
            record=record,
            overwrite=overwrite,
            stability=stability,
            rate_hz=rate_hz,
            controller=controller,
            teleop=teleop,
            realtime_priority=realtime_priority,
        )

    async def run_prepared(self, run: Run, *, handle_signals: bool = True) -> RunResult:
        """Run what ``prepare_run`` built (once)."""
        core = self._check_open("run")
        self._stepping = False
        self.current_run = self.last_run = run
        try:
            return await run.go(core, handle_signals=handle_signals)
        finally:
            self.current_run = None

    def stop(self) -> None:
        """End a run in progress (from a callback, another task or another thread's
        ``loop.call_soon_threadsafe``); it returns with outcome ``stopped``."""
        run = self.current_run
        if run is not None:
            run.stop()

    def set_scene(self, scene: Any) -> str:
        """Replace the scene of the run in progress without stopping it; safe to call from
        another thread (the live view's). ``scene`` is anything ``run`` takes; it goes
        through the same checks as a scene file and the stability guard at the rate the
        guard judged the running scene at. Refused: ConfigurationError with the reason, and
        the loop keeps its scene. The loop picks the new scene up at its next cycle (one
        reference swap). Returns the new scene's name."""
        run = self.current_run
        if run is None:
            raise ConfigurationError("set_scene() needs a run in progress")
        return run.replace_scene(as_scene(scene, self.model.scene_dim))

    def snapshot(self) -> LoopSnapshot:
        """The loop as the dashboard shows it (the run in progress, else the last one); safe
        to call from another thread."""
        run = self.current_run or self.last_run
        if run is None:
            return LoopSnapshot(transport=self.transport, device=self.device_name)
        return run.snapshot()

    # ---- the papers' procedures (free functions of host.procedures; the CLI calls the same) -----

    #: HIPHAD homing (``host.procedures.homing.home``)
    home = home
    #: the Pantograph's edge calibration (``host.procedures.calibration.calibrate_edges``)
    calibrate_edges = calibrate_edges
    #: the planar 3R to a pose (``host.procedures.goto.goto``)
    goto = goto
    #: the planar 3R's velocity-loop experiment (``host.procedures.goto.velocity_test``)
    velocity_test = velocity_test
    #: the SPBS wall with the measured torque (``host.measured_torque.wall_experiment``)
    wall_experiment = wall_experiment

    # ---- the loop the user owns ------------------------------------------------------------------

    def command(self, force: Any = None, *, torques: Any = None) -> Command:
        """The command ``step`` would send for a Cartesian ``force`` (N) at the tip, or for
        joint ``torques`` (N*m, or N for a prismatic joint), at the state last sampled: the
        torque limit and direction-keeping saturation applied, nothing sent. Neither: zero
        force."""
        core = self._check_open("command")
        return self._build(core.controller, force, torques)

    @staticmethod
    def _build(controller: Controller, force: Any, torques: Any) -> Command:
        if force is not None and torques is not None:
            raise ConfigurationError("step() takes a force or joint torques, not both")
        if torques is not None:
            return controller.command_torques(tuple(float(x) for x in torques))
        if force is None:
            return controller.command_force((0.0,) * controller.position_dim)
        return controller.command_force(tuple(float(x) for x in force))

    async def step(self, force: Any = None, *, torques: Any = None) -> DeviceState:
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
            await self.clear_latched_fault("before stepping")
            await driver.exchange(
                core, core.start(time.perf_counter()), first_reply_timeout_s=timeout
            )
            if self._t0 is None:
                self._t0 = core.controller.t
            self._stepping = True
        command = self._build(core.controller, force, torques)
        await driver.exchange(
            core, core.command(command, time.perf_counter()), first_reply_timeout_s=timeout
        )
        self._last_exchange_s = self.last_command_s = time.perf_counter()
        return self._state(core)

    async def read(self) -> DeviceState:
        """The latest state, commanding nothing new (a zero-force step)."""
        return await self.step()

    def _state(self, core: LockStepCore) -> DeviceState:
        c = core.controller
        box_fault_flag = None
        if core.rx.has("status"):
            box_fault_flag = bool(core.last_status & SampleStatus.FAULT)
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
            box_fault=box_fault_flag,
            fault=c.last_fault,
        )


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
    resend_timeout_s: float = DEFAULT_RESEND_TIMEOUT_S,
    max_consecutive_losses: int = DEFAULT_MAX_CONSECUTIVE_LOSSES,
    check_device: bool = True,
    secret: bytes | str | None = None,
    web: bool | int | str | None = None,
    gravity_compensation: bool | None = None,
) -> HapticDevice:
    """A ``HapticDevice`` for the box at ``das`` ("HOST:PORT", its data port), opened by
    ``async with`` (or ``await``). ``device``: a name, a TOML path or a ``DeviceModel``;
    ``transport`` "udp" or "tcp"; ``driver`` "asyncio" or "busy-poll", a registered name, or
    a built ``Driver`` for this box; ``rx_bytes``/``tx_bytes`` the packet sizes; ``raw`` for a
    box without a management channel; ``mgmt_port`` default the data port + 1;
    ``torque_limit_nm`` per motor (default the device's); ``connect_timeout_s`` for every
    answer while opening; ``resend_timeout_s`` the resend timeout's upper bound and
    ``max_consecutive_losses`` the losses in a row that end a run (``host.link``);
    ``check_device`` refuse a box of another device; ``secret`` the box's shared secret;
    ``web``: serve the live browser view while the device is open (True: 127.0.0.1:8765; a
    port, 0 for any free one; or ``"HOST:PORT"``), at ``dev.web_url`` (``docs/web.md``;
    ``host.web.serve(dev)`` serves it for any open device); ``gravity_compensation`` add the
    device's gravity torques to the rendered force's torques (default: on for a device that
    carries its weight, HIPHAD). Every argument is checked here (``LinkOptions.build``): a
    bad one is an ``OptionError`` naming it."""
    return HapticDevice(
        LinkOptions.build(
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
            resend_timeout_s=resend_timeout_s,
            max_consecutive_losses=max_consecutive_losses,
            check_device=check_device,
            secret=secret,
            web=web,
            gravity_compensation=gravity_compensation,
        )
    )


__all__ = ["DeviceMismatchError", "HapticDevice", "OptionError", "connect"]
