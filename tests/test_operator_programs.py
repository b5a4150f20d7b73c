"""The waypoint-program operator (``path:FILE``) and the pure-force operator (``force:...``):
parsing and every refusal of a program file, the raised-cosine targets, the programs shipped
for the twin pantograph (the planar-environment paper's insertion and prodding), the force
step on both plants, and ``python -m das_emulator --operator path:...`` as a subprocess."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from das_emulator.plant.mechanism import Plant
from das_emulator.plant.multibody import MultibodyPlant
from das_emulator.plant.operator import (
    OPERATOR_NAMES,
    PROGRAMS_DIR,
    ForceOperator,
    HoldOperator,
    IdleOperator,
    OperatorSpec,
    OperatorSpecError,
    PathEvent,
    PathOperator,
    PathProgram,
    available_path_programs,
    has_hand_force,
    load_path_program,
    make_operator,
    parse_operator_spec,
    raised_cosine,
)
from das_emulator.plant.params import PlantParams, load_plant_params
from devices.twin_pantograph import TwinPantograph
from host.testing import EmulatorProcess

ROOT = Path(__file__).resolve().parents[1]
#: the twin pantograph's home handle pose (m, m, rad)
HOME = (-0.050, 0.210, 0.0)
#: the twin pantograph's handle workspace (m): x_left, x_right, y_bottom, y_top
WORKSPACE = (-0.110, 0.010, 0.170, 0.250)

GOOD = """\
name = "probe"
description = "two moves and a hold"
device = "twin_pantograph"
repeat = false

[[waypoints]]
t_s = 0.0
pose = [-0.050, 0.210, 0.0]

[[waypoints]]
t_s = 2.0
pose = [-0.040, 0.220, 0.1]

[[waypoints]]
t_s = 3.0
pose = [-0.040, 0.220, 0.1]

[[waypoints]]
t_s = 4.0
pose = [-0.050, 0.210, 0.0]

[[events]]
label = "A"
t_s = 1.0
text = "halfway"

