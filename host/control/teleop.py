"""The planar-environment paper's control architecture in the loop: interface control, a
virtual slave and teleoperation between the device (master) and the slave ("Control system
architecture", Figs 1 and 7; "Experimental results").

A control law replaces the direct rendering of a scene at the tip. Every cycle it gets the
handle's pose, the observer's handle velocity and hand force (eq (3), combined over both
pantographs) and the cycle's period, and returns the wrench (Fx, Fy, Mz) for the handle; the
controller maps it to the four motors by the least-internal-force torques. Laws:

- ``direct``: no law; the scene's force at the handle point, zero moment (the default);
- ``impedance``: interface control to the target tool (``[target]``), and the scene's
  contact wrench on the slave's block placed at the handle's pose, fed straight back (an
  impedance display of the block: what the master does, the tool does);
- ``two-channel`` and ``four-channel``: interface control, and Lawrence's architecture per
  axis (x, y, alpha; ``host.control.lawrence``) between the master and the virtual slave
  block, which the host simulates (``host.rendering.slave``) in contact with the scene.

Gains, target and slave come from a teleoperation file (``params/planar_teleop.toml``, the
paper's values, SI units): ``load_teleop_params``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from devices.base import DeviceError, DeviceModel
from devices.params_common import ParamError, Params
from host.control.interface import TargetDynamics, interface_wrench
from host.control.lawrence import AxisGains, Compensator, LawrenceAxis
from protocol.errors import ConfigurationError

CONTROLLERS = ("direct", "impedance", "two-channel", "four-channel")
DEFAULT_CONTROLLER = "direct"
TELEOP_FILE = Path(__file__).resolve().parent / "params" / "planar_teleop.toml"
AXES = ("x", "y", "alpha")
#: the slave's integration step when the loop runs free (s)
FREE_RUNNING_SLAVE_STEP_S = 5.0e-4
#: at most this many slave steps per cycle (a longer gap freezes the slave for the rest)
MAX_SLAVE_STEPS = 100
NAN = float("nan")
#: the recording's columns a law fills (``Controller`` writes NaN for ``direct``)
LAW_COLUMNS = ("slave_x", "slave_y", "slave_rz", "env_fx", "env_fy", "env_mz")


# ---- the teleoperation file ------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SlaveSettings:
    """The virtual slave block (m, kg, kg*m^2) and its fixed step (s; 0: the loop's)."""

    length_m: float
    width_m: float
    mass_kg: float
    inertia_kgm2: float
    step_s: float = 0.0


@dataclass(frozen=True, slots=True)
class TeleopParams:
    """A teleoperation file: the target tool, the slave and both architectures' gains
    (per axis x, y, alpha)."""

    target: TargetDynamics
    slave: SlaveSettings
    two_channel: tuple[AxisGains, AxisGains, AxisGains]
    four_channel: tuple[AxisGains, AxisGains, AxisGains]
    source: str = ""

    def gains(self, architecture: str) -> tuple[AxisGains, AxisGains, AxisGains]:
        if architecture == "two-channel":
            return self.two_channel
        if architecture == "four-channel":
            return self.four_channel
        raise ConfigurationError(f"no teleoperation gains for controller {architecture!r}")


def _compensator(t: Params, name: str) -> Compensator:
    b, k = t.numbers(name, 2, [0.0, 0.0])
    return Compensator(b, k)


def _axis(t: Params) -> AxisGains:
    gains = AxisGains(
        cm=_compensator(t, "cm"),
        cs=_compensator(t, "cs"),
        c1=_compensator(t, "c1"),
        c4=_compensator(t, "c4"),
        c2=t.number("c2", 0.0),
        c3=t.number("c3", 0.0),
        adaptive_master=t.number("adaptive_master", 0.0, nonnegative=True),
        adaptive_slave=t.number("adaptive_slave", 0.0, nonnegative=True),
        adaptive_min=t.number("adaptive_min", 0.0, nonnegative=True),
    )
    t.finish()
    return gains


def _architecture(p: Params, name: str) -> tuple[AxisGains, AxisGains, AxisGains]:
    t = p.table_of(name)
    y = _axis(t.table_of("y"))
    x = _axis(t.table_of("x")) if t.has("x") else y
    alpha = _axis(t.table_of("alpha"))
    t.finish()
    return (x, y, alpha)


def load_teleop_params(path: str | Path | None = None) -> TeleopParams:
    """Read a teleoperation file (None: the shipped one, the paper's values); every
    problem is a ConfigurationError naming the file and the key."""
    file = TELEOP_FILE if path is None else Path(path)
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigurationError(f"teleoperation file {str(file)!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigurationError(f"teleoperation file {str(file)!r}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"teleoperation file {str(file)!r} is not TOML: {exc}") from None
    try:
        p = Params(data)
        t = p.table_of("target")
        target = TargetDynamics(
            t.number("mass_kg", positive=True), t.number("inertia_kgm2", positive=True)
        )
        t.finish()
        s = p.table_of("slave")
        slave = SlaveSettings(
            s.number("length_m", positive=True),
            s.number("width_m", positive=True),
            s.number("mass_kg", positive=True),
            s.number("inertia_kgm2", positive=True),
            s.number("step_s", 0.0, nonnegative=True),
        )
        s.finish()
        two = _architecture(p, "two_channel")
        four = _architecture(p, "four_channel")
        p.finish()
    except (ParamError, ConfigurationError) as exc:
        raise ConfigurationError(f"teleoperation file {str(file)!r}: {exc}") from None
    return TeleopParams(target, slave, two, four, str(file))


def check_controller(name: Any) -> str:
    """``name`` if it is one of ``CONTROLLERS``, else a ConfigurationError listing them."""
    if name not in CONTROLLERS:
        raise ConfigurationError(
            f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}"
        )
    return name


