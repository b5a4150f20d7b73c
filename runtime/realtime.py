"""Keeping the garbage collector off the real-time path.

The loop's per-cycle work allocates small tuples and frees them at once (no reference
cycles), so CPython's generational collector only adds pauses: a gen-0 pass every ~700
allocations and, now and then, a full pass of several milliseconds that shows up in the
p99.9 round trip. ``quiet_gc()`` freezes what start-up allocated (it is never scanned again)
and switches automatic collection off for the run, restoring it afterwards.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator


@contextlib.contextmanager
def quiet_gc() -> Iterator[None]:
    """No automatic garbage collection inside the block; a full collection after it."""
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()
        gc.collect()