[[events]]
label = "B"
t_s = 2.5
"""


@pytest.fixture(scope="module")
def params(twin: TwinPantograph) -> PlantParams:
    return load_plant_params(twin)


def write(tmp_path: Path, text: str, name: str = "program.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def waypoints(*rows: tuple[object, object]) -> str:
    """[[waypoints]] tables from (t_s, pose) rows: a list is written as Python shows it, a
    string as it stands (a TOML literal: nan, inf, true, "start")."""
    out = []
    for t, pose in rows:
        out.append(f"[[waypoints]]\nt_s = {t}\npose = {pose}\n")
    return "\n".join(out)


def approx(values, **kw):
    return pytest.approx(tuple(values), **kw)


# ---- parsing ----------------------------------------------------------------------------------


def test_a_good_file_parses_into_a_frozen_program(tmp_path):
    path = write(tmp_path, GOOD)
    program = load_path_program(path, task_dim=3, device="twin_pantograph")
    assert isinstance(program, PathProgram)
    assert program.name == "probe"
    assert program.description == "two moves and a hold"
    assert program.device == "twin_pantograph"
    assert program.repeat is False
    assert program.times == (0.0, 2.0, 3.0, 4.0)
    assert program.poses == (
        (-0.050, 0.210, 0.0),
        (-0.040, 0.220, 0.1),
        (-0.040, 0.220, 0.1),
        (-0.050, 0.210, 0.0),
    )
    assert program.events == (PathEvent("A", 1.0, "halfway"), PathEvent("B", 2.5, ""))
    assert program.duration_s == 4.0
    assert not program.starts_at_tip
    assert program.source == str(path)
    with pytest.raises(AttributeError):
        program.repeat = True  # type: ignore[misc]


def test_the_optional_keys_have_defaults(tmp_path):
    path = write(tmp_path, waypoints((0, [0.0, 0.1]), (1, [0.0, 0.2])), name="bare.toml")
    program = load_path_program(path)
    assert program.name == "bare"  # the file's stem
    assert program.description == ""
    assert program.device is None
    assert program.repeat is False
    assert program.events == ()
    assert program.times == (0.0, 1.0)  # integers are seconds too


TWO = waypoints((0.0, [0.0, 0.1, 0.0]), (1.0, [0.0, 0.2, 0.0]))


@pytest.mark.parametrize(
    ("text", "fragments"),
    [
        ("name = [unclosed\n", ["not valid TOML"]),
        ('name = "a"\nname = "b"\n' + TWO, ["not valid TOML"]),
        ("speed = 2\n" + TWO, ["unknown key 'speed'", "name, description, device"]),
        ("repeat = 1\n" + TWO, ["repeat must be true or false"]),
        ('name = ""\n' + TWO, ["name must be a non-empty string"]),
        ("description = 3\n" + TWO, ["description must be a string"]),
        ('name = "no waypoints"\n', ["needs [[waypoints]] tables"]),
        (waypoints((0.0, [0.0, 0.1, 0.0])), ["at least two waypoints, got 1"]),
        (
            waypoints((0.0, [0.0, 0.1, 0.0]), (1.0, [0.0, 0.2])),
            ["waypoint 2", "pose has 2 values", "the device has 3"],
        ),
        (
            waypoints((0.0, [0.0, 0.1, 0.0]), (1.0, [0.0, 0.2, 0.0, 0.0])),
            ["waypoint 2", "pose has 4 values"],
        ),
        (
            waypoints((0.0, [0.0, 0.1, 0.0]), (1.0, [0.0, "nan", 0.0])),
            ["waypoint 2", "pose must be a list of numbers"],
        ),
        (
            waypoints((0.0, [0.0, 0.1, 0.0]), (1.0, "[0.0, nan, 0.0]")),
            ["waypoint 2", "pose values must be finite, got nan"],
        ),
        (
            waypoints((0.0, [0.0, 0.1, 0.0]), (1.0, [0.0, 0.2, 0.0]), (2.0, "[inf, 0.2, 0.0]")),
            ["waypoint 3", "finite, got inf"],
        ),
        (
            waypoints((0.0, [0.0, 0.1, 0.0]), ("nan", [0.0, 0.2, 0.0])),
            ["waypoint 2", "t_s must be a finite number"],
        ),
        (
            waypoints((0.0, [0.0, 0.1, 0.0]), ("true", [0.0, 0.2, 0.0])),
            ["waypoint 2", "t_s must be a finite number"],
        ),
        (
            waypoints((0.5, [0.0, 0.1, 0.0]), (1.0, [0.0, 0.2, 0.0])),
            ["waypoint 1", "first waypoint must be at t_s = 0"],
        ),
        (
            waypoints((0.0, [0.0, 0.1, 0.0]), (1.0, [0.0, 0.2, 0.0]), (1.0, [0.0, 0.1, 0.0])),
            ["waypoint 3", "t_s = 1 s does not increase (previous 1 s)"],
        ),
        (
            waypoints((0.0, [0.0, 0.1, 0.0]), (2.0, [0.0, 0.2, 0.0]), (1.5, [0.0, 0.1, 0.0])),
            ["waypoint 3", "t_s = 1.5 s does not increase (previous 2 s)"],
        ),
        (
            waypoints((0.0, [0.0, 0.1, 0.0]), (1.0, '"start"')),
            ["waypoint 2", '"start" only as the first pose'],
        ),
        (
            waypoints((0.0, [0.0, 0.1, 0.0]), (1.0, '"here"')),
            ["waypoint 2", "pose must be a list of numbers"],
        ),
        (
            TWO.replace("pose = [0.0, 0.2, 0.0]", "pose = [0.0, 0.2, 0.0]\nspeed = 3"),
            ["waypoint 2", "unknown key 'speed'", "t_s, pose"],
        ),
        (TWO.replace("t_s = 1.0\n", ""), ["waypoint 2", "no t_s"]),
        (TWO.replace("pose = [0.0, 0.2, 0.0]", ""), ["waypoint 2", "no pose"]),
        (TWO + '[[events]]\nlabel = "A"\nt_s = 0.5\ncolour = 1\n', ["event 1", "'colour'"]),
        (TWO + '[[events]]\nlabel = "A"\nt_s = 1.5\n', ["event 1", "within the program (0..1)"]),
        (TWO + "[[events]]\nt_s = 0.5\n", ["event 1", "needs a label and a t_s"]),
        (TWO + '[[events]]\nlabel = ""\nt_s = 0.5\n', ["event 1", "label must be a non-empty"]),
        ("events = 3\n" + TWO, ["events must be [[events]] tables"]),
        ('device = "spbs"\n' + TWO, ["for device 'spbs'", "'twin_pantograph'", "--device spbs"]),
    ],
)
def test_a_bad_file_is_refused_naming_the_file_and_the_waypoint(tmp_path, text, fragments):
    path = write(tmp_path, text, name="bad.toml")
    with pytest.raises(OperatorSpecError) as info:
        load_path_program(path, task_dim=3, device="twin_pantograph")
    message = str(info.value)
    assert message.startswith(f"path program {str(path)!r}"), message
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, message


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('name = "  "\n' + TWO, ": name must be a non-empty string, got '  '"),
        ('device = " "\n' + TWO, ": device must be a non-empty string, got ' '"),
        ("waypoints = 3\n", ": needs [[waypoints]] tables, each with t_s and pose, got 3"),
        ("waypoints = [1, 2]\n", ", waypoint 1: must be a table, got 1"),
        (TWO.replace("pose = [0.0, 0.2, 0.0]", "pose = true"), ", waypoint 2: pose must be a"),
        (TWO.replace("pose = [0.0, 0.2, 0.0]", "pose = []"), ", waypoint 2: pose must be a"),
        (
            TWO.replace("pose = [0.0, 0.1, 0.0]", 'pose = "here"'),
            ', waypoint 1: pose must be a list of numbers, one per task axis (or "start"), '
            "got 'here'",
        ),
        (
            TWO + '[[events]]\nlabel = "A"\nt_s = "soon"\n',
            ", event 1: t_s must be a number of seconds within the program (0..1), got 'soon'",
        ),
        (
            TWO + '[[events]]\nlabel = "A"\nt_s = nan\n',
            ", event 1: t_s must be a number of seconds within the program (0..1), got nan",
        ),
        (TWO + '[[events]]\nlabel = " "\nt_s = 0.5\n', ", event 1: label must be a non-empty"),
        (TWO + '[[events]]\nlabel = "A"\nt_s = 0.5\ntext = 3\n', ", event 1: text must be a"),
        ("events = [1]\n" + TWO, ", event 1: must be a table, got 1"),
    ],
)
def test_what_the_schema_finds_is_said_at_the_waypoint_or_event(tmp_path, text, expected):
    path = write(tmp_path, text, name="bad.toml")
    with pytest.raises(OperatorSpecError) as info:
        load_path_program(path, task_dim=3)
    assert str(info.value).startswith(f"path program {str(path)!r}{expected}"), str(info.value)


def test_names_and_labels_are_read_without_their_surrounding_blanks(tmp_path):
    text = 'name = " probe "\ndevice = " twin_pantograph "\n' + TWO
    text += '[[events]]\nlabel = " A "\nt_s = 0.5\ntext = " as written "\n'
    program = load_path_program(write(tmp_path, text), device="twin_pantograph")
    assert (program.name, program.device) == ("probe", "twin_pantograph")
    assert program.events == (PathEvent("A", 0.5, " as written "),)


def test_without_a_task_dimension_every_pose_has_as_many_values_as_the_first(tmp_path):
    path = write(tmp_path, waypoints((0, [0.0, 0.1]), (1, [0.0, 0.2]), (2, [0.0, 0.1, 0.0])))
    with pytest.raises(OperatorSpecError, match=r"waypoint 3: pose has 3 values, the first"):
        load_path_program(path)


def test_a_missing_file_a_directory_and_an_unknown_name_are_refused(tmp_path):
    missing = tmp_path / "nowhere.toml"
    with pytest.raises(OperatorSpecError, match=r"path program '.*nowhere\.toml' does not exist"):
        load_path_program(missing)
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    with pytest.raises(OperatorSpecError, match=r"folder\.toml' is not a file"):
        load_path_program(folder)
    with pytest.raises(OperatorSpecError) as info:
        load_path_program("no-such-program")
    assert "unknown path program 'no-such-program'" in str(info.value)
    assert "insertion, prodding" in str(info.value)


def test_a_file_that_is_not_utf8_is_refused(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"name = \xff\xfe\n")
    with pytest.raises(OperatorSpecError, match=r"binary\.toml'.*not valid TOML"):
        load_path_program(path)


# ---- targets ------------------------------------------------------------------------------------


@pytest.fixture
def probe(tmp_path) -> PathProgram:
    return load_path_program(write(tmp_path, GOOD), task_dim=3)


def test_raised_cosine_at_the_start_middle_and_end_of_a_segment(probe):
    a, b = np.array(probe.poses[0]), np.array(probe.poses[1])
    assert probe.target_at(0.0) == approx(a, abs=1e-15)
    assert probe.target_at(1.0) == approx((a + b) / 2, abs=1e-15)  # the middle, by symmetry
    quarter = 0.5 - 0.5 * math.cos(math.pi / 4)
    assert raised_cosine(0.25) == pytest.approx(quarter)
    assert probe.target_at(0.5) == approx(a + quarter * (b - a), abs=1e-15)
    assert probe.target_at(2.0) == approx(b, abs=1e-15)
    # zero velocity at both ends of the move
    h = 1e-6
    for t in (h, 2.0 - h):
        assert np.abs(np.subtract(probe.target_at(t), probe.target_at(t - h))).max() < 1e-10


def test_a_waypoint_equal_to_the_previous_one_holds(probe):
    held = probe.poses[1]
    for t in (2.0, 2.25, 2.5, 2.999):
        assert probe.target_at(t) == approx(held, abs=1e-15)


def test_without_repeat_the_last_pose_holds_for_ever(probe):
    last = probe.poses[-1]
    for t in (4.0, 4.5, 100.0):
        assert probe.target_at(t) == approx(last, abs=1e-15)
    assert probe.target_at(-1.0) == probe.poses[0]  # before the start: the first pose


def test_with_repeat_the_program_loops(tmp_path):
    text = GOOD.replace("repeat = false", "repeat = true")
    program = load_path_program(write(tmp_path, text), task_dim=3)
    assert program.repeat
    for t in (0.3, 1.0, 2.7, 3.5):
        assert program.target_at(t + 4.0) == approx(program.target_at(t), abs=1e-12)
        assert program.target_at(t + 40.0) == approx(program.target_at(t), abs=1e-12)
    assert program.target_at(4.0) == approx(program.poses[0], abs=1e-15)


def test_the_operator_gives_the_programs_targets(probe):
    operator = PathOperator(probe)
    operator.start(HOME)
    for t in np.linspace(-1.0, 6.0, 71):
        assert operator.target(float(t)) == probe.target_at(float(t))
    assert operator.hand_force(1.0) is None
    assert not has_hand_force(operator)


def test_a_start_pose_is_the_tip_where_it_was_at_start(tmp_path):
    text = waypoints((0.0, '"start"'), (1.0, [-0.040, 0.220, 0.1]))
    program = load_path_program(write(tmp_path, text), task_dim=3)
    assert program.starts_at_tip
    assert program.poses[0] is None
    with pytest.raises(OperatorSpecError, match="give start_tip"):
        program.target_at(0.5)
    tip = (-0.055, 0.205, 0.02)
    assert program.resolved_poses(tip)[0] == tip
    operator = PathOperator(program)
    assert operator.target(0.0) is None  # not started: no hand yet
    operator.start(tip)
    assert operator.target(0.0) == tip
    assert operator.target(0.5) == approx(np.add(tip, (-0.040, 0.220, 0.1)) / 2, abs=1e-15)
    assert operator.target(9.0) == (-0.040, 0.220, 0.1)
    with pytest.raises(OperatorSpecError, match="3 values for a device with 2 task axes"):
        PathOperator(program).start((0.0, 0.1))


# ---- the shipped programs -----------------------------------------------------------------------


def test_the_shipped_programs_are_listed_and_ship_with_the_package():
    assert {"insertion", "prodding"} <= set(available_path_programs())
    assert PROGRAMS_DIR == ROOT / "das_emulator" / "operators"
    with (ROOT / "pyproject.toml").open("rb") as f:
        package_data = tomllib.load(f)["tool"]["setuptools"]["package-data"]
    assert "operators/*.toml" in package_data["das_emulator"]
    assert "path:FILE" in OPERATOR_NAMES


@pytest.mark.parametrize("name", ["insertion", "prodding"])
def test_a_shipped_program_stays_in_the_twin_pantographs_handle_workspace(twin, name):
    program = load_path_program(name, task_dim=3, device="twin_pantograph")
    assert program.name == name
    assert program.device == "twin_pantograph"
    assert not program.repeat
    assert program.description
    box = twin.handle_workspace
    assert (box.x_left_m, box.x_right_m, box.y_bottom_m, box.y_top_m) == approx(WORKSPACE)
    x_left, x_right, y_bottom, y_top = WORKSPACE
    assert program.poses[0] == approx(HOME)
    for t in np.linspace(0.0, program.duration_s, 2001):
        x, y, alpha = program.target_at(float(t))
        assert x_left <= x <= x_right and y_bottom <= y <= y_top, (t, x, y)
        assert abs(alpha) < 0.2
    labels = [e.label for e in program.events]
    assert labels == sorted(labels) and labels[0] == "A"
    assert all(0.0 < e.t_s < program.duration_s and e.text for e in program.events)
    assert [e.t_s for e in program.events] == sorted(e.t_s for e in program.events)


def test_the_insertion_program_follows_its_scene():
    """The moves of the file's comments: the slot x = -0.073..-0.027 m, its entrance at
    y = 0.190 m, its back wall at 0.172 m; the block's bottom 10.5 mm below the handle."""
    program = load_path_program("insertion")
    at = program.target_at
    assert at(1.0) == approx(HOME)
    assert at(2.5) == approx((-0.040, 0.215, 0.06))
    assert at(4.0) == approx((-0.040, 0.196, 0.06))
    assert at(5.5) == approx((-0.050, 0.196, 0.0))
    for t in (7.5, 9.0):  # down, then held
        assert at(t) == approx((-0.050, 0.177, 0.0))
    for t in (11.0, 12.0, 20.0):  # withdrawn, then resting for ever
        assert at(t) == approx((-0.050, 0.215, 0.0))
    assert 0.172 - 0.006 < at(8.0)[1] - 0.0105 < 0.172 - 0.004  # about 5 mm past the back wall
    events = {e.label: e for e in program.events}
    assert set(events) == {"A", "B", "C", "D", "E"}
    assert events["B"].text == "collision with the hole entrance"
    assert events["D"].text == "collision with the back wall"


