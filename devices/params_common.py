"""Shared parsing of the ``[[joints]]`` tables every device TOML file has.

Each joint table has: ``counts_per_turn``, optional ``transmission`` (default 1),
``direction`` (default 1), ``offset_counts`` (default 0), ``metres_per_turn`` (linear axes
only), ``limits`` = [lo, hi] in the joint's SI unit (rad or m; ``limits_deg`` in degrees is
accepted for revolute joints), and the actuator: ``torque_constant_nm_per_a``,
``amplifier_gain_a_per_v``, ``current_limit_a``, ``torque_limit_nm``.
"""

from __future__ import annotations

import math
from typing import Any

from devices.base import ActuatorSpec, EncoderSpec


def parse_joints(params: dict[str, Any]):
    """(encoders, actuators, joint_limits) from ``params['joints']``."""
    encoders, actuators, limits = [], [], []
    for j in params["joints"]:
        encoders.append(
            EncoderSpec(
                counts_per_turn=int(j["counts_per_turn"]),
                transmission=float(j.get("transmission", 1.0)),
                direction=int(j.get("direction", 1)),
                offset_counts=int(j.get("offset_counts", 0)),
                metres_per_turn=j.get("metres_per_turn"),
            )
        )
        actuators.append(
            ActuatorSpec(
                torque_constant_nm_per_a=float(j["torque_constant_nm_per_a"]),
                amplifier_gain_a_per_v=float(j["amplifier_gain_a_per_v"]),
                current_limit_a=float(j["current_limit_a"]),
                torque_limit_nm=float(j["torque_limit_nm"]),
            )
        )
        if "limits_deg" in j:
            lo, hi = (math.radians(float(x)) for x in j["limits_deg"])
        else:
            lo, hi = (float(x) for x in j["limits"])
        limits.append((lo, hi))
    return encoders, actuators, limits
