"""The Maxon DC brush motors (SPBS paper, section 3.2).

Torque is the torque constant times the armature current (19.4 mNm/A for the SPBS's Maxon
motors; in SI the back-EMF constant equals it, 0.0194 V s/rad). The terminal voltage is
reported, not simulated (the amplifier is a current source): V = R i + Ke w, with the rated
terminal resistance 0.334 ohm. The SPBS paper's worked example: 23.2 mNm -> 1.2 A -> 0.4 V stalled.
Speeds here are of the motor shaft (rad/s), before any transmission.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.errors import ConfigurationError

#: Maxon motor of the SPBS: torque constant (N*m/A)
MAXON_TORQUE_CONSTANT_NM_PER_A = 0.0194
#: rated terminal resistance (ohm)
MAXON_TERMINAL_RESISTANCE_OHM = 0.334
#: stall torque rating (N*m), reported only
MAXON_STALL_TORQUE_NM = 0.872


@dataclass(frozen=True, slots=True)
class MotorConfig:
    """One DC brush motor's electrical constants (default: the SPBS's Maxon motors)."""

    torque_constant_nm_per_a: float = MAXON_TORQUE_CONSTANT_NM_PER_A
    terminal_resistance_ohm: float = MAXON_TERMINAL_RESISTANCE_OHM
    stall_torque_nm: float = MAXON_STALL_TORQUE_NM

    def __post_init__(self) -> None:
        for label, value in (
            ("torque constant", self.torque_constant_nm_per_a),
            ("terminal resistance", self.terminal_resistance_ohm),
            ("stall torque", self.stall_torque_nm),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ConfigurationError(f"motor {label} must be positive, got {value}")

    @property
    def back_emf_v_s_per_rad(self) -> float:
        """Ke, equal to Kt in SI units."""
        return self.torque_constant_nm_per_a

    def torque_nm(self, current_a: float) -> float:
        """Shaft torque for an armature current."""
        return self.torque_constant_nm_per_a * current_a

    def current_a(self, torque_nm: float) -> float:
        """Armature current for a shaft torque (23.2 mNm -> 1.2 A)."""
        return torque_nm / self.torque_constant_nm_per_a

    def terminal_voltage_v(self, current_a: float, shaft_speed_rad_s: float = 0.0) -> float:
        """V = R i + Ke w (1.2 A stalled -> 0.4 V)."""
        return (
            self.terminal_resistance_ohm * current_a + self.back_emf_v_s_per_rad * shaft_speed_rad_s
        )

    def copper_loss_w(self, current_a: float) -> float:
        """Heat in the winding, R i^2."""
        return self.terminal_resistance_ohm * current_a * current_a
