"""The AMC 25A8 servo amplifiers in current mode (SPBS paper, section 3.2).

Each amplifier turns its differential input (V) into motor current (A) through its
transconductance, the device's ``ActuatorSpec.amplifier_gain_a_per_v``. The output is clamped
to the configured current limit (default ``ActuatorSpec.current_limit_a``: for the SPBS the
100 mNm software torque limit over 19.4 mNm/A = 5.15 A), which can never be set above the
25A8's 25 A peak rating.

Heating (docs/design.md, "Safety"): an I^2 t accumulator integrates (i^2 - i_cont^2) dt, never
below zero. The 25A8 delivers its peak current for about 2 s, so its budget is
(i_peak^2 - i_cont^2) * 2 s. When the accumulator reaches the budget the output folds back to
the continuous rating (12.5 A, as the SPBS paper configured it); it recovers once the
accumulator has cooled below ``recovery_fraction`` of the budget (at zero current, half the
25A8 budget cools in 3 s).

The amplifier is safe on its own: a NaN input gives zero current, an infinite or huge one the
limit; the output is always finite and within the limit, whatever arrives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.errors import ConfigurationError

#: 25A8 peak current rating (A)
AMC_25A8_PEAK_CURRENT_A = 25.0
#: 25A8 continuous current, as the SPBS paper configured the amplifiers (A)
AMC_25A8_CONTINUOUS_CURRENT_A = 12.5
#: how long the 25A8 sustains its peak current before folding back (s)
AMC_25A8_PEAK_TIME_S = 2.0
#: fold-back ends when the I^2 t accumulator falls below this fraction of its budget
AMC_25A8_RECOVERY_FRACTION = 0.5


@dataclass(frozen=True, slots=True)
class AmplifierRating:
    """The current ratings and thermal budget of one amplifier (default: AMC 25A8)."""

    peak_current_a: float = AMC_25A8_PEAK_CURRENT_A
    continuous_current_a: float = AMC_25A8_CONTINUOUS_CURRENT_A
    peak_time_s: float = AMC_25A8_PEAK_TIME_S
    recovery_fraction: float = AMC_25A8_RECOVERY_FRACTION

    def __post_init__(self) -> None:
        if not (0 < self.continuous_current_a <= self.peak_current_a < math.inf):
            raise ConfigurationError(
                "amplifier ratings need 0 < continuous <= peak current, got "
                f"{self.continuous_current_a} A and {self.peak_current_a} A"
            )
        if not (0 < self.peak_time_s < math.inf):
            raise ConfigurationError(f"peak time must be positive, got {self.peak_time_s} s")
        if not 0 <= self.recovery_fraction < 1:
            raise ConfigurationError(
                f"recovery fraction must be in [0, 1), got {self.recovery_fraction}"
            )

    @property
    def i2t_budget_a2s(self) -> float:
        """The accumulated (i^2 - i_cont^2) dt at which the output folds back (A^2 s)."""
        budget = (self.peak_current_a**2 - self.continuous_current_a**2) * self.peak_time_s
        # an amplifier rated peak == continuous can never fold back; keep the division safe
        return budget if budget > 0 else math.inf


AMC_25A8 = AmplifierRating()


class CurrentAmplifier:
    """One current-mode amplifier: ``drive(volts)`` sets the input, ``advance(dt)`` heats it.

    ``commanded_current_a`` is gain x input (0 for NaN), ``output_current_a`` what reaches the
    motor, ``clamped`` whether the command exceeded the current limit (or was NaN),
    ``folding_back`` whether the I^2 t model limits the output to the continuous rating.
    """

    __slots__ = (
        "_limit_a",
        "_nan_input",
        "clamped",
        "commanded_current_a",
        "folding_back",
        "gain_a_per_v",
        "i2t_a2s",
        "input_v",
        "output_current_a",
        "rating",
    )

    def __init__(
        self,
        gain_a_per_v: float,
        current_limit_a: float | None = None,
        rating: AmplifierRating = AMC_25A8,
    ) -> None:
        if not (math.isfinite(gain_a_per_v) and gain_a_per_v > 0):
            raise ConfigurationError(f"amplifier gain must be positive A/V, got {gain_a_per_v}")
        self.rating = rating
        self.gain_a_per_v = float(gain_a_per_v)
        self._limit_a = rating.peak_current_a
        self.input_v = 0.0
        self.commanded_current_a = 0.0
        self.output_current_a = 0.0
        self.clamped = False
        self._nan_input = False
        self.folding_back = False
        self.i2t_a2s = 0.0
        self.set_current_limit(
            rating.peak_current_a if current_limit_a is None else current_limit_a
        )

    @property
    def current_limit_a(self) -> float:
        """The configured limit (A); the output may be lower while folding back."""
        return self._limit_a

    def set_current_limit(self, limit_a: float) -> None:
        """Configure the limit; ``ConfigurationError`` unless 0 <= limit <= the peak rating."""
        if not (0.0 <= limit_a <= self.rating.peak_current_a):  # also rejects NaN
            raise ConfigurationError(
                f"current limit {limit_a!r} A is outside 0..{self.rating.peak_current_a} A "
                "(the amplifier's peak rating)"
            )
        self._limit_a = float(limit_a)
        self._update_output()

    @property
    def effective_limit_a(self) -> float:
        """The limit in force now: the configured one, or the continuous rating if lower
        while folding back."""
        if self.folding_back:
            return min(self._limit_a, self.rating.continuous_current_a)
        return self._limit_a

    @property
    def thermal_load(self) -> float:
        """The I^2 t accumulator as a fraction of its budget (1 = folding back)."""
        return self.i2t_a2s / self.rating.i2t_budget_a2s

    def drive(self, differential_v: float) -> float:
        """Set the differential input (V); returns the output current (A)."""
        self.input_v = differential_v
        commanded = self.gain_a_per_v * differential_v
        self._nan_input = commanded != commanded
        if self._nan_input:  # NaN in, nothing out
            commanded = 0.0
        self.commanded_current_a = commanded
        self._update_output()
        return self.output_current_a

    def _update_output(self) -> None:
        limit = self.effective_limit_a
        i = self.commanded_current_a
        if i > limit:
            i = limit
        elif i < -limit:
            i = -limit
        self.output_current_a = i
        self.clamped = self._nan_input or abs(self.commanded_current_a) > self._limit_a

    def advance(self, dt_s: float) -> bool:
        """Integrate the I^2 t model over ``dt_s`` with the present output held; returns
        True if the output changed (fold-back started or ended)."""
        if not dt_s > 0.0:  # also NaN
            return False
        rating = self.rating
        i = self.output_current_a
        acc = self.i2t_a2s + (i * i - rating.continuous_current_a**2) * dt_s
        self.i2t_a2s = acc if acc > 0.0 else 0.0
        budget = rating.i2t_budget_a2s
        if self.folding_back:
            fold = self.i2t_a2s > rating.recovery_fraction * budget
        else:
            fold = self.i2t_a2s >= budget
        if fold == self.folding_back:
            return False
        self.folding_back = fold
        before = self.output_current_a
        self._update_output()
        return self.output_current_a != before

    def zero(self) -> None:
        """Input to 0 V (the firmware's zero outputs)."""
        self.drive(0.0)
