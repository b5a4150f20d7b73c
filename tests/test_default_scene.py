"""A planar device gets a planar scene unless one is named (``host.rendering.default_scene``):
``python -m host demo --device pantograph`` runs, where the wall (3-D) was refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from host.rendering import DEFAULT_PLANAR_SCENE, DEFAULT_SCENE
from host.rendering.scene import default_scene

ROOT = Path(__file__).resolve().parents[1]


def test_the_default_scene_follows_the_tips_dimension():
    assert default_scene(3) == DEFAULT_SCENE == "wall"
    assert default_scene(2) == DEFAULT_PLANAR_SCENE == "planar-block"


@pytest.mark.integration
def test_the_demo_runs_a_planar_device_without_a_scene_named():
    proc = subprocess.run(
        [sys.executable, "-m", "host", "demo", "--device", "pantograph", "--duration", "1",
         "--json"],
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout[proc.stdout.index("{") :])
    assert result["outcome"] == "completed" and result["cycles"] > 100
