"""What the project's tests use, for users' own tests: a manual clock, fakes (a Cartesian
device, a wall scene, a fake board) and ``EmulatorProcess``, which starts an emulated box as a
subprocess on free ports and stops it on exit::

    from host.testing import EmulatorProcess

    with EmulatorProcess(["--device", "spbs"]) as box:
        ...  # host.connect(box.das, mgmt_port=box.mgmt_port)
"""

from host.testing.emulator import EmulatorProcess, EmulatorStartError
from host.testing.fakes import CartesianDevice, FakeBoard, ManualClock, WallScene

__all__ = [
    "CartesianDevice",
    "EmulatorProcess",
    "EmulatorStartError",
    "FakeBoard",
    "ManualClock",
    "WallScene",
]
