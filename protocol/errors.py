"""Error hierarchy of the project (docs/design.md, "Errors"): who was at fault, and a code.

- ``LocalProtocolError``: this side was about to send something the protocol forbids (a value
  out of range, a message that does not fit), or used an API wrongly.
- ``RemoteProtocolError``: the peer sent something malformed (wrong size, bad msgpack, an
  unknown message type, an incompatible version).
- ``RemoteError``: the peer understood the request and refused it; carries the peer's code.
- ``ConfigurationError``: a request that cannot be carried out as given (an unknown device, a
  bad parameter file, an argument out of range); also a ``ValueError``. The command lines
  exit 2 for it, and 1 for every other ``HapticError`` (the box or the link failed).
- ``HapticTimeoutError``: something did not answer in time; also a ``TimeoutError``.
  ``LinkLostError``: too many consecutive losses on the real-time link.

Every error has an ``ErrorCode`` (``protocol.codes``); ``docs/protocol.md`` lists them.
"""

from __future__ import annotations

from protocol.codes import ErrorCode


class HapticError(Exception):
    """Base of every error this project raises on purpose."""

    code: ErrorCode = ErrorCode.INTERNAL

    def __init__(self, message: str, code: ErrorCode | None = None) -> None:
        super().__init__(message)
        if code is not None:
            self.code = ErrorCode(code)

    @property
    def message(self) -> str:
        return str(self.args[0]) if self.args else ""


class ConfigurationError(HapticError, ValueError):
    """A request that cannot be carried out as given: the message says what to change."""

    code = ErrorCode.BAD_VALUE


class ProtocolError(HapticError):
    """Something about the bytes or messages on the wire is wrong."""

    code = ErrorCode.BAD_MESSAGE


class LocalProtocolError(ProtocolError):
    """This side tried to send something the protocol forbids."""

    code = ErrorCode.BAD_VALUE


class RemoteProtocolError(ProtocolError):
    """The peer sent something malformed."""

    code = ErrorCode.BAD_MESSAGE


class PacketSizeError(RemoteProtocolError):
    """A buffer of a size the layout does not have (docs/protocol.md, "Sizes")."""

    code = ErrorCode.BAD_SIZE


class FrameTooLargeError(RemoteProtocolError):
    """A management frame announces more bytes than the protocol allows."""

    code = ErrorCode.FRAME_TOO_LARGE


class VersionMismatchError(RemoteProtocolError):
    """The peer speaks an incompatible protocol version; the message names both."""

    code = ErrorCode.VERSION_MISMATCH


class RemoteError(HapticError):
    """The peer refused a request with an error response; ``code`` is the peer's."""


class HapticTimeoutError(HapticError, TimeoutError):
    """Something did not answer in time."""

    code = ErrorCode.TIMEOUT


class LinkLostError(HapticTimeoutError):
    """The real-time link lost too many consecutive replies."""

    code = ErrorCode.LINK_LOST