def test_the_prodding_program_follows_its_scene():
    program = load_path_program("prodding")
    at = program.target_at
    assert at(2.5) == approx((-0.050, 0.198, 0.0))
    for t in (4.5, 5.5):  # pushed in, then held
        assert at(t) == approx((-0.050, 0.187, 0.05))
    for t in (7.5, 9.0):
        assert at(t) == approx((-0.050, 0.218, 0.0))
    assert at(2.5)[1] - 0.0105 > 0.185  # free motion ends above the block's top face
    assert at(4.5)[1] - 0.0105 < 0.185  # pushed into it
    assert [e.label for e in program.events] == ["A", "B", "C", "D"]


def test_make_operator_runs_a_shipped_program_only_on_its_device(params):
    operator = make_operator("path:insertion", 3, params.wall_push, device="twin_pantograph")
    assert isinstance(operator, PathOperator)
    operator.start(HOME)
    assert operator.target(4.0) == approx((-0.040, 0.196, 0.06))
    with pytest.raises(OperatorSpecError, match=r"insertion\.toml' is a program for device"):
        make_operator("path:insertion", 3, params.wall_push, device="pantograph")
    with pytest.raises(OperatorSpecError, match=r"waypoint 1: pose has 3 values, the device has 2"):
        make_operator("path:prodding", 2, params.wall_push)
    with pytest.raises(OperatorSpecError, match="path needs a program"):
        make_operator("path:", 3, params.wall_push)


