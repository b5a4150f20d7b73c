"""The emulated box's hardware assembled for one device: the only interface the firmware uses
(SPBS paper, section 3.2; docs/design.md).

Signal path per channel (4 channels, whatever the device uses):

    volts -> MAX525 DAC (12-bit code, quantised) -> 25A8 amplifier (A/V gain, current limit,
    I^2 t fold-back) -> motor (Kt) -> joint torque (DeviceModel.currents_to_joint_torques)
    -> plant (mechanism + operator's hand) -> joint angles -> quadrature decoders (16-bit)

and the amplifiers' current monitors -> low-pass filter -> MAX1203 ADC channels 0-3, the
gripper potentiometer -> channel 4. Channels beyond the device's joints go through the DAC and
an amplifier (configured like channel 0's: the box has four identical amplifiers) so that
status reports them, but drive nothing, and their decoders read zero.

Time is passed in: ``advance(now)`` runs the plant, the amplifiers' I^2 t models and the
current-monitor filters up to ``now``; the first call starts the clock (or pass ``start_s``).
A new command takes effect from the plant's next sub-step. The inputs are converted once per
instant: the first ``read_counts`` (``read_adc``) after the board moved latches the decoders
(converts the ADC), and further reads until it moves again return the same values, as the
firmware's ``BoardLike`` says. Plain floats and tuples on the per-packet path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

from das_emulator.hardware.adc import (
    GRIPPER_DEFAULT_V,
    AdcConfig,
    CurrentMonitorFilter,
    Max1203,
)
from das_emulator.hardware.amplifier import AMC_25A8, AmplifierRating, CurrentAmplifier
from das_emulator.hardware.dac import DacConfig, Max525
from das_emulator.hardware.motor import MAXON_TERMINAL_RESISTANCE_OHM, MotorConfig
from das_emulator.hardware.quadrature import DECODER_CHANNELS, QuadratureDecoders
from das_emulator.plant.kinds import DEFAULT_PLANT, make_plant
from das_emulator.plant.operator import DEFAULT_OPERATOR, Operator, make_operator
from das_emulator.plant.params import PlantParams, load_plant_params
from devices.base import DeviceModel
from devices.pantograph import WorkspaceRectangle
from devices.registry import DEFAULT_DEVICE, load_device
from protocol.errors import ConfigurationError

#: motor channels of the box (DAC channels, amplifiers, decoders)
BOARD_CHANNELS = DECODER_CHANNELS


@dataclass(frozen=True, slots=True)
class BoardConfig:
    """The box's electronics (defaults: the SPBS paper, section 3.2)."""

    dac: DacConfig = field(default_factory=DacConfig)
    adc: AdcConfig = field(default_factory=AdcConfig)
    amplifier: AmplifierRating = AMC_25A8
    motor_resistance_ohm: float = MAXON_TERMINAL_RESISTANCE_OHM
    #: the gripper potentiometer's wiper when the operator does not set it (V)
    gripper_v: float = GRIPPER_DEFAULT_V

    def __post_init__(self) -> None:
        if self.dac.channels != BOARD_CHANNELS:
            raise ConfigurationError(
                f"the box has {BOARD_CHANNELS} DAC channels, got {self.dac.channels}"
            )
        if len(self.adc.current_monitor_channels) != BOARD_CHANNELS:
            raise ConfigurationError(f"the ADC map needs {BOARD_CHANNELS} current-monitor channels")
        if not math.isfinite(self.gripper_v):
            raise ConfigurationError(f"gripper voltage must be finite, got {self.gripper_v}")


#: the box of a device family whose paper used another one than the SPBS paper's: HIPHAD's is a
#: Humusoft MF624 (the HIPHAD paper, section 4: +/-10 V outputs into 1 A/V amplifiers; 14-bit
#: from the card's datasheet). Through the MAX525's +/-2.5 V the 45.5 mN*m/A motors would
#: reach 0.11 N*m, a third of the platform's 0.3 N*m weight load.
BOARD_OF_FAMILY: dict[str, BoardConfig] = {
    "hiphad": BoardConfig(dac=DacConfig(bits=14, reference_v=10.0)),
}


