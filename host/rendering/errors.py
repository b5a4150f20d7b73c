"""Errors of the rendering package: a scene that cannot be built or rendered safely.

``SceneError`` is what callers catch: the message names the scene file, the effect (its index,
type and name) and the bad key, so a user can go straight to the line to mend.
"""

from __future__ import annotations

from protocol.errors import ConfigurationError
from protocol.schema import SchemaError


class SceneError(ConfigurationError):
    """A scene file or an effect's parameters are unusable (or too stiff for the loop rate)."""


class ParamError(SchemaError, SceneError):
    """One parameter is missing, ill-typed or out of range: ``ParamError(key, problem)``.

    It is the schema layer's ``SchemaError`` (``path`` is the key, ``problem`` the rest), so
    whoever catches a parameter error of any file catches it, and a ``SceneError``, so that
    parameters built in Python fail like a scene file does. ``key`` is the parameter's name
    as written in the scene file (dotted for nested tables, e.g.
    ``friction.static_coefficient``); the loader adds the file and the effect.
    """

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"{key}: {problem}", key, problem)

    @property
    def key(self) -> str:
        return self.path