def test_a_program_file_given_by_path_is_read(tmp_path, params):
    path = write(tmp_path, GOOD)
    operator = make_operator(f"path:{path}", 3, params.wall_push, device="twin_pantograph")
    assert isinstance(operator, PathOperator)
    assert operator.program.name == "probe"


# ---- the --operator text ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "spec"),
    [
        (" idle ", OperatorSpec("idle")),
        ("wall-push", OperatorSpec("wall-push")),
        ("release:2.5", OperatorSpec("release", seconds=2.5)),
        ("replay: push.csv", OperatorSpec("replay", file="push.csv")),
        ("path:insertion", OperatorSpec("path", file="insertion")),
        ("force:0,2,0@0.1", OperatorSpec("force", seconds=0.1, force=(0.0, 2.0, 0.0))),
    ],
)
def test_the_operator_text_is_parsed_without_building_anything(text, spec):
    assert parse_operator_spec(text, 3) == spec


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("release:-1", "release needs seconds >= 0"),
        ("release:inf", "release needs seconds >= 0"),
        ("replay:", "replay needs a file"),
        ("path: ", "path needs a program"),
        ("sideways", "unknown operator 'sideways'; choose one of idle, hold, wall-push"),
        (3, "operator must be a name, got 3"),
    ],
)
def test_a_bad_operator_text_is_refused(text, fragment):
    with pytest.raises(OperatorSpecError, match=re.escape(fragment)):
        parse_operator_spec(text, 3)


