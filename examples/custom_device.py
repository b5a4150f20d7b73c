"""Run a device of one's own: ``custom_device.toml`` (an SPBS with a shorter handle) is loaded
by the host, shown, and run against a box that emulates the same file.

    python -m das_emulator --port 5005 --device examples/custom_device.toml
    python examples/custom_device.py --das 127.0.0.1:5005 --duration 5
"""

from __future__ import annotations

from pathlib import Path

from _common import example_arguments, run

import host

HERE = Path(__file__).resolve().parent


async def main() -> int:
    parser = example_arguments(__doc__.splitlines()[0], device=str(HERE / "custom_device.toml"))
    args = parser.parse_args()
    model = host.load_device(args.device)
    print(
        f"{model.params['name']}: handle {model.handle_length_m} m, tip at home "
        f"{tuple(round(c, 4) for c in model.tip(model.home()))} m, motor torque limits "
        f"{[a.torque_limit_nm for a in model.actuators]} N*m"
    )
    async with host.connect(args.das, device=model, mgmt_port=args.mgmt_port) as dev:
        result = await dev.run("wall", duration_s=args.duration)
    print(
        f"{result.outcome}: {result.cycles} cycles at {result.rate_hz:.0f} Hz, largest force "
        f"{result.max_force_n:.3f} N, largest joint torques {result.max_torque_nm} N*m"
    )
    return 0 if result.ok else 1


if __name__ == "__main__":
    raise SystemExit(run(main))
