"""The MAX1203 ADC and what is wired to it (SPBS paper, sections 3.2 and 4.3).

The MAX1203 converts 8 channels, 12 bits over 0-5 V (one step 5 V / 4096 = 1.22 mV; a code is
the input divided by the step, rounded down, saturated to 0..4095). In the SPBS paper it reads the
gripper potentiometer and, for the experiments of section 4.3, the servo amplifiers' current
monitor outputs through a low-pass filter circuit, to measure motor torque.

Emulated wiring (the paper gives no scale, filter or channel map; these are configuration):
- channels 0-3: amplifier 0-3's current monitor, through a first-order RC low-pass filter
  (time constant ``current_monitor_filter_tau_s``, 1 ms: a 160 Hz corner, well above the
  operator's motion, well below the 1 kHz loop) and a level shift that centres zero current at
  2.5 V: volts = 2.5 V + 0.1 V/A x i_filtered, so the 25A8's +/-25 A peak spans 0-5 V and one
  code is 12.2 mA;
- channel 4: the gripper potentiometer's wiper (a configured voltage, or the operator's);
- channels 5-7: not connected, they read ``unconnected_v``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from protocol.errors import ConfigurationError

#: MAX1203 resolution
MAX1203_BITS = 12
#: MAX1203 input span (V), 0 to this
MAX1203_FULL_SCALE_V = 5.0
#: MAX1203 input channels
MAX1203_CHANNELS = 8
#: current monitor scale at the ADC input, after the level shift (V per A)
CURRENT_MONITOR_V_PER_A = 0.1
#: ADC input voltage at zero current (V)
CURRENT_MONITOR_OFFSET_V = 2.5
#: the current monitor's low-pass filter time constant (s)
CURRENT_MONITOR_FILTER_TAU_S = 1.0e-3
#: gripper potentiometer wiper at mid-travel (V)
GRIPPER_DEFAULT_V = 2.5


@dataclass(frozen=True, slots=True)
class AdcConfig:
    """The MAX1203 and its channel map (defaults: see the module docstring)."""

    bits: int = MAX1203_BITS
    full_scale_v: float = MAX1203_FULL_SCALE_V
    channels: int = MAX1203_CHANNELS
    current_monitor_channels: tuple[int, ...] = (0, 1, 2, 3)
    gripper_channel: int = 4
    current_monitor_v_per_a: float = CURRENT_MONITOR_V_PER_A
    current_monitor_offset_v: float = CURRENT_MONITOR_OFFSET_V
    current_monitor_filter_tau_s: float = CURRENT_MONITOR_FILTER_TAU_S
    unconnected_v: float = 0.0

    def __post_init__(self) -> None:
        if not 1 <= self.bits <= 24:
            raise ConfigurationError(f"ADC bits must be in 1..24, got {self.bits}")
        if not (math.isfinite(self.full_scale_v) and self.full_scale_v > 0):
            raise ConfigurationError(f"ADC full scale must be positive, got {self.full_scale_v}")
        used = (*self.current_monitor_channels, self.gripper_channel)
        if len(set(used)) != len(used) or not all(0 <= c < self.channels for c in used):
            raise ConfigurationError(
                f"ADC channel map {used} must be distinct channels 0..{self.channels - 1}"
            )
        if not (
            math.isfinite(self.current_monitor_filter_tau_s)
            and self.current_monitor_filter_tau_s > 0
        ):
            raise ConfigurationError("the current monitor filter time constant must be positive")

    @property
    def lsb_v(self) -> float:
        """One code step (5 V / 4096)."""
        return self.full_scale_v / (1 << self.bits)

    @property
    def max_code(self) -> int:
        return (1 << self.bits) - 1

    def code_for(self, volts: float) -> int:
        """The conversion of one input voltage: floor(v / step), saturated; NaN reads 0."""
        x = volts / self.lsb_v
        if not x > 0.0:  # also NaN
            return 0
        if x >= self.max_code:
            return self.max_code
        return int(x)

    def code_to_volts(self, code: int) -> float:
        """The input voltage at the bottom of a code's step."""
        return code * self.lsb_v

    def monitor_volts(self, current_a: float) -> float:
        """The ADC input voltage for a (filtered) amplifier current."""
        return self.current_monitor_offset_v + self.current_monitor_v_per_a * current_a

    def monitor_current_a(self, volts: float) -> float:
        """Invert ``monitor_volts`` (what a host would do with the reading)."""
        return (volts - self.current_monitor_offset_v) / self.current_monitor_v_per_a


class CurrentMonitorFilter:
    """First-order low-pass of each amplifier's output current, advanced exactly for a
    current held constant over ``dt`` (so the reading does not depend on the call rate)."""

    __slots__ = ("filtered_a", "tau_s")

    def __init__(self, channels: int, tau_s: float = CURRENT_MONITOR_FILTER_TAU_S) -> None:
        self.tau_s = tau_s
        self.filtered_a = [0.0] * channels

    def advance(self, dt_s: float, currents_a: Sequence[float]) -> None:
        """Filter ``currents_a`` (held over ``dt_s``) into ``filtered_a``."""
        if not dt_s > 0.0:
            return
        alpha = 1.0 - math.exp(-dt_s / self.tau_s)
        y = self.filtered_a
        for i, u in enumerate(currents_a):
            y[i] += alpha * (u - y[i])


class Max1203:
    """The converter: volts in, codes out."""

    __slots__ = ("config",)

    def __init__(self, config: AdcConfig | None = None) -> None:
        self.config = config if config is not None else AdcConfig()

    def convert(self, volts: Sequence[float]) -> tuple[int, ...]:
        """One code per channel."""
        code_for = self.config.code_for
        return tuple(code_for(v) for v in volts)