# ---- the force operator ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("spec", "force", "from_s"),
    [
        ("force:0,2,0@0.1", (0.0, 2.0, 0.0), 0.1),
        ("force: 1.5, -2 ,0.01", (1.5, -2.0, 0.01), 0.0),
        ("force:0,0,0@0", (0.0, 0.0, 0.0), 0.0),
    ],
)
def test_a_force_spec_parses(params, spec, force, from_s):
    operator = make_operator(spec, 3, params.wall_push)
    assert isinstance(operator, ForceOperator)
    assert operator.force == force
    assert operator.from_s == from_s
    assert operator.target(1.0) is None
    assert has_hand_force(operator)


@pytest.mark.parametrize(
    ("spec", "fragment"),
    [
        ("force:0,2", "gives 2 values but the device has 3 task axes"),
        ("force:0,2,0,1", "gives 4 values but the device has 3 task axes"),
        ("force:", "force needs numbers"),
        ("force:0,two,0", "force needs numbers"),
        ("force:0,nan,0", "force values must be finite"),
        ("force:0,inf,0@1", "force values must be finite"),
        ("force:0,2,0@", "T0 must be seconds >= 0"),
        ("force:0,2,0@-1", "T0 must be seconds >= 0"),
        ("force:0,2,0@soon", "T0 must be seconds >= 0"),
        ("force:0,2,0@0.1@0.2", "T0 must be seconds >= 0"),
    ],
)
def test_a_bad_force_spec_is_refused(params, spec, fragment):
    with pytest.raises(OperatorSpecError) as info:
        make_operator(spec, 3, params.wall_push)
    assert fragment in str(info.value)
    assert "force:F1,...,F3[@T0]" in str(info.value)


