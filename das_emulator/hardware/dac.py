"""The MAX525 DAC feeding the servo amplifiers' differential inputs (SPBS paper, section 3.2).

The MAX525 has four 12-bit channels written over QSPI, each 0 V to 5 V. Its transfer function
is ``VOUT = 2 * VREF * code / 4096`` (output amplifiers at a gain of 2 with a 2.5 V reference,
the Maxim datasheet's rail-to-rail circuit), so one step is 5 V / 4096 = 1.22 mV.

The SPBS paper says only that the amplifier takes a differential pair whose sign is the
direction and whose amplitude is the torque. The choice made here for the emulated wiring:
the pair is (DAC output, 2.5 V reference), the reference being the DAC's own REFIN, so

    differential volts = code * 5 V / 4096 - 2.5 V

Mid-code 2048 is exactly 0 V (a zero command gives zero current), the range is -2.5 V at code
0 to +2.5 V - 1 step at code 4095, and every command is quantised to a step. The emulator
applies the quantised value, never the float it was sent. Out-of-range commands saturate;
NaN (which the firmware rejects before it gets here) writes mid-code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from protocol.errors import ConfigurationError

#: MAX525 resolution
MAX525_BITS = 12
#: MAX525 reference input (V); also the amplifier's negative input
MAX525_REFERENCE_V = 2.5
#: MAX525 output amplifier gain (0-5 V full scale with a 2.5 V reference)
MAX525_OUTPUT_GAIN = 2.0
#: MAX525 channels (one per servo amplifier)
MAX525_CHANNELS = 4


@dataclass(frozen=True, slots=True)
class DacConfig:
    """A MAX525 wired as the amplifiers' command source (defaults: the SPBS paper, section 3.2)."""

    bits: int = MAX525_BITS
    reference_v: float = MAX525_REFERENCE_V
    output_gain: float = MAX525_OUTPUT_GAIN
    channels: int = MAX525_CHANNELS

    def __post_init__(self) -> None:
        if not 1 <= self.bits <= 24:
            raise ConfigurationError(f"DAC bits must be in 1..24, got {self.bits}")
        if not (math.isfinite(self.reference_v) and self.reference_v > 0):
            raise ConfigurationError(
                f"DAC reference must be a positive voltage, got {self.reference_v}"
            )
        if not (math.isfinite(self.output_gain) and self.output_gain > 0):
            raise ConfigurationError(f"DAC output gain must be positive, got {self.output_gain}")
        if self.channels < 1:
            raise ConfigurationError(f"DAC channels must be positive, got {self.channels}")

    @property
    def full_scale_v(self) -> float:
        """Output span, 0 V to this (5 V)."""
        return self.reference_v * self.output_gain

    @property
    def lsb_v(self) -> float:
        """One code step (5 V / 4096)."""
        return self.full_scale_v / (1 << self.bits)

    @property
    def max_code(self) -> int:
        return (1 << self.bits) - 1

    @property
    def zero_code(self) -> int:
        """The code whose output equals the reference: zero differential volts (2048)."""
        return round(self.reference_v / self.lsb_v)

    @property
    def min_differential_v(self) -> float:
        return self.code_to_differential_v(0)

    @property
    def max_differential_v(self) -> float:
        return self.code_to_differential_v(self.max_code)

    def code_for(self, differential_v: float) -> int:
        """The code the firmware writes for a command in differential volts: nearest step,
        saturated to 0..max_code; NaN writes the zero code."""
        x = differential_v * (1.0 / self.lsb_v) + self.zero_code  # as Max525.write
        if x != x:  # NaN
            return self.zero_code
        if x >= self.max_code:
            return self.max_code
        if x <= 0.0:
            return 0
        return int(x + 0.5)

    def code_to_output_v(self, code: int) -> float:
        """The pin voltage for a code (0 V .. 5 V - 1 step)."""
        return code * self.lsb_v

    def code_to_differential_v(self, code: int) -> float:
        """The amplifier's differential input for a code: output minus reference."""
        return (code - self.zero_code) * self.lsb_v


class Max525:
    """The four DAC registers. ``write`` quantises and returns what the amplifiers see."""

    __slots__ = ("_codes", "_inv_lsb", "_lsb", "_max_code", "_volts", "_zero", "config")

    def __init__(self, config: DacConfig | None = None) -> None:
        self.config = cfg = config if config is not None else DacConfig()
        # the config's derived constants, computed once for the per-packet path
        self._lsb = cfg.lsb_v
        self._inv_lsb = 1.0 / cfg.lsb_v
        self._zero = cfg.zero_code
        self._max_code = cfg.max_code
        self._codes = [self._zero] * cfg.channels
        self._volts = [0.0] * cfg.channels

    def write(self, differential_v: Sequence[float]) -> tuple[float, ...]:
        """Write one command per channel (V); returns the quantised differential volts.
        Same rule as ``DacConfig.code_for``: nearest step, saturated, NaN to the zero code."""
        if len(differential_v) != len(self._codes):
            raise ConfigurationError(
                f"the DAC has {len(self._codes)} channels, got {len(differential_v)}"
            )
        codes, volts = self._codes, self._volts
        zero, top, inv_lsb, lsb = self._zero, self._max_code, self._inv_lsb, self._lsb
        for i, v in enumerate(differential_v):
            x = v * inv_lsb + zero
            if x != x:  # NaN
                code = zero
            elif x >= top:
                code = top
            elif x <= 0.0:
                code = 0
            else:
                code = int(x + 0.5)
            codes[i] = code
            volts[i] = (code - zero) * lsb
        return tuple(volts)

    def write_zero(self) -> tuple[float, ...]:
        """Every channel to the zero code."""
        for i in range(len(self._codes)):
            self._codes[i] = self._zero
            self._volts[i] = 0.0
        return tuple(self._volts)

    @property
    def codes(self) -> tuple[int, ...]:
        """The register contents (12-bit codes)."""
        return tuple(self._codes)

    @property
    def output_v(self) -> tuple[float, ...]:
        """The pin voltages, 0-5 V."""
        return tuple(c * self._lsb for c in self._codes)

    @property
    def differential_v(self) -> tuple[float, ...]:
        """The quantised differential volts the amplifiers see."""
        return tuple(self._volts)
