"""Device models from Python: forward kinematics, the tip Jacobian, its condition number and
the joint torques of a force at the tip, for every shipped device at its home configuration;
then, from the box, the live configuration of the device it drives.

    python -m das_emulator --port 5005            # another terminal: an emulated SPBS box
    python examples/device_models.py --das 127.0.0.1:5005 --duration 1
"""

from __future__ import annotations

import numpy as np
from _common import example_arguments, run

import host
from devices import available_devices


def describe(model: host.DeviceModel, q) -> str:
    tip = model.tip(q)
    jac = model.tip_jacobian(q)
    pdim = model.scene_dim
    force = [0.0] * model.task_dim
    force[pdim - 1] = -1.0  # 1 N along the last position axis
    tau = model.joint_torques(q, force)
    return (
        f"{model.name:16s} q = {np.round(q, 4).tolist()}\n"
        f"{'':16s} tip = {np.round(tip, 5).tolist()} m, cond(J) = "
        f"{model.condition_number(q):.2f}, J shape {jac.shape}\n"
        f"{'':16s} -1 N along axis {pdim - 1}: joint torques {np.round(tau, 5).tolist()}"
    )


async def main() -> int:
    args = example_arguments(__doc__.splitlines()[0]).parse_args()
    for name in available_devices():
        model = host.load_device(name)
        print(describe(model, model.home()))
    async with host.connect(args.das, device=args.device, mgmt_port=args.mgmt_port) as dev:
        state = await dev.read()
        while state.t < args.duration:
            state = await dev.read()
    print(f"live, from the box at {args.das} after {state.t:.2f} s:")
    print(describe(dev.model, state.q))
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
