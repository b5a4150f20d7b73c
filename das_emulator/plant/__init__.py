"""The emulated device's physics: the multibody simulation (``multibody``, MuJoCo models
written by ``models`` from each device's parameter file), the per-joint plant (``mechanism``,
``--plant simple``), what the two share (``base``: the clock and the operator's stepping),
their parameters (``params``: the file's ``[plant]`` section) and the operator's hand
(``operator``; its ``--operator`` text: ``operator_spec``; its files: ``path_program``,
``replay_file``). It knows nothing of packets."""

from das_emulator.plant.base import OperatedPlant
from das_emulator.plant.kinds import PLANT_KINDS, make_plant
from das_emulator.plant.mechanism import Plant
from das_emulator.plant.models import build_model, build_spec, register_plant_model
from das_emulator.plant.multibody import MultibodyPlant
from das_emulator.plant.operator import (
    DEFAULT_OPERATOR,
    OPERATOR_NAMES,
    HoldOperator,
    IdleOperator,
    Operator,
    OperatorSpec,
    OperatorSpecError,
    PathOperator,
    PathProgram,
    ReplayOperator,
    WallPushOperator,
    load_path_program,
    make_operator,
    parse_operator_spec,
)
from das_emulator.plant.params import PlantParams, PlantParamsError, load_plant_params

__all__ = [
    "DEFAULT_OPERATOR",
    "OPERATOR_NAMES",
    "PLANT_KINDS",
    "HoldOperator",
    "IdleOperator",
    "MultibodyPlant",
    "OperatedPlant",
    "Operator",
    "OperatorSpec",
    "OperatorSpecError",
    "PathOperator",
    "PathProgram",
    "Plant",
    "PlantParams",
    "PlantParamsError",
    "ReplayOperator",
    "WallPushOperator",
    "build_model",
    "build_spec",
    "load_path_program",
    "load_plant_params",
    "make_operator",
    "make_plant",
    "parse_operator_spec",
    "register_plant_model",
]
