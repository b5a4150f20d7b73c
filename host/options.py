"""How a session reaches its box: one frozen, validated ``LinkOptions`` that ``host.connect``
builds once from its named arguments (docs/api.md, "Opening a box"). Every check of an
argument is here; a bad one is an ``OptionError`` naming the argument (``field``), which the
command line words with its own flag (``--torque-limit`` for ``torque_limit_nm``) instead of
checking the value again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from devices import DEFAULT_DEVICE, DeviceModel, load_device
from devices.base import DeviceError
from host.controller import gravity_compensation_for
from host.link import DEFAULT_MAX_CONSECUTIVE_LOSSES, DEFAULT_RESEND_TIMEOUT_S
from host.web import DEFAULT_WEB_PORT, WEB_HOST
from protocol.errors import ConfigurationError, HapticError
from protocol.layouts import (
    CONTROL_BASE_SIZE,
    SAMPLE_BASE_SIZE,
    PacketLayout,
    control_layout,
    sample_layout,
)
from protocol.management import normalise_secret
from runtime.options import Transport, check_port, check_transport

if TYPE_CHECKING:
    from host.drivers import Driver


class OptionError(ConfigurationError):
    """An argument of ``host.connect`` (or of a run) that cannot be used as given; ``field``
    is its name, ``problem`` the rest of the message."""

    def __init__(self, field: str, problem: str, *, message: str | None = None) -> None:
        super().__init__(message if message is not None else f"{field} {problem}")
        self.field = field
        self.problem = problem


def parse_das(text: Any, what: str = "das") -> tuple[str, int]:
    """``"HOST:PORT"`` -> (host, port), with a message naming ``what`` was wrong."""
    if not isinstance(text, str):
        raise OptionError(what, f"wants 'HOST:PORT', got {text!r}")
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise OptionError(what, f"wants HOST:PORT, got {text!r} (for example 127.0.0.1:5005)")
    try:
        number = int(port)
    except ValueError:
        raise OptionError(what, f"port {port!r} is not a number") from None
    try:
        check_port(number, f"{what} port")
    except ConfigurationError as exc:
        raise OptionError(what, str(exc).removeprefix(what).lstrip()) from None
    return host.strip("[]"), number


def positive_seconds(value: Any, what: str) -> float:
    """A positive, finite number of seconds, or an ``OptionError`` naming ``what``."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise OptionError(what, f"must be a number of seconds, got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise OptionError(what, f"must be a positive number of seconds, got {value!r}")
    return x


def device_label(model: DeviceModel) -> str:
    """The name a box knows the device by: its parameter file's ``name``."""
    return str(model.params.get("name") or model.name)


def resolve_device(device: str | Path | DeviceModel) -> DeviceModel:
    """A device name, a TOML parameter file or a built ``DeviceModel``."""
    if isinstance(device, DeviceModel):
        return device
    if isinstance(device, str | Path):
        return load_device(device)
    raise OptionError(
        "device", f"must be a name, a .toml path or a DeviceModel, got {type(device).__name__}"
    )


def web_bind(web: Any) -> tuple[str, int]:
    """``web=``: True (127.0.0.1 and the default port), a port (0: any free one) or
    ``"HOST:PORT"`` -> (host, port)."""
    if web is True:
        return WEB_HOST, DEFAULT_WEB_PORT
    if isinstance(web, int) and not isinstance(web, bool):
        if web == 0:
            return WEB_HOST, 0
        try:
            return WEB_HOST, check_port(web, "web port")
        except ConfigurationError as exc:
            raise OptionError("web", str(exc).removeprefix("web").lstrip()) from None
    if isinstance(web, str):
        if web.isdigit():
            return web_bind(int(web))
        if web.endswith(":0"):
            return web[:-2], 0
        return parse_das(web, "web")
    raise OptionError("web", f"wants True, a port or 'HOST:PORT', got {web!r}")


def _torque_limit(model: DeviceModel, torque_limit_nm: Any) -> float | None:
    if torque_limit_nm is None:
        return None
    try:
        x = float(torque_limit_nm)
    except (TypeError, ValueError):
        x = math.nan
    if not (math.isfinite(x) and x > 0):
        raise OptionError(
            "torque_limit_nm", f"must be a positive number of N*m, got {torque_limit_nm!r}"
        )
    return x