def _encoder_offsets(offsets: Sequence[int] | None, n_joints: int) -> tuple[int, ...] | None:
    """``offsets`` (one whole number of counts per wired channel, at most one per joint)
    padded to the box's channels; None for none or all zero."""
    if offsets is None:
        return None
    if not 1 <= len(offsets) <= n_joints or not all(
        isinstance(o, int) and not isinstance(o, bool) for o in offsets
    ):
        raise ConfigurationError(
            f"encoder offsets must be 1..{n_joints} whole numbers of counts (one per joint), "
            f"got {list(offsets)!r}"
        )
    padded = tuple(offsets) + (0,) * (BOARD_CHANNELS - len(offsets))
    return padded if any(padded) else None


class _OffsetDecoders(QuadratureDecoders):
    """Decoders whose registers read ``offsets`` more than the shaft's counts until the
    push-button (``reset``) clears them."""

    def __init__(self, encoders, offsets: Sequence[int]) -> None:
        super().__init__(encoders)
        self._zero = [-o for o in offsets]


@runtime_checkable
class _Walled(Protocol):
    """A device whose tip moves in a mechanically limited rectangle (the Pantograph's)."""

    workspace: WorkspaceRectangle


def _workspace_of(device: DeviceModel) -> tuple[float, float, float, float] | None:
    """The device's mechanically limited rectangle (x_left, x_right, y_bottom, y_top, m) for
    the ``edges`` operator, or None (a device without one)."""
    if not (isinstance(device, _Walled) and isinstance(device.workspace, WorkspaceRectangle)):
        return None
    ws = device.workspace
    return (ws.x_left_m, ws.x_right_m, ws.y_bottom_m, ws.y_top_m)