def test_the_force_starts_after_t0_and_only_then():
    operator = ForceOperator((0.0, 2.0, 0.0), 0.1)
    assert operator.hand_force(0.0) is None
    assert operator.hand_force(0.1) is None
    assert operator.hand_force(0.1000001) == (0.0, 2.0, 0.0)
    assert ForceOperator((1.0, 0.0, 0.0)).hand_force(0.0) is None  # the clock held at 0
    assert ForceOperator((1.0, 0.0, 0.0)).hand_force(1e-4) == (1.0, 0.0, 0.0)
    with pytest.raises(OperatorSpecError, match="3 values for a device with 2 task axes"):
        operator.start((0.0, 0.1))
    assert not has_hand_force(HoldOperator())
    assert not has_hand_force(IdleOperator())
    assert IdleOperator().hand_force(1.0) is None


def run_force_step(plant, until_s: float, grid_s: float = 1e-3):
    """Advance with no motor torque; the tip and hand force at every grid instant."""
    plant.set_joint_torques([0.0] * 4)
    times, tips, forces = [], [], []
    for k in range(1, round(until_s / grid_s) + 1):
        plant.advance(k * grid_s)
        times.append(k * grid_s)
        tips.append(plant.tip())
        forces.append(plant.hand_force)
    return np.array(times), np.array(tips), forces