# ---- the laws --------------------------------------------------------------------------------


def check_law(
    name: Any, device: DeviceModel, teleop: TeleopParams | str | Path | None = None
) -> TeleopParams | None:
    """Check, before any connection, that controller ``name`` can drive ``device``, and read
    its teleoperation file (None for ``direct``). DeviceError or ConfigurationError."""
    check_controller(name)
    if name == "direct":
        return None
    rows = getattr(device, "task_inertia_rows", None)
    if not callable(rows) or not callable(getattr(device, "hand_observer", None)):
        raise DeviceError(
            f"controller {name!r} needs a device with a dynamic model and a hand force "
            f"observer (the twin pantograph); device {device.name!r} has none: use "
            "--controller direct"
        )
    if device.task_dim != 3:
        raise DeviceError(f"controller {name!r} drives the x, y and alpha of a handle")
    return teleop if isinstance(teleop, TeleopParams) else load_teleop_params(teleop)


class ControlLaw:
    """What the controller calls every cycle instead of the scene (see the module
    docstring). ``wrench`` returns the handle wrench (N, N, N*m)."""

    name = ""

    def __init__(self, device: DeviceModel, params: TeleopParams) -> None:
        rows = device.task_inertia_rows  # type: ignore[attr-defined]
        self.device = device
        self.params = params
        self.target = params.target
        self._inertia = rows
        #: the last cycle's recording columns (``LAW_COLUMNS``)
        self.columns: tuple[float, ...] = (NAN,) * len(LAW_COLUMNS)

    def reset(self) -> None:
        """Forget the run's history (the next ``wrench`` starts afresh)."""

    def outlines(self) -> list[dict]:
        """What the live view draws beside the device (``LoopSnapshot.objects``): the
        slave's block as a closed polyline (m); nothing before the first cycle."""
        c = self.columns
        if not all(math.isfinite(v) for v in c[:3]):
            return []
        return [block_outline(self.params.slave, c[:3], "slave", "#ff9f40")]

    def wrench(
        self,
        q: Sequence[float],
        pose: Sequence[float],
        velocity: Sequence[float],
        hand: Sequence[float],
        dt: float,
        clamped: bool,
    ) -> tuple[float, float, float]:
        raise NotImplementedError


def block_outline(slave: SlaveSettings, pose, label: str, colour: str) -> dict:
    """The block of ``slave``'s size at ``pose`` (x, y, alpha) as a closed polyline."""
    x, y, a = pose
    c, s = math.cos(a), math.sin(a)
    hl, hw = 0.5 * slave.length_m, 0.5 * slave.width_m
    corners = [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw), (hl, hw)]
    points = [[x + c * u - s * v, y + s * u + c * v] for u, v in corners]
    return {"kind": "polyline", "points": points, "label": label, "colour": colour, "width": 2}


def _slave_block(params: TeleopParams):
    from host.rendering.slave import BlockParams

    s = params.slave
    return BlockParams(
        length_m=s.length_m, width_m=s.width_m, mass_kg=s.mass_kg, inertia_kgm2=s.inertia_kgm2
    )


class ImpedanceLaw(ControlLaw):
    """Interface control, and the scene's contact wrench on the block at the handle's pose
    fed straight back: M_t Xdd = F_h + F_env."""

    name = "impedance"

    def __init__(self, device: DeviceModel, params: TeleopParams, scene) -> None:
        super().__init__(device, params)
        from host.rendering.body_contact import BodyContacts

        block = _slave_block(params)
        self.contacts = BodyContacts(scene, block.length_m, block.width_m)

    def reset(self) -> None:
        self.contacts.reset()

    def outlines(self) -> list[dict]:
        c = self.columns
        if not all(math.isfinite(v) for v in c[:3]):
            return []
        return [block_outline(self.params.slave, c[:3], "tool", "#9fd0ff")]

    def wrench(self, q, pose, velocity, hand, dt, clamped):
        env = self.contacts.wrench(pose, velocity, dt)
        self.columns = (pose[0], pose[1], pose[2], -env[0], -env[1], -env[2])
        return interface_wrench(self._inertia(q), self.target, hand, env)


