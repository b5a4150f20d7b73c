"""Numeric codes shared by both ends: error codes of management responses and exceptions, and
fault codes of the box (docs/design.md, "Safety", "the cause of every loss of force").

Both are ``IntEnum``s so that they travel as small integers in msgpack; ``docs/protocol.md``
has a table of each, checked against these enums by the test suite.
"""

from __future__ import annotations

from enum import IntEnum, IntFlag


class ErrorCode(IntEnum):
    """Why a request failed or an exception was raised."""

    #: a bug or an unexpected condition on the side that reports it
    INTERNAL = 1
    #: bytes that are not a valid message (bad msgpack, missing or ill-typed field)
    BAD_MESSAGE = 2
    #: a packet or frame of a size the layout does not have
    BAD_SIZE = 3
    #: a management frame longer than MAX_FRAME_BYTES
    FRAME_TOO_LARGE = 4
    #: a message type this peer does not know
    UNKNOWN_MESSAGE = 5
    #: the peers' protocol versions are incompatible (different major version)
    VERSION_MISMATCH = 6
    #: a request before ``hello``
    NOT_INITIALISED = 7
    #: a value out of its documented range (packet size, rate, limit, NaN)
    BAD_VALUE = 8
    #: the request needs ownership of the box and the requester is not the owner
    NOT_OWNER = 9
    #: another host owns the box
    ALREADY_OWNED = 10
    #: the request is refused while a fault is latched (clear it first)
    FAULT_LATCHED = 11
    #: a fault cannot be cleared while its condition persists (non-zero command, hot motor)
    CANNOT_CLEAR = 12
    #: no answer in time (on the management port: no complete request in time)
    TIMEOUT = 13
    #: the real-time link lost too many consecutive replies
    LINK_LOST = 14
    #: a claim without a valid MAC of the box's nonce under the box's secret
    NOT_AUTHORIZED = 15
    #: the management server has its maximum of connections open: this one is closed
    TOO_MANY_CONNECTIONS = 16


class FaultCode(IntEnum):
    """Why the box zeroed its outputs (the latched "force off cause")."""

    #: no valid command within the watchdog timeout
    WATCHDOG = 1
    #: a command carried NaN or infinity
    INVALID_COMMAND = 2
    #: the I^2 t model reached its limit (reported; the current folds back)
    THERMAL_LIMIT = 3
    #: a ``stop`` request over the management channel
    STOP_REQUESTED = 4
    #: the owner's management connection closed or it released the box mid-run
    OWNER_LOST = 5


class SampleStatus(IntFlag):
    """Bits of the sample's ``status`` field (extended samples of 16 bytes and more)."""

    #: a fault is latched: outputs are zero until it is cleared
    FAULT = 0x0001
    #: the latched fault is a watchdog trip
    WATCHDOG = 0x0002
    #: at least one channel's command exceeded its current limit and was clamped
    CURRENT_CLAMPED = 0x0004
    #: the I^2 t model is folding a channel back to its continuous rating
    THERMAL_FOLDBACK = 0x0008
    #: the box is in stream mode (samples at a fixed rate, not one per command)
    STREAM_MODE = 0x0010


class ControlFlags(IntFlag):
    """Bits of the command's ``flags`` field (extended commands of 24 bytes and more)."""

    #: this command repeats the previous one after a reply timeout
    RESEND = 0x0001
    #: the host is stopping: this is one of its final all-zero commands
    STOPPING = 0x0002
