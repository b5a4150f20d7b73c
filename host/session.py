"""One host run against a box: connect, greet, claim, configure, run the loop, and always
stop cleanly (zero commands, release) whatever ends the run (docs/design.md, "Safety", host
side). This is what ``python -m host run`` and ``demo`` call; the bench drives it too.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from devices import load_device
from host.busypoll import BusyPollLink
from host.controller import Controller
from host.link import DEFAULT_MAX_CONSECUTIVE_LOSSES, DEFAULT_RESEND_TIMEOUT_S, LockStepCore
from host.management_client import ManagementClient
from host.telemetry import LoopSnapshot
from host.transport import DataLink, open_data_link
from protocol.codes import ErrorCode, FaultCode
from protocol.errors import HapticError, LinkLostError, RemoteError
from protocol.layouts import CONTROL_BASE_SIZE, SAMPLE_BASE_SIZE, control_layout, sample_layout
from protocol.management import MODE_LOCKSTEP
from runtime.realtime import quiet_gc

#: how the lock-step core is driven: an asyncio event loop, or a spinning thread
DRIVERS = ("asyncio", "busy-poll")
#: cycles after which the stability guard checks the scene against the measured rate
STABILITY_CHECK_AFTER_CYCLES = 500


@dataclass(frozen=True, slots=True)
class RunOptions:
    """Everything a run needs; SI units."""

    host: str = "127.0.0.1"
    port: int = 5005
    mgmt_port: int | None = None  # default port + 1
    transport: str = "udp"
    device: str = "spbs"
    scene: str = "wall"
    duration_s: float | None = None
    rx_bytes: int = SAMPLE_BASE_SIZE
    tx_bytes: int = CONTROL_BASE_SIZE
    raw: bool = False
    record: Path | None = None
    resend_timeout_s: float = DEFAULT_RESEND_TIMEOUT_S
    max_consecutive_losses: int = DEFAULT_MAX_CONSECUTIVE_LOSSES
    connect_timeout_s: float = 1.0
    stability: str = "refuse"  # or "warn"
    driver: str = "asyncio"  # or "busy-poll"
    torque_limit_nm: float | None = None  # per motor; default: the device's

    def __post_init__(self) -> None:
        sample_layout(self.rx_bytes)
        control_layout(self.tx_bytes)
        if self.transport not in ("udp", "tcp"):
            raise HapticError(f"transport must be udp or tcp, got {self.transport!r}")
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0
        ):
            raise HapticError("duration must be a positive number of seconds")
        if self.stability not in ("refuse", "warn"):
            raise HapticError("stability must be refuse or warn")
        if self.driver not in DRIVERS:
            raise HapticError(f"driver must be one of {', '.join(DRIVERS)}")

    @property
    def management_port(self) -> int:
        return self.mgmt_port if self.mgmt_port is not None else self.port + 1


@dataclass(slots=True)
class RunResult:
    """What a run measured (the keys of ``python -m host run --json``)."""

    transport: str
    rx_bytes: int
    tx_bytes: int
    cycles: int
    rate_hz: float
    rtt_us: dict[str, float]
    period_us: dict[str, float]
    lost: int
    late: int
    duplicates: int
    reordered: int
    resends: int
    max_force_n: float
    max_torque_nm: list[float]
    faults: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0
    error: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.__slots__}


def _load_scene(name: str, dim: int):
    from host.rendering.scene import load_scene

    return load_scene(name, dim=dim)


class HostSession:
    """A run in progress; ``snapshot()`` is safe to call from the dashboard's thread."""

    def __init__(self, options: RunOptions) -> None:
        self.options = options
        self.device = load_device(options.device)
        dim = getattr(self.device, "position_dim", None) or self.device.task_dim
        self.scene = _load_scene(options.scene, dim)
        self.recorder = None
        if options.record is not None:
            from host.recorder import Recorder

            self.recorder = Recorder(
                options.record,
                metadata={
                    "device": self.device.name,
                    "scene": self.scene.name,
                    "transport": options.transport,
                    "rx_bytes": options.rx_bytes,
                    "tx_bytes": options.tx_bytes,
                    "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                },
            )
        limits = None
        if options.torque_limit_nm is not None:
            limits = [
                lim * options.torque_limit_nm / act.torque_limit_nm
                for lim, act in zip(
                    self.device.motor_torque_limits_as_joint(), self.device.actuators, strict=True
                )
            ]
        self.controller = Controller(
            self.device,
            self.scene,
            torque_limits=limits,
            record=self.recorder.append if self.recorder is not None else None,
        )
        self.core = LockStepCore(
            self.controller,
            sample_layout(options.rx_bytes),
            control_layout(options.tx_bytes),
            resend_timeout_s=options.resend_timeout_s,
            max_consecutive_losses=options.max_consecutive_losses,
            peer=f"the box at {options.host}:{options.port}",
            clock=time.perf_counter,
            resend=options.transport == "udp",
        )
        self.faults: list[dict[str, Any]] = []
        self.warnings: list[str] = []
        self.started_s: float | None = None
        self.stop_event: asyncio.Event | None = None
        self._fault_text: str | None = None

    # ---- live view ----------------------------------------------------------------------

    def snapshot(self) -> LoopSnapshot:
        core, ctl, stats = self.core, self.controller, self.core.stats
        fault = self._fault_text or ctl.last_fault
        if fault is None and core.box_fault_seen and core.last_status & 1:
            fault = "box fault latched (outputs zero)"
        return LoopSnapshot(
            elapsed_s=(time.perf_counter() - self.started_s) if self.started_s else 0.0,
            duration_s=self.options.duration_s,
            cycles=stats.cycles,
            rate_hz=stats.live_rate_hz(),
            rtt_us=stats.rtt(live=True),
            period_us=stats.period(live=True),
            lost=stats.lost,
            late=stats.late,
            duplicates=stats.duplicates,
            reordered=stats.reordered,
            resends=stats.resends,
            tip=tuple(ctl.tip),
            force=tuple(ctl.force),
            torques=tuple(ctl.torques),
            torque_limits=tuple(ctl.torque_limits),
            clamped=ctl.clamped,
            fault=fault,
            transport=self.options.transport,
            device=self.device.name,
            scene=self.scene.name,
        )

    # ---- the run ------------------------------------------------------------------------

    async def run(self) -> RunResult:
        opts = self.options
        loop = asyncio.get_running_loop()
        self.stop_event = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, self.stop_event.set)
        link: DataLink | BusyPollLink | None = None
        box: ManagementClient | None = None
        error: BaseException | None = None
        gc_quiet = contextlib.ExitStack()
        try:
            if opts.driver == "busy-poll":
                link = BusyPollLink(opts.transport, opts.host, opts.port)
                await link.connect(opts.connect_timeout_s)
            else:
                link = await open_data_link(
                    opts.transport, opts.host, opts.port, timeout_s=opts.connect_timeout_s
                )
            if not opts.raw:
                box = await ManagementClient.connect(
                    opts.host, opts.management_port, timeout_s=opts.connect_timeout_s
                )
                await self._prepare_box(box, link)
            self.started_s = time.perf_counter()
            guard = asyncio.create_task(self._stability_guard())
            gc_quiet.enter_context(quiet_gc())
            try:
                await link.run(
                    self.core,
                    duration_s=opts.duration_s,
                    stop=self.stop_event,
                    first_reply_timeout_s=opts.connect_timeout_s,
                )
            finally:
                guard.cancel()
                await asyncio.gather(guard, return_exceptions=True)
        except (HapticError, OSError) as exc:
            error = exc
            self._fault_text = str(exc)
        finally:
            # zeros and release first: the box's watchdog gives us 20 ms after the last
            # command, and the collector's end-of-run pass can take longer than that
            await self._shutdown(link, box)
            gc_quiet.close()
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                    loop.remove_signal_handler(sig)
        result = self.result()
        if error is not None:
            kind = "link_lost" if isinstance(error, LinkLostError) else "error"
            self.faults.append({"source": "host", "code": kind, "cause": str(error)})
            result.faults = self.faults
            result.error = str(error)
            raise_with = error
            raise_with.result = result  # type: ignore[attr-defined]
            raise raise_with
        return result

    async def _prepare_box(self, box: ManagementClient, link) -> None:
        opts = self.options
        await box.hello("host")
        await box.claim(data_port=link.local_port)
        await box.configure(rx_bytes=opts.rx_bytes, tx_bytes=opts.tx_bytes, mode=MODE_LOCKSTEP)
        status = await box.status()
        if status.fault is not None:
            self.faults.append(_box_fault(status.fault, "before the run"))
            try:
                await box.clear_fault()
            except RemoteError as exc:
                if exc.code != ErrorCode.CANNOT_CLEAR:
                    raise
                link.send_final(self.core.stop_commands(time.perf_counter(), count=1))
                await asyncio.sleep(0.01)
                await box.clear_fault()

    async def _stability_guard(self) -> None:
        from host.rendering.stability import check_stability

        while self.core.stats.cycles < STABILITY_CHECK_AFTER_CYCLES:
            await asyncio.sleep(0.05)
        rate = self.core.stats.rate_hz
        findings = check_stability(self.scene, rate)
        if not findings:
            return
        text = "; ".join(str(f) for f in findings)
        if self.options.stability == "refuse":
            self._fault_text = f"scene refused at the measured rate of {rate:.0f} Hz: {text}"
            self.warnings.append(self._fault_text)
            self.stop_event.set()
        else:
            self.warnings.append(f"at the measured rate of {rate:.0f} Hz: {text}")

    async def _shutdown(self, link, box: ManagementClient | None) -> None:
        """Zero commands and release, whatever ended the run. Never raises."""
        if link is not None:
            link.send_final(self.core.stop_commands(time.perf_counter()))
            await asyncio.sleep(0.005)
        if box is not None:
            try:
                status = await box.status()
                if status.fault is not None:
                    self.faults.append(_box_fault(status.fault, "latched at the end of the run"))
                await box.release()
            except (HapticError, OSError):
                pass
            await box.close()
        elif self.core.box_fault_seen:
            self.faults.append(
                {"source": "box", "code": "FAULT", "cause": "the box reported a latched fault"}
            )
        if link is not None:
            await link.close()
        if self.recorder is not None:
            self.recorder.close()

    def result(self) -> RunResult:
        stats, ctl, opts = self.core.stats, self.controller, self.options
        if ctl.faulted_cycles:
            self.faults.append(
                {
                    "source": "host",
                    "code": "zero_command",
                    "cause": f"{ctl.faulted_cycles} cycles commanded zero: {ctl.last_fault}",
                }
            )
        return RunResult(
            transport=opts.transport,
            rx_bytes=opts.rx_bytes,
            tx_bytes=opts.tx_bytes,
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
            faults=self.faults,
            warnings=self.warnings,
            elapsed_s=stats.elapsed_s,
        )


def _box_fault(fault, when: str) -> dict[str, Any]:
    return {
        "source": "box",
        "code": FaultCode(fault.code).name,
        "cause": f"{fault.cause} ({when})",
    }
