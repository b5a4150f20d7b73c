"""Errors in device parameter files name the file and the key (devices/params_common.py,
devices/registry.py): ``<file>: joints[2].torque_limit_nm must be a number, got 'long'``,
like the scene loader's, for every family; through ``load_device`` and through the command
lines (one line, exit 2)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from devices import DeviceError, ParamError, Params, load_device
from devices.registry import PARAMS_DIR

REPO = Path(__file__).resolve().parents[2]


def shipped(name: str) -> str:
    return (PARAMS_DIR / f"{name}.toml").read_text()


def nth_replace(text: str, old: str, new: str, n: int) -> str:
    """``text`` with the n-th (0-based) occurrence of ``old`` replaced."""
    start = -1
    for _ in range(n + 1):
        start = text.index(old, start + 1)
    return text[:start] + new + text[start + len(old) :]


#: (device, old text, new text, which occurrence, the message after "<file>: ")
CASES = [
    ("spbs", "torque_limit_nm = 0.100", "torque_limit_nm = 'long'", 2,
     "joints[2].torque_limit_nm must be a number, got 'long'"),
    ("spbs", "limits_deg = [-45.0, 45.0]", "limits_deg = [45.0, -45.0]", 1,
     "joints[1].limits_deg must be [lo, hi] with lo < hi, got [45, -45] deg"),
    ("spbs", "limits = [-0.05, 0.05]", "limits = [0.05, 0.05]", 0,
     "joints[3].limits must be [lo, hi] with lo < hi, got [0.05, 0.05] m"),
    ("spbs", "limits_deg = [-45.0, 45.0]", "limits_deg = [-45.0]", 0,
     "joints[0].limits_deg must be an array of 2 numbers, got 1: [-45.0]"),
    ("spbs", "limits_deg = [-45.0, 45.0]", "limits_deg = [-45.0, inf]", 0,
     "joints[0].limits_deg[1] must be a finite number, got inf"),
    ("spbs", "limits_deg = [-45.0, 45.0]", "", 2,
     "joints[2].limits is missing (required): [lo, hi] in m or rad, or limits_deg in degrees"),
    ("spbs", "counts_per_turn = 2000", "counts_per_turn = 0", 0,
     "joints[0].counts_per_turn must be an integer >= 1, got 0"),
    ("spbs", "counts_per_turn = 2000", "counts_per_turn = true", 1,
     "joints[1].counts_per_turn must be an integer, got true"),
    ("spbs", "direction = 1", "direction = 2", 0, "joints[0].direction must be +1 or -1, got 2"),
    ("spbs", "transmission = 10.0", "transmission = 0.0", 0,
     "joints[0].transmission must be a non-zero number, got 0.0"),
    ("spbs", "transmission = 10.0", "transmision = 10.0", 0,
     "joints[0].transmision is not a known key; known: "),
    ("spbs", "current_limit_a = 5.1546", "current_limit_a = -5.1546", 3,
     "joints[3].current_limit_a must be a number > 0, got -5.1546"),
    ("spbs", "handle_length_m = 0.35", "handle_length_m = [0.35]", 0,
     "handle_length_m must be a number, got [0.35]"),
    ("spbs", "handle_length_m = 0.35", "handle_lenght_m = 0.35", 0,
     "handle_lenght_m is not a known key; known: family, name, description, plant, joints"),
    ("spbs", "condition_limit = 500.0", "condition_limit = 'high'", 0,
     "singularity.condition_limit must be a number, got 'high'"),
    ("spbs", "metres_per_turn = 0.031415926535897934\n", "", 0,
     "joints[3].metres_per_turn is missing (required: joints[3] is the handle's prismatic axis"),
    ("pantograph", "links_mm = [63.0, 75.0, 75.0, 63.0, 25.0]", "links_mm = [63.0, 75.0]", 0,
     "links_mm must be an array of 5 numbers, got 2: [63.0, 75.0]"),
    ("pantograph", "x_right = 37.5", "x_right = -70.0", 0,
     "workspace_mm.x_left must be < x_right, got -62.5 and -70"),
    ("pantograph", "y_top = 110.0", "y_top = '110'", 0,
     "workspace_mm.y_top must be a number, got '110'"),
    ("twin_pantograph", "mount_deg = 180.0", "mount_deg = 'south'", 0,
     "pantograph_b.mount_deg must be a number, got 'south'"),
    ("twin_pantograph", "tip_mass_kg = 0.20", "tip_mass_kg = -0.2", 0,
     "dynamics.tip_mass_kg must be a number >= 0, got -0.2"),
    ("twin_pantograph", "limits_deg = [97.0, 187.5]", "limits_deg = [187.5, 97.0]", 1,
     "joints[3].limits_deg must be [lo, hi] with lo < hi, got [187.5, 97] deg"),
    ("hiphad", "l4_m = 0.22", "l4_m = 'long'", 0, "geometry.l4_m must be a number, got 'long'"),
    ("hiphad", "l1_m = 0.10", "l1_m = 0.0", 0, "geometry.l1_m must be a number > 0, got 0.0"),
    ("hiphad", "platform_kg = 0.100", "platform_kg = -1.0", 0,
     "masses.platform_kg must be a number >= 0, got -1.0"),
    ("hiphad", "gravity_m_s2 = [0.0, 0.0, -9.80665]", "gravity_m_s2 = [0.0, -9.8]", 0,
     "masses.gravity_m_s2 must be an array of 3 numbers, got 2: [0.0, -9.8]"),
    ("hiphad", "stall_time_s = 0.2", "stall_time = 0.2", 0,
     "homing.stall_time is not a known key; known: "),
    ("hiphad", "cp_m = 0.03 ", "", 0, "geometry.cp_m is missing (required)"),
    ("hiphad", "seek_torque_nm = 0.40", "seek_torque_nm = 0.0", 0,
     "homing.seek_torque_nm must be a number > 0, got 0.0"),
    ("twin_pantograph", "bar_length_mm = 50.0", "bar_length_mm = 0.0", 0,
     "bar_length_mm must be a number > 0, got 0.0"),
    ("twin_pantograph", "bandwidth_hz = 10.0", "bandwith_hz = 10.0", 0,
     "observer.bandwith_hz is not a known key; known: bandwidth_hz, damping"),
    ("planar3", "c2_ma = [14.9386, 36.9792, 15.5751]", "c2_ma = [14.9386, 'x', 15.5751]", 0,
     "friction.c2_ma[1] must be a number, got 'x'"),
    ("planar3", "max_iterations = 500", "max_iterations = 0", 0,
     "ik.max_iterations must be an integer >= 1, got 0"),
    ("planar3", "[90.0, -150.0, -90.0]", "[90.0, -170.0, -90.0]", 0,
     "ik.seeds_deg[3][1] = -170 deg is outside joints[1]'s limits [-150, 150] deg"),
    ("planar3", "workspace_radius_m = 0.3", "workspace_radius_m = 0.5", 0,
     "geometry.workspace_radius_m must be within the arm's reach 0.3 m, got 0.5"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("device", "old", "new", "n", "message"),
    CASES,
    ids=[f"{c[0]}-{c[4].split(' ')[0]}" for c in CASES],
)
def test_every_parameter_error_names_the_file_and_the_key(tmp_path, device, old, new, n, message):
    path = tmp_path / f"my_{device}.toml"
    path.write_text(nth_replace(shipped(device), old, new, n))
    with pytest.raises(DeviceError) as info:
        load_device(path)
    text = str(info.value)
    assert text.startswith(f"{path}: {message}"), text
    assert "\n" not in text


def test_the_file_is_named_even_when_a_model_refuses_a_combination(tmp_path):
    path = tmp_path / "long_l5.toml"
    path.write_text(shipped("hiphad").replace("l5_m = 0.22 ", "l5_m = 0.3 "))
    with pytest.raises(DeviceError, match=r"long_l5\.toml: hiphad geometry: .*l4 >= l5"):
        load_device(path)


def test_values_built_in_code_are_checked_by_their_tables_schema():
    """A value type built in code (not read from a file) has the bounds of the table it is
    read from (the schema), and names the field."""
    from devices.hiphad import HiphadGeometry
    from devices.homing import HomingConfig

    with pytest.raises(DeviceError, match=r"^hiphad homing: stall_time_s must be a number >= 0"):
        HomingConfig(stall_time_s=-1.0)
    with pytest.raises(DeviceError, match=r"^hiphad homing: phase_timeout_s must be a number > 0"):
        HomingConfig(phase_timeout_s=0.0)
    with pytest.raises(
        DeviceError, match=r"^hiphad geometry: l1_m must be a finite number, got nan"
    ):
        HiphadGeometry(0.1, float("nan"), 0.165, 0.22, 0.22, 0.21, 0.03)
    assert HomingConfig().seek_torque_nm == 0.40


def test_a_family_of_ones_own_reads_its_file_the_same_way():
    """A family from outside declares its file as a ``devices.DeviceFile`` schema: the shared
    [[joints]], its own keys, the same messages."""
    import tomllib

    from tests.devices.fake_family import PARAMS_TOML, XYStage

    params = tomllib.loads(PARAMS_TOML.format(family="xy_stage"))
    assert XYStage.from_params(params).joint_limits == ((-0.1, 0.1), (-0.1, 0.1))
    with pytest.raises(DeviceError, match=r"^stage_gain must be a number, got 'fast'$"):
        XYStage.from_params({**params, "stage_gain": "fast"})
    with pytest.raises(DeviceError, match=r"^joints must be 2 \[\[joints\]\] tables, got 1$"):
        XYStage.from_params({**params, "joints": params["joints"][:1]})
    with pytest.raises(DeviceError, match=r"^stage_gian is not a known key; known: family, "):
        XYStage.from_params({**params, "stage_gian": 1.0})


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "",
            "no 'family' key; known families: hiphad, null, pantograph, planar3, spbs, "
            "twin_pantograph",
        ),
        ("# just a comment\n", "no 'family' key; known families: "),
        ("family = 3\n", "family must be a string, got 3; known families: "),
        ("family = 'spbs'\nname = 4\n", "name must be a non-empty string, got 4"),
        ("family = 'spbs'\njoints = 3\n", "joints must be an array of tables ([[joints]]), got 3"),
    ],
)
def test_top_level_errors(tmp_path, text, message):
    path = tmp_path / "dev.toml"
    path.write_text(text)
    with pytest.raises(DeviceError) as info:
        load_device(path)
    assert str(info.value).startswith(f"{path}: {message}"), str(info.value)


def test_unreadable_files(tmp_path):
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00 not text")
    with pytest.raises(DeviceError, match=r"binary\.toml: not valid TOML: the file is not UTF-8"):
        load_device(binary)
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    with pytest.raises(DeviceError, match=r"folder\.toml' is not a file"):
        load_device(folder)


def test_params_reader_on_its_own():
    p = Params({"a": "long", "b": [1, 2], "c": {"d": True}}, "top")
    with pytest.raises(ParamError, match=r"^top\.a must be a number, got 'long'$") as info:
        p.number("a")
    assert info.value.path == "top.a"  # ParamError is protocol.schema.SchemaError
    assert info.value.problem == "must be a number, got 'long'"
    assert p.numbers("b", 2) == (1.0, 2.0)
    with pytest.raises(ParamError, match=r"^top\.c\.d must be a number, got true$"):
        p.table_of("c").number("d")
    assert p.number("e", 5.0) == 5.0
    p.finish()  # every key was read
    q = Params({"x": 1, "typo": 2})
    q.number("x")
    with pytest.raises(ParamError, match=r"^typo is not a known key; known: x$"):
        q.finish()


# ---- through the command lines ----------------------------------------------------------------


def bad_spbs(tmp_path: Path) -> Path:
    path = tmp_path / "broken.toml"
    path.write_text(
        nth_replace(shipped("spbs"), "torque_limit_nm = 0.100", "torque_limit_nm = 'long'", 2)
    )
    return path


@pytest.mark.integration
@pytest.mark.parametrize(
    "argv",
    [
        ["host", "kinematics", "{file}", "--joints", "0", "0", "0"],
        ["das_emulator", "--port", "0", "--mgmt-port", "0", "--device", "{file}"],
    ],
    ids=["host-kinematics", "das_emulator"],
)
def test_the_command_lines_print_the_one_line(tmp_path, argv):
    path = bad_spbs(tmp_path)
    proc = subprocess.run(
        [sys.executable, "-m", *(a.format(file=path) for a in argv)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr + proc.stdout
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].endswith(f"{path}: joints[2].torque_limit_nm must be a number, got 'long'")


@pytest.mark.integration
def test_an_empty_file_through_the_command_line(tmp_path):
    path = tmp_path / "empty.toml"
    path.write_text("")
    proc = subprocess.run(
        [sys.executable, "-m", "host", "kinematics", str(path), "--joints", "0"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == (
        f"error: {path}: no 'family' key; known families: hiphad, null, pantograph, planar3, spbs, "
        "twin_pantograph"
    )
