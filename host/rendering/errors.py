"""Errors of the rendering package: a scene that cannot be built or rendered safely.

``SceneError`` is what callers catch: the message names the scene file, the effect (its index,
type and name) and the bad key, so a user can go straight to the line to mend.
"""

from __future__ import annotations

from protocol.errors import ConfigurationError


class SceneError(ConfigurationError):
    """A scene file or an effect's parameters are unusable (or too stiff for the loop rate)."""


class ParamError(SceneError):
    """One parameter is missing, ill-typed or out of range.

    ``key`` is the parameter's name as written in the scene file (dotted for nested tables,
    e.g. ``friction.static_coefficient``); the loader adds the file and the effect.
    """

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"{key}: {problem}")
        self.key = key
        self.problem = problem