def test_a_force_step_accelerates_the_multibody_twin_along_y(twin, params):
    operator = make_operator("force:0,2,0@0.1", 3, params.wall_push, device="twin_pantograph")
    plant = MultibodyPlant(twin, params, operator, start_s=0.0)
    start = np.array(plant.tip())
    assert start == approx(HOME, abs=1e-9)
    times, tips, forces = run_force_step(plant, 0.25)
    before = times < 0.1 - 1e-9
    assert np.abs(tips[before] - start).max() < 1e-9  # no hand, no motor: still
    assert all(f == (0.0, 0.0, 0.0) for f, b in zip(forces, before, strict=True) if b)
    assert all(f == approx((0.0, 2.0, 0.0), abs=1e-15) for f in forces[100:])
    dy = tips[:, 1] - start[1]
    dx = tips[:, 0] - start[0]
    i15, i20, i25 = 149, 199, 249  # 0.15, 0.20, 0.25 s
    assert 0.0 < dy[i15] < dy[i20] < dy[i25]
    # from rest under a constant force: the displacement grows about as the square of time
    # (friction and the changing mass matrix keep it from being exact)
    assert 3.0 < dy[i20] / dy[i15] < 5.0
    assert abs(dx[i20]) < 0.1 * dy[i20]
    # the step gives the mass the device presents along y: m = F / a, a = 2 dy / t^2
    mass = 2.0 / (2.0 * dy[i15] / 0.05**2)
    assert 0.1 < mass < 2.0
    assert plant.hand_force == approx((0.0, 2.0, 0.0))


def test_a_force_above_the_hands_maximum_is_saturated(twin, params):
    plant = MultibodyPlant(twin, params, ForceOperator((0.0, 30.0, 0.0)), start_s=0.0)
    plant.advance(0.01)
    assert params.hand.max_force_n == 10.0
    assert plant.hand_force == approx((0.0, 10.0, 0.0))


def test_an_operator_set_after_construction_pushes_too(twin, params):
    plant = MultibodyPlant(twin, params, IdleOperator(), start_s=0.0)
    plant.operator = ForceOperator((0.0, 2.0, 0.0))
    plant.advance(0.01)
    assert plant.hand_force == approx((0.0, 2.0, 0.0))
    plant.operator = IdleOperator()
    plant.advance(0.02)
    assert plant.hand_force == (0.0, 0.0, 0.0)


def test_the_per_joint_plant_applies_the_force_as_jt_f(twin, params):
    plant = Plant(twin, params, ForceOperator((0.0, 2.0, 0.0), 0.01), start_s=0.0)
    start = np.array(plant.tip())
    plant.advance(0.01)
    assert plant.hand_force == (0.0, 0.0, 0.0)
    assert np.array(plant.tip()) == approx(start, abs=1e-12)
    plant.advance(0.0102)  # one 0.2 ms sub-step with the force
    assert plant.hand_force == approx((0.0, 2.0, 0.0))
    # one sub-step from rest, joint by joint: qd = h (J^T F)_j / (m_j + h d_j), with d_j the
    # implicit viscous and linearised Coulomb friction (no hand stiffness: a pure force)
    h = params.integration.step_s
    jac_t = np.asarray(twin.tip_jacobian(twin.home())).T
    tau = jac_t @ np.array([0.0, 2.0, 0.0])
    damping = np.array([j.viscous + j.coulomb / j.coulomb_velocity for j in params.joints])
    inertia = np.array([j.inertia for j in params.joints])
    expected = h * tau / (inertia + h * damping)
    assert np.array(plant.joint_velocities) == approx(expected, rel=1e-9)
    plant.advance(0.02)
    assert plant.tip()[1] > start[1]


# ---- the emulator as a program ----------------------------------------------------------------


@pytest.mark.integration
def test_the_emulator_runs_the_insertion_program():
    args = ["--device", "twin_pantograph", "--operator", "path:insertion", "--quiet"]
    with EmulatorProcess(args, start_timeout_s=30.0) as emu:
        assert emu.data_port > 0
        assert any("operator path:insertion" in line for line in emu.output)
        assert emu.proc is not None and emu.proc.poll() is None


@pytest.mark.integration
def test_the_emulator_refuses_a_missing_program_with_one_line_and_status_2():
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "das_emulator",
            "--port",
            "0",
            "--mgmt-port",
            "0",
            "--device",
            "twin_pantograph",
            "--operator",
            "path:/nonexistent.toml",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr + proc.stdout
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "/nonexistent.toml" in lines[0] and "does not exist" in lines[0], lines[0]
