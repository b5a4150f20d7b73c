"""MJCF of the Pantograph Mk-II five-bar (Pantograph Mk-II paper, section III, Fig 3): the
proximal links a1 at P1 = (0, 0) and a4 at P5 = (-a5, 0), both hinged about z and measured
from +x (the paper's theta1 and theta5); the distal links a2 and a3 hinged at the elbows P2
and P4; the loop closed at P3, the tip, by an equality constraint between the two distal
links' ends. Gravity acts along the hinge axes and does no work.

The mechanically limited rectangle of section III-E (``[workspace_mm]``), when the file has a
``[plant.workspace_stops]`` table (``enabled``, default true; ``damping_ratio``, default 1):
a frame of four boxes around the rectangle and a small sphere at the tip, the only geoms
that collide (contact is enabled for this pair alone; every other geom has contype and
conaffinity 0), frictionless (condim 1), with the loop closures' soft-constraint settings.
MuJoCo's constraint solver keeps this stop stable at any step the plant takes (its time
constant is clamped to two steps). An explicit spring-damper force at the tip, applied like
the hand, would be bounded by the step: below m (2 / h)^2, some 8e4 N/m at the coarsened
1 ms step for the ~20 g at the tip, hence tens of micrometres of penetration at the hand's
force, several encoder counts; this frame gives way by under a micrometre (0.03 um at 0.6 N
on the 0.2 ms step, 5 um at the hand's 5 N maximum on a 1 ms step)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from typing import Any

from das_emulator.plant.mjcf import (
    LOOP_SOLIMP,
    LOOP_TIME_CONSTANT_STEPS,
    MjcfWriter,
    MultibodySpec,
)
from das_emulator.plant.models._common import mass
from das_emulator.plant.params import PlantParams, PlantParamsError
from devices.base import DeviceModel

#: ASSUMED when [plant.links] does not say: aluminium links of a fingertip device
PROXIMAL_KG = 0.010
DISTAL_KG = 0.008
PLATE_KG = 0.003
#: the assembly mode of the paper's working branch: each distal link turned a quarter turn
#: inward from its proximal link (the solver lands on the branch with these signs)
ELBOW_GUESS_RAD = math.pi / 2.0


def add_five_bar(
    w: MjcfWriter,
    parent,
    prefix: str,
    links_m: Sequence[float],
    first_joint: int,
    masses: tuple[float, float],
    *,
    distal_as_end_masses: bool = False,
):
    """A five-bar in ``parent``'s frame (P1 at its origin). Returns the body of the a2 link
    (its end at local (a2, 0, 0) is P3) and the assembly guess of its passive joints.
    ``distal_as_end_masses``: each distal link is half its mass at each end (bearings on a
    light tube) instead of a uniform rod."""
    a1, a2, a3, a4, a5 = links_m
    proximal_kg, distal_kg = masses

    def distal(body, length: float) -> None:
        if distal_as_end_masses:
            w.rod(body, (0.0, 0.0, 0.0), (length, 0.0, 0.0), 1e-6)  # drawn only
            w.point_mass(body, (0.0, 0.0, 0.0), 0.5 * distal_kg, radius_m=0.005)
            w.point_mass(body, (length, 0.0, 0.0), 0.5 * distal_kg, radius_m=0.005)
        else:
            w.rod(body, (0.0, 0.0, 0.0), (length, 0.0, 0.0), distal_kg)

    right = w.body(parent, f"{prefix}a1")
    w.actuated_joint(right, first_joint)
    w.rod(right, (0.0, 0.0, 0.0), (a1, 0.0, 0.0), proximal_kg)
    distal_r = w.body(right, f"{prefix}a2", (a1, 0.0, 0.0))
    w.passive_joint(distal_r, f"{prefix}elbow2")
    distal(distal_r, a2)
    w.site(distal_r, f"{prefix}p3_a", (a2, 0.0, 0.0))
    left = w.body(parent, f"{prefix}a4", (-a5, 0.0, 0.0))
    w.actuated_joint(left, first_joint + 1)
    w.rod(left, (0.0, 0.0, 0.0), (a4, 0.0, 0.0), proximal_kg)
    distal_l = w.body(left, f"{prefix}a3", (a4, 0.0, 0.0))
    w.passive_joint(distal_l, f"{prefix}elbow4")
    distal(distal_l, a3)
    w.site(distal_l, f"{prefix}p3_b", (a3, 0.0, 0.0))
    w.close_loop(f"{prefix}p3_a", f"{prefix}p3_b")
    guess = {f"{prefix}elbow2": ELBOW_GUESS_RAD, f"{prefix}elbow4": -ELBOW_GUESS_RAD}
    return distal_r, guess


def links_m(device: DeviceModel, table: dict, label: str) -> tuple[float, ...]:
    links = table.get("links_mm")
    if (
        not isinstance(links, list)
        or len(links) != 5
        or not all(isinstance(x, (int, float)) and x > 0 for x in links)
    ):
        raise PlantParamsError(f"{device.source}: {label}links_mm needs five positive lengths")
    return tuple(float(x) * 1e-3 for x in links)


def build(device: DeviceModel, params: PlantParams) -> MultibodySpec:
    links = links_m(device, device.params, "")
    w = MjcfWriter(device, params)
    masses = (mass(device, "proximal_kg", PROXIMAL_KG), mass(device, "distal_kg", DISTAL_KG))
    distal, guess = add_five_bar(w, None, "", links, 0, masses)
    w.point_mass(distal, (links[1], 0.0, 0.0), mass(device, "plate_kg", PLATE_KG))
    w.site(distal, "tip", (links[1], 0.0, 0.0))
    stops = workspace_stops(device)
    if stops is not None:
        add_workspace_frame(w, distal, (links[1], 0.0, 0.0), workspace_m(device), stops)
    return MultibodySpec(w.xml(), device.n_joints, ("x", "y"), guess)


#: the frame's contact sphere at the tip (m: its radius; it has no mass, the plate's point mass
#: is the tip's) and the frame's boxes' half-thickness and half-height (m)
FRAME_TIP_RADIUS_M = 1.0e-3
FRAME_HALF_THICKNESS_M = 0.010
FRAME_HALF_HEIGHT_M = 0.020


def workspace_stops(device: DeviceModel) -> dict | None:
    """The ``[plant.workspace_stops]`` settings (``damping_ratio``), or None when the file
    has no such table or it says ``enabled = false``."""
    plant = device.params.get("plant", {})
    table = plant.get("workspace_stops") if isinstance(plant, dict) else None
    if table is None:
        return None
    label = f"{device.source}: [plant.workspace_stops]"
    if not isinstance(table, dict):
        raise PlantParamsError(f"{label} must be a table")
    enabled = table.get("enabled", True)
    if not isinstance(enabled, bool):
        raise PlantParamsError(f"{label} enabled must be true or false, got {enabled!r}")
    ratio = table.get("damping_ratio", 1.0)
    if isinstance(ratio, bool) or not (
        isinstance(ratio, (int, float)) and math.isfinite(ratio) and ratio > 0
    ):
        raise PlantParamsError(f"{label} damping_ratio must be positive, got {ratio!r}")
    return {"damping_ratio": float(ratio)} if enabled else None


def workspace_m(device: DeviceModel) -> tuple[float, float, float, float]:
    """``[workspace_mm]`` as (x_left, x_right, y_bottom, y_top) in m."""
    ws = device.params.get("workspace_mm")
    keys = ("x_left", "x_right", "y_bottom", "y_top")
    if not isinstance(ws, dict) or not all(isinstance(ws.get(k), (int, float)) for k in keys):
        raise PlantParamsError(
            f"{device.source}: [plant.workspace_stops] needs [workspace_mm] with " + ", ".join(keys)
        )
    x_left, x_right, y_bottom, y_top = (float(ws[k]) * 1e-3 for k in keys)
    if not (x_left < x_right and y_bottom < y_top):
        raise PlantParamsError(f"{device.source}: [workspace_mm] is an empty rectangle")
    return (x_left, x_right, y_bottom, y_top)


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def add_workspace_frame(
    w: MjcfWriter,
    tip_body,
    tip_pos: tuple[float, float, float],
    rectangle_m: tuple[float, float, float, float],
    stops: dict,
) -> None:
    """The frame that keeps the tip point inside ``rectangle_m``: contact between a sphere at
    ``tip_pos`` of ``tip_body`` and four boxes whose inner faces lie one sphere radius
    outside the rectangle's edges, so that the sphere's centre, the tip, stops on the edges."""
    for geom in w.root.iter("geom"):  # nothing else collides
        geom.set("contype", "0")
        geom.set("conaffinity", "0")
    flag = w.root.find("option/flag")
    assert flag is not None  # MjcfWriter writes <option><flag/></option>
    flag.set("contact", "enable")
    contact: dict[str, Any] = {
        "condim": "1",
        "solref": _fmt(
            (LOOP_TIME_CONSTANT_STEPS * w.params.integration.step_s, stops["damping_ratio"])
        ),
        "solimp": _fmt(LOOP_SOLIMP),
    }
    r = FRAME_TIP_RADIUS_M
    ET.SubElement(
        tip_body,
        "geom",
        name="frame_tip",
        type="sphere",
        pos=_fmt(tip_pos),
        size=repr(r),
        mass="0",
        contype="1",
        conaffinity="0",
        rgba="0.9 0.2 0.2 1",
        **contact,
    )
    x_left, x_right, y_bottom, y_top = rectangle_m
    t, h = FRAME_HALF_THICKNESS_M, FRAME_HALF_HEIGHT_M
    cx, cy = 0.5 * (x_left + x_right), 0.5 * (y_bottom + y_top)
    half_w = 0.5 * (x_right - x_left) + r + 2.0 * t
    half_h = 0.5 * (y_top - y_bottom) + r + 2.0 * t
    boxes = {
        "bottom": ((cx, y_bottom - r - t, 0.0), (half_w, t, h)),
        "top": ((cx, y_top + r + t, 0.0), (half_w, t, h)),
        "left": ((x_left - r - t, cy, 0.0), (t, half_h, h)),
        "right": ((x_right + r + t, cy, 0.0), (t, half_h, h)),
    }
    for name, (pos, size) in boxes.items():
        ET.SubElement(
            w.worldbody,
            "geom",
            name=f"frame_{name}",
            type="box",
            pos=_fmt(pos),
            size=_fmt(size),
            contype="0",
            conaffinity="1",
            rgba="0.35 0.35 0.4 0.5",
            **contact,
        )