@dataclass(frozen=True, slots=True)
class LinkOptions:
    """Everything a session needs to reach and drive its box, checked once (``build``)."""

    host: str
    port: int
    mgmt_port: int
    model: DeviceModel
    transport: Transport
    #: a registered driver's name, or a built ``Driver``
    driver: str | Driver
    rx: PacketLayout
    tx: PacketLayout
    raw: bool
    #: per motor (N*m, motor side); None: the device's own
    torque_limit_nm: float | None
    connect_timeout_s: float
    resend_timeout_s: float
    max_consecutive_losses: int
    check_device: bool
    #: the box's shared secret (surrounding whitespace stripped); None for a box without one
    secret: bytes | None
    #: where to serve the live view (host, port; port 0: any free one); None: not served
    web: tuple[str, int] | None
    #: add the device's gravity torques to the rendered force's torques
    gravity_compensation: bool

    @classmethod
    def build(
        cls,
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
    ) -> LinkOptions:
        """Check every argument of ``host.connect``; an ``OptionError`` names the first bad
        one."""
        from host.drivers import Driver

        host, port = parse_das(das)
        if mgmt_port is None:
            mgmt = port + 1
        else:
            try:
                mgmt = check_port(mgmt_port, "mgmt_port")
            except ConfigurationError as exc:
                raise OptionError("mgmt_port", str(exc).removeprefix("mgmt_port ")) from None
        try:
            kind = check_transport(transport)
        except ConfigurationError as exc:
            raise OptionError("transport", str(exc).removeprefix("transport ")) from None
        if isinstance(driver, Driver):  # a built driver: it must speak the transport
            if driver.kind != kind:
                raise OptionError(
                    "driver", f"given speaks {driver.kind}, but transport is {transport!r}"
                )
        elif not isinstance(driver, str):
            raise OptionError("driver", f"must be a name or a Driver, got {type(driver).__name__}")
        try:
            rx = sample_layout(rx_bytes)
        except HapticError as exc:
            raise OptionError("rx_bytes", str(exc), message=str(exc)) from None
        try:
            tx = control_layout(tx_bytes)
        except HapticError as exc:
            raise OptionError("tx_bytes", str(exc), message=str(exc)) from None
        secret_bytes = None if secret is None else normalise_secret(secret, "secret")
        if secret_bytes is not None and raw:
            raise OptionError(
                "secret", "needs the management channel: raw mode never claims (raw=True)"
            )
        if not (
            isinstance(max_consecutive_losses, int)
            and not isinstance(max_consecutive_losses, bool)
            and max_consecutive_losses > 0
        ):
            raise OptionError("max_consecutive_losses", "must be a positive whole number")
        model = resolve_device(device)
        if gravity_compensation not in (None, True, False):
            raise OptionError(
                "gravity_compensation", f"must be True, False or None, got {gravity_compensation!r}"
            )
        try:  # None: on for a device that carries its weight (HIPHAD)
            gravity = gravity_compensation_for(model, gravity_compensation)
        except DeviceError as exc:
            raise OptionError("gravity_compensation", str(exc), message=str(exc)) from None
        return cls(
            host=host,
            port=port,
            mgmt_port=mgmt,
            model=model,
            transport=kind,
            driver=driver,
            rx=rx,
            tx=tx,
            raw=bool(raw),
            torque_limit_nm=_torque_limit(model, torque_limit_nm),
            connect_timeout_s=positive_seconds(connect_timeout_s, "connect_timeout_s"),
            resend_timeout_s=positive_seconds(resend_timeout_s, "resend_timeout_s"),
            max_consecutive_losses=max_consecutive_losses,
            check_device=bool(check_device),
            secret=secret_bytes,
            web=None if web is None or web is False else web_bind(web),
            gravity_compensation=gravity,
        )

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    @property
    def device_name(self) -> str:
        return device_label(self.model)

    @property
    def torque_limits(self) -> tuple[float, ...] | None:
        """Joint-side limits for ``torque_limit_nm`` (None: the device's own)."""
        x = self.torque_limit_nm
        if x is None:
            return None
        model = self.model
        return tuple(
            lim * x / act.torque_limit_nm
            for lim, act in zip(model.motor_torque_limits_as_joint(), model.actuators, strict=True)
        )

    @property
    def motor_torque_limits(self) -> tuple[float, ...]:
        """Per motor (N*m, motor side): the device's, or ``torque_limit_nm`` for every one."""
        x = self.torque_limit_nm
        return tuple(x if x is not None else a.torque_limit_nm for a in self.model.actuators)

    @property
    def joint_units(self) -> tuple[str, ...]:
        """Per joint: "N*m" for a revolute joint, "N" for a prismatic one."""
        return tuple("N" if e.metres_per_turn is not None else "N*m" for e in self.model.encoders)
