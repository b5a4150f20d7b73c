"""The optional capabilities of a device model, as Protocols checked once when the model is
built (``DeviceModel.capabilities``), so that no caller probes a model with ``getattr``.

- ``HandObserving``: a hand-force observer and the task-space inertia it is built on (the
  twin pantograph; the planar-environment paper, eq (2)-(3)). Interface control and
  teleoperation need it.
- ``GravityModel``: the joint torques that hold the mechanism's weight (HIPHAD, the HIPHAD
  paper, eq. (12)-(15)); ``carries_weight`` says whether a loop adds them by default.
- ``LinkDrawing``: the mechanism's links as polylines at a configuration (the live view).
- ``LeverArm``: the joint torques of a force applied at a point of the handle other than
  the tip (SPBS, the SPBS paper, section 2.3).
- ``Homable``: relative encoders homed against mechanical stops (HIPHAD, the HIPHAD paper,
  section 4): the homing procedure's core and the model re-zeroed by its result.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable


class HandEstimate(Protocol):
    """One observer step's estimate: the hand's wrench on the handle, the handle velocity."""

    hand_wrench: tuple[float, ...]
    handle_velocity: tuple[float, ...]


class HandObserver(Protocol):
    """A stepped hand-force observer (eq (3) of the planar-environment paper)."""

    def step(self, q: Sequence[float], tau: Sequence[float], dt: float) -> HandEstimate: ...


@runtime_checkable
class HandObserving(Protocol):
    """A device with a hand-force observer and a task-space dynamic model."""

    def hand_observer(self, q0: Sequence[float]) -> HandObserver: ...

    def task_inertia_rows(self, q: Sequence[float]) -> tuple[tuple[float, ...], ...]: ...


@runtime_checkable
class GravityModel(Protocol):
    """A device that models the weight its motors hold."""

    carries_weight: bool

    def gravity_torques(self, q: Sequence[float]) -> tuple[float, ...]: ...


@runtime_checkable
class LinkDrawing(Protocol):
    """A device that can draw its links (lists of points, m) at joints ``q``."""

    def link_points(self, q: Sequence[float]) -> list[list[Any]]: ...


@runtime_checkable
class LeverArm(Protocol):
    """A device whose handle takes a force at any point along it."""

    def torques_for_force_at(
        self, q: Sequence[float], point: Sequence[float], force: Sequence[float]
    ) -> Any: ...


@runtime_checkable
class Homable(Protocol):
    """A device homed against its stops: ``homing()`` the procedure's state machine,
    ``rezeroed(result)`` the same model with the encoder offsets homing found."""

    def homing(self) -> Any: ...

    def rezeroed(self, result: Any) -> Any: ...


@dataclass(frozen=True, slots=True)
class Capabilities:
    """What one built model can do beyond the ``DeviceModel`` interface (None: it cannot)."""

    observer: HandObserving | None = None
    gravity: GravityModel | None = None
    drawing: LinkDrawing | None = None
    homing: Homable | None = None
    lever: LeverArm | None = None

    @classmethod
    def of(cls, model: object) -> Capabilities:
        """Check ``model`` against each capability Protocol once."""
        return cls(
            observer=model if isinstance(model, HandObserving) else None,
            gravity=model if isinstance(model, GravityModel) else None,
            drawing=model if isinstance(model, LinkDrawing) else None,
            homing=model if isinstance(model, Homable) else None,
            lever=model if isinstance(model, LeverArm) else None,
        )
