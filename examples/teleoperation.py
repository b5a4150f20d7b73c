"""Teleoperation of a virtual slave from Python (the planar-environment paper's
architecture): the twin pantograph drives a 2 kg block in the peg-in-hole through the
four-channel controller, with a stiffer coordinating spring on y than the paper's, read from
the shipped teleoperation file and changed in code; prints how far master and slave were
apart, free and in contact.

    python -m das_emulator --port 5005 --device twin_pantograph --operator path:insertion
    python examples/teleoperation.py --das 127.0.0.1:5005 --duration 12
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np
from _common import example_arguments, run

import host
from host.control.lawrence import Compensator, four_channel
from host.control.teleop import load_teleop_params
from runtime.recording import read_recording


async def main() -> int:
    args = example_arguments(__doc__.splitlines()[0], device="twin_pantograph").parse_args()
    params = load_teleop_params()  # the paper's values
    alpha = params.four_channel[2]  # x and y get the stiffer spring
    stiffer = four_channel(Compensator(20.0, 200.0), adaptive_master=5.0, adaptive_slave=2.0)
    params = dataclasses.replace(params, four_channel=(stiffer, stiffer, alpha))
    with tempfile.TemporaryDirectory() as tmp:
        record = Path(tmp) / "teleop.npz"
        async with host.connect(args.das, device=args.device, mgmt_port=args.mgmt_port) as dev:
            result = await dev.run(
                "peg-in-hole",
                duration_s=args.duration,
                controller="four-channel",
                teleop=params,
                rate_hz=500.0,
                record=record,
            )
        print(f"{result.outcome.value}: {result.cycles} cycles at {result.rate_hz:.0f} Hz")
        if not result.ok:
            return 1
        _, c = read_recording(record)
    gap = np.hypot(c["tip_x"] - c["slave_x"], c["tip_y"] - c["slave_y"]) * 1e3
    contact = np.hypot(c["env_fx"], c["env_fy"]) > 0.02
    for name, mask in (("free", ~contact), ("contact", contact)):
        if mask.any():
            rms = float(np.sqrt(np.mean(gap[mask] ** 2)))
            print(f"{name}: {mask.sum()} cycles, master-slave RMS {rms:.2f} mm")
    print(f"largest environment force {np.max(np.hypot(c['env_fx'], c['env_fy'])):.2f} N")
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