class Board:
    """DAC, amplifiers, motors, decoders, ADC and plant of one emulated box and device."""

    def __init__(
        self,
        device: str | Path | DeviceModel = DEFAULT_DEVICE,
        operator: str | Operator = DEFAULT_OPERATOR,
        *,
        config: BoardConfig | None = None,
        plant_params: PlantParams | str | Path | None = None,
        initial_joints: Sequence[float] | None = None,
        start_s: float | None = None,
        plant: str = DEFAULT_PLANT,
        keep_up: bool = False,
        encoder_offsets: Sequence[int] | None = None,
        encoder_noise_counts: float = 0.0,
        backlash: float = 0.0,
        encoder_seed: int = 0,
    ) -> None:
        self.device: DeviceModel = (
            device if isinstance(device, DeviceModel) else load_device(device)
        )
        dev = self.device
        if not 1 <= dev.n_joints <= BOARD_CHANNELS:
            raise ConfigurationError(
                f"device {dev.name!r} has {dev.n_joints} joints; the box drives 1..{BOARD_CHANNELS}"
            )
        family = str(dev.params.get("family", dev.name))
        self.config = config if config is not None else BOARD_OF_FAMILY.get(family, BoardConfig())
        cfg = self.config
        params = (
            plant_params
            if isinstance(plant_params, PlantParams)
            else load_plant_params(dev, plant_params)
        )
        self.operator = make_operator(
            operator,
            dev.task_dim,
            params.wall_push,
            device=dev.params.get("name", dev.name),
            workspace=_workspace_of(dev),
        )
        self.plant = make_plant(
            plant, dev, params, self.operator, initial_joints=initial_joints, keep_up=keep_up
        )
        self.plant.hold_operator()
        self._n = dev.n_joints

        actuators = list(dev.actuators) + [dev.actuators[0]] * (BOARD_CHANNELS - self._n)
        rating = cfg.amplifier
        self.amplifiers = tuple(
            CurrentAmplifier(
                a.amplifier_gain_a_per_v, min(a.current_limit_a, rating.peak_current_a), rating
            )
            for a in actuators
        )
        self.motors = tuple(
            MotorConfig(a.torque_constant_nm_per_a, cfg.motor_resistance_ohm) for a in actuators
        )
        # motor shaft rad/s per joint unit/s (direction-free: torque and speed share a sign)
        self._motor_speed_per_joint = tuple(e.motor_radians_per_unit for e in dev.encoders) + (
            0.0,
        ) * (BOARD_CHANNELS - self._n)
        self.dac = Max525(cfg.dac)
        #: counts added to each decoder register until the push-button: the unknown count an
        #: incremental encoder starts from, which homing (the HIPHAD paper, section 4) finds
        self.encoder_offsets = _encoder_offsets(encoder_offsets, self._n)
        self.decoders = (
            QuadratureDecoders(dev.encoders)
            if self.encoder_offsets is None
            else _OffsetDecoders(dev.encoders, self.encoder_offsets)
        )
        if encoder_noise_counts or backlash:  # sensing imperfections (hardware.quadrature)
            self.decoders.set_imperfections(
                noise_counts=encoder_noise_counts, backlash=backlash, seed=encoder_seed
            )
        self.adc = Max1203(cfg.adc)
        self.current_monitor = CurrentMonitorFilter(
            BOARD_CHANNELS, cfg.adc.current_monitor_filter_tau_s
        )
        self._last_s: float | None = None
        #: the inputs as latched since the board last moved (None: to be read afresh)
        self._counts: tuple[int, int, int, int] | None = None
        self._adc_codes: tuple[int, ...] | None = None
        if start_s is not None:
            self.advance(start_s)

    @classmethod
    def from_device(
        cls,
        device: str | Path | DeviceModel = DEFAULT_DEVICE,
        operator: str | Operator = DEFAULT_OPERATOR,
        **kwargs,
    ) -> Board:
        """The same as the constructor (kept for symmetry with the other factories)."""
        return cls(device, operator, **kwargs)

    @property
    def device_name(self) -> str | None:
        """The device's name as its parameter table gives it (for a user's TOML file, that
        file's ``name``, else its stem), or the model's registry name; what the box reports in
        ``hello_reply``."""
        name = self.device.params.get("name", self.device.name)
        return str(name) if name else None

    # ---- time ---------------------------------------------------------------------------

    def advance(self, now: float) -> None:
        """Run the plant, the I^2 t models and the current-monitor filters up to ``now``
        (a non-finite ``now``, or one earlier than the last, changes nothing)."""
        if not math.isfinite(now):
            return
        last = self._last_s
        if last is None:
            self._last_s = now
            self._moved()
            self.plant.advance(now)
            return
        dt = now - last
        if not dt > 0.0:  # time stands still, runs back or is NaN
            return
        self._last_s = now
        self._moved()
        self.plant.advance(now)
        amps = self.amplifiers
        self.current_monitor.advance(dt, [a.output_current_a for a in amps])
        changed = False
        for a in amps:
            if a.advance(dt):
                changed = True
        if changed:
            self._push_torques()

    def _moved(self) -> None:
        """The plant, the filters and the operator move on: the inputs must be read afresh."""
        self._counts = None
        self._adc_codes = None

    @property
    def time_s(self) -> float | None:
        """The last time advanced to (None before the first call)."""
        return self._last_s

    # ---- outputs ------------------------------------------------------------------------

    def apply_volts(self, volts: Sequence[float], now: float, *, advance: bool = True) -> None:
        """Four commands in V at the amplifiers' differential inputs: advance to ``now``,
        quantise in the DAC, drive the amplifiers, torque the plant. With ``advance=False``
        the command takes effect from the time the plant was last advanced to (the servers
        advance the plant after replying, off the critical path of the loop)."""
        if advance:
            self.advance(now)
        self.plant.start_operator()  # the operator starts when the haptic loop does
        quantised = self.dac.write(volts)
        for a, v in zip(self.amplifiers, quantised, strict=True):
            a.drive(v)
        self._push_torques()

    def zero_outputs(self, now: float) -> None:
        """All four DAC channels to zero volts: zero current."""
        self.advance(now)
        for a, v in zip(self.amplifiers, self.dac.write_zero(), strict=True):
            a.drive(v)
        self._push_torques()

    def _push_torques(self) -> None:
        amps = self.amplifiers
        currents = [amps[i].output_current_a for i in range(self._n)]
        self.plant.set_joint_torques(self.device.currents_to_joint_torques(currents))

    @property
    def dac_codes(self) -> tuple[int, ...]:
        return self.dac.codes

    @property
    def applied_volts(self) -> tuple[float, ...]:
        """The quantised differential volts the amplifiers see."""
        return self.dac.differential_v

    @property
    def commanded_current_a(self) -> tuple[float, ...]:
        """Gain x applied (quantised) volts, per channel."""
        return tuple(a.commanded_current_a for a in self.amplifiers)

    @property
    def output_current_a(self) -> tuple[float, ...]:
        """What reaches each motor after the current limit and fold-back."""
        return tuple(a.output_current_a for a in self.amplifiers)

    @property
    def clamped_channels(self) -> tuple[bool, ...]:
        return tuple(a.clamped for a in self.amplifiers)

    @property
    def clamped(self) -> bool:
        """At least one channel's command exceeded its current limit and was clamped."""
        a0, a1, a2, a3 = self.amplifiers  # read per sample: no generator
        return a0.clamped or a1.clamped or a2.clamped or a3.clamped

    @property
    def folding_back_channels(self) -> tuple[bool, ...]:
        return tuple(a.folding_back for a in self.amplifiers)

    @property
    def folding_back(self) -> bool:
        """At least one amplifier's I^2 t model is folding its output back."""
        a0, a1, a2, a3 = self.amplifiers
        return a0.folding_back or a1.folding_back or a2.folding_back or a3.folding_back

    @property
    def thermal_load(self) -> tuple[float, ...]:
        """Each I^2 t accumulator as a fraction of its budget (1 = folding back)."""
        return tuple(a.thermal_load for a in self.amplifiers)

    @property
    def current_limit_a(self) -> tuple[float, ...]:
        return tuple(a.current_limit_a for a in self.amplifiers)

    def set_current_limits(self, limits_a: Sequence[float]) -> None:
        """One limit per channel (A), each 0..the amplifier's peak rating;
        ``ConfigurationError`` (and nothing changed) otherwise."""
        if len(limits_a) != BOARD_CHANNELS:
            raise ConfigurationError(f"need {BOARD_CHANNELS} current limits, got {len(limits_a)}")
        for ch, (a, limit) in enumerate(zip(self.amplifiers, limits_a, strict=True)):
            peak = a.rating.peak_current_a
            if not isinstance(limit, int | float) or not 0.0 <= limit <= peak:
                raise ConfigurationError(
                    f"channel {ch}: current limit {limit!r} A is outside 0..{peak} A "
                    "(the amplifier's peak rating)"
                )
        for a, limit in zip(self.amplifiers, limits_a, strict=True):
            a.set_current_limit(float(limit))
        self._push_torques()

    @property
    def motor_torque_nm(self) -> tuple[float, ...]:
        """Shaft torque of each motor."""
        return tuple(
            m.torque_nm(a.output_current_a)
            for m, a in zip(self.motors, self.amplifiers, strict=True)
        )

    @property
    def terminal_voltage_v(self) -> tuple[float, ...]:
        """Each motor's terminal voltage, R i + Ke w (reported, not simulated)."""
        qd = self.plant.joint_velocities + (0.0,) * (BOARD_CHANNELS - self._n)
        return tuple(
            m.terminal_voltage_v(a.output_current_a, k * w)
            for m, a, k, w in zip(
                self.motors, self.amplifiers, self._motor_speed_per_joint, qd, strict=True
            )
        )

    # ---- inputs -------------------------------------------------------------------------

    def read_counts(self) -> tuple[int, int, int, int]:
        """The four 16-bit decoder registers at the plant's present position (latched by the
        first read since the board moved)."""
        counts = self._counts
        if counts is None:
            self.decoders.sample(self.plant.joint_positions)
            counts = self._counts = self.decoders.read()
        return counts

    def reset_counters(self) -> None:
        """The push-button: the present position reads zero from now on."""
        self.decoders.sample(self.plant.joint_positions)
        self.decoders.reset()
        self._counts = self.decoders.read()

    def adc_volts(self) -> tuple[float, ...]:
        """The eight ADC input voltages (before conversion)."""
        cfg = self.config.adc
        volts = [cfg.unconnected_v] * cfg.channels
        filtered = self.current_monitor.filtered_a
        for i, ch in enumerate(cfg.current_monitor_channels):
            volts[ch] = cfg.monitor_volts(filtered[i])
        gripper = self.plant.gripper_v()
        volts[cfg.gripper_channel] = self.config.gripper_v if gripper is None else gripper
        return tuple(volts)

    def read_adc(self) -> tuple[int, ...]:
        """The eight MAX1203 codes (12 bits; converted by the first read since the board
        moved)."""
        codes = self._adc_codes
        if codes is None:
            codes = self._adc_codes = self.adc.convert(self.adc_volts())
        return codes

    # ---- for tests and the dashboard ----------------------------------------------------

    @property
    def joint_positions(self) -> tuple[float, ...]:
        return self.plant.joint_positions

    @property
    def joint_velocities(self) -> tuple[float, ...]:
        return self.plant.joint_velocities

    def tip(self) -> tuple[float, ...]:
        """The device's tip (m) at the plant's present position (the multibody model's own
        tip site; the per-joint plant uses the device model's kinematics)."""
        return self.plant.tip()

    def plant_counters(self) -> dict[str, float]:
        """The physics' counters (``status_reply.plant``)."""
        return self.plant.counters()

    @property
    def hand_force(self) -> tuple[float, ...]:
        """The operator's force on the tip (N)."""
        return self.plant.hand_force
