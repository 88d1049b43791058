"""Give the C heap's freed pages back to the system after a step that worked in many blocks.

The text reader builds a record from thousands of small pieces (one per 4 MB block and column),
and the long-record routes of the signal layer work in blocks of a few MB; glibc serves blocks of
that size from its heap and keeps them there, resident, once freed: 100-250 MB after reading a
10-minute record at 32 kHz, tens of MB after its detector, which then sit under every later
step's peak (record-length arrays are mapped separately and never reuse them). ``malloc_trim(0)``
returns them. Elsewhere (another C library, no such call) nothing is done.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from typing import Any


def _malloc_trim() -> Callable[[int], Any] | None:
    try:
        return getattr(ctypes.CDLL(None), "malloc_trim", None)
    except (OSError, TypeError, AttributeError):  # no C library handle on this platform
        return None


_TRIM = _malloc_trim()


def release_freed_heap() -> None:
    """Return the heap's free pages to the system (glibc's ``malloc_trim(0)``; elsewhere nothing)."""
    if _TRIM is not None:
        _TRIM(0)


__all__ = ["release_freed_heap"]
