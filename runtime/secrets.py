"""Reading the shared secret of authenticated ownership from a file, for both the box and the
host (docs/protocol.md, "Authenticated ownership"): the file's bytes, surrounding whitespace
stripped; a one-line ``ConfigurationError`` naming the file if it cannot be read, is not a
regular file, is empty or too long, or is readable or writable by other users."""

from __future__ import annotations

import os
import stat

from protocol.errors import ConfigurationError
from protocol.management import MAX_SECRET_FILE_BYTES, secret_from_file_contents


def read_secret_file(path: str | os.PathLike[str]) -> bytes:
    """The secret held in ``path``."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as f:
            mode = os.fstat(f.fileno()).st_mode
            data = f.read(MAX_SECRET_FILE_BYTES + 1) if stat.S_ISREG(mode) else b""
    except OSError as exc:
        raise ConfigurationError(f"cannot read secret file {path}: {exc.strerror or exc}") from None
    return secret_from_file_contents(data, mode, str(path), check_permissions=os.name != "nt")
