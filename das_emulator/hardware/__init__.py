"""The emulated box's electronics (SPBS paper, section 3.2): quadrature decoders, DAC, servo
amplifiers, motors and ADC. Each module is pure: state advances only when told, with the time
passed in."""

from das_emulator.hardware.adc import AdcConfig, CurrentMonitorFilter, Max1203
from das_emulator.hardware.amplifier import AMC_25A8, AmplifierRating, CurrentAmplifier
from das_emulator.hardware.dac import DacConfig, Max525
from das_emulator.hardware.motor import MotorConfig
from das_emulator.hardware.quadrature import QuadratureDecoders, hedl_5540

__all__ = [
    "AMC_25A8",
    "AdcConfig",
    "AmplifierRating",
    "CurrentAmplifier",
    "CurrentMonitorFilter",
    "DacConfig",
    "Max525",
    "Max1203",
    "MotorConfig",
    "QuadratureDecoders",
    "hedl_5540",
]