class TeleopLaw(ControlLaw):
    """Interface control and Lawrence's architecture (two- or four-channel) per axis
    between the master and the virtual slave; the slave starts at the master's pose."""

    def __init__(
        self,
        device: DeviceModel,
        params: TeleopParams,
        scene,
        architecture: str,
        rate_hz: float | None = None,
    ) -> None:
        self.name = architecture
        super().__init__(device, params)
        from host.rendering.body_contact import BodyContacts
        from host.rendering.slave import VirtualSlave

        self.axes = tuple(LawrenceAxis(g) for g in params.gains(architecture))
        step = params.slave.step_s
        if step <= 0.0:
            step = 1.0 / rate_hz if rate_hz else FREE_RUNNING_SLAVE_STEP_S
        self.step_s = step
        self._block = _slave_block(params)
        self._slave_cls = VirtualSlave
        self._contacts = BodyContacts(scene, self._block.length_m, self._block.width_m)
        self.slave = None
        self._master: tuple[float, float, float] | None = None
        self._carry = 0.0
        self._env = (0.0, 0.0, 0.0)  # the environment's wrench on the slave, last step

    #: the slave's contacts must keep omega h below this (semi-implicit Euler is stable up to 2)
    SLAVE_STABILITY_MARGIN = 1.0

    def slave_findings(self, scene) -> list[str]:
        """The stability guard's check when the scene acts on the slave, not on the device:
        each effect's declared stiffness K on the slave's corners (all four on one effect,
        each with the block's least effective mass there, 1 / (1/m + r^2/I)) must keep the
        contact's omega = sqrt(4 K / m_eff) times the slave's step h below
        ``SLAVE_STABILITY_MARGIN``. The device feels the slave through the channels, whose
        gains are the controller's design (Lawrence: for any passive environment)."""
        s = self.params.slave
        r2 = 0.25 * (s.length_m**2 + s.width_m**2)
        m_eff = 1.0 / (1.0 / s.mass_kg + r2 / s.inertia_kgm2)
        h = self.step_s
        out = []
        for effect in getattr(scene, "effects", ()):
            k = effect.stiffness_n_per_m
            if k is None or not k > 0.0:
                continue
            wh = math.sqrt(4.0 * k / m_eff) * h
            if wh >= self.SLAVE_STABILITY_MARGIN:
                k_max = (self.SLAVE_STABILITY_MARGIN / h) ** 2 * m_eff / 4.0
                out.append(
                    f"{type(effect).__name__} {effect.name!r}: K = {k:g} N/m on the "
                    f"{s.mass_kg:g} kg slave at its {1e3 * h:g} ms step gives omega h = "
                    f"{wh:.2f} (at most {self.SLAVE_STABILITY_MARGIN:g}); lower K below "
                    f"{k_max:.0f} N/m or the slave's step_s"
                )
        return out

    def outlines(self) -> list[dict]:
        out = super().outlines()
        if out and self._master is not None:
            out.insert(0, block_outline(self.params.slave, self._master, "master", "#9fd0ff"))
        return out

    def reset(self) -> None:
        self.slave = None
        self._master = None
        self._carry = 0.0
        self._env = (0.0, 0.0, 0.0)
        self._contacts.reset()
        for axis in self.axes:
            axis.reset()

    def wrench(self, q, pose, velocity, hand, dt, clamped):
        slave = self.slave
        if slave is None:  # the slave starts where the master is
            slave = self.slave = self._slave_cls(self._block, self._contacts, tuple(pose))
        f_e = (-self._env[0], -self._env[1], -self._env[2])
        v_s = slave.velocity
        master = [0.0, 0.0, 0.0]
        control = [0.0, 0.0, 0.0]
        for i, axis in enumerate(self.axes):
            out = axis.update(velocity[i], v_s[i], hand[i], f_e[i], dt, master_clamped=clamped)
            master[i] = out.master
            control[i] = out.slave
        self._advance(slave, control, dt)
        self._master = (pose[0], pose[1], pose[2])
        sp = slave.pose
        env = self._env
        self.columns = (sp[0], sp[1], sp[2], -env[0], -env[1], -env[2])
        return interface_wrench(self._inertia(q), self.target, hand, master)

    def _advance(self, slave, control, dt: float) -> None:
        """Advance the slave in fixed steps over the cycle's ``dt`` (remainder carried)."""
        h = self.step_s
        due = self._carry + dt
        n = int(due / h + 1e-9)
        self._carry = due - n * h
        if n > MAX_SLAVE_STEPS:
            n, self._carry = MAX_SLAVE_STEPS, 0.0
        wrench = tuple(control)
        for _ in range(n):
            self._env = slave.step(wrench, h).wrench


def make_law(
    name: str,
    device: DeviceModel,
    scene,
    teleop: TeleopParams | str | Path | None = None,
    rate_hz: float | None = None,
) -> ControlLaw | None:
    """The law called ``name`` (``CONTROLLERS``) for ``device`` over ``scene`` (None for
    ``direct``). ``teleop``: the teleoperation file or its parsed params (None: shipped)."""
    params = check_law(name, device, teleop)
    if params is None:
        return None
    if getattr(scene, "dim", 2) != 2:
        raise ConfigurationError(f"controller {name!r} needs a 2-D scene for the block")
    if name == "impedance":
        return ImpedanceLaw(device, params, scene)
    return TeleopLaw(device, params, scene, name, rate_hz)
