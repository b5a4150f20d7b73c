"""A loop of one's own in the SDK shape: the 1 kHz servo runs in the background and keeps the
box alive, while this plain loop at 100 Hz reads the position and sets a spring force, as
with the Force Dimension SDK's ``dhdGetPosition`` / ``dhdSetForce``; no asyncio needed.

    python -m das_emulator --port 5005            # another terminal: an emulated SPBS box
    python examples/sdk_loop.py --das 127.0.0.1:5005 --duration 5
"""

from __future__ import annotations

import time

from _common import example_arguments, run

import host

K_N_PER_M = 200.0  # the spring's stiffness
LOOP_HZ = 100.0  # this loop's rate; the servo's is 1 kHz


def main() -> int:
    args = example_arguments(__doc__.splitlines()[0]).parse_args()
    with host.open(args.das, device=args.device, mgmt_port=args.mgmt_port) as dev:
        anchor = dev.position()
        print(f"holding the tool at {tuple(round(x, 4) for x in anchor)} m", flush=True)
        steps, largest = 0, 0.0
        end = time.monotonic() + args.duration
        while time.monotonic() < end:
            force = [-K_N_PER_M * (x - a) for x, a in zip(dev.position(), anchor, strict=True)]
            dev.set_force(force)  # holds for 50 ms unless set again
            largest = max(largest, max(abs(f) for f in dev.force()))
            steps += 1
            time.sleep(1.0 / LOOP_HZ)
        stats = dev.stats()
    print(
        f"{steps} loop steps, servo at {stats.rate_hz:.0f} Hz, largest force component "
        f"{largest:.3f} N"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
