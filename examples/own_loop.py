"""Own the loop: a virtual spring that holds the tool where it started, written with
``step()`` (one command and one sample per call), the way the Force Dimension SDK's
``dhdGetPosition`` / ``dhdSetForce`` or CHAI3D's ``getPosition`` / ``setForce`` are used.

    python -m das_emulator --port 5005            # another terminal: an emulated SPBS box
    python examples/own_loop.py --das 127.0.0.1:5005 --duration 5
"""

from __future__ import annotations

from _common import example_arguments, run

import host

K_N_PER_M = 200.0  # the spring's stiffness


async def main() -> int:
    args = example_arguments(__doc__.splitlines()[0]).parse_args()
    async with host.connect(args.das, device=args.device, mgmt_port=args.mgmt_port) as dev:
        state = await dev.read()
        anchor, steps, largest = state.tip, 0, 0.0
        while state.t < args.duration:
            force = [-K_N_PER_M * (x - a) for x, a in zip(state.tip, anchor, strict=True)]
            state = await dev.step(force)
            steps, largest = steps + 1, max(largest, max(abs(f) for f in state.force))
    print(f"{steps} steps in {state.t:.2f} s, largest force component {largest:.3f} N")
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
