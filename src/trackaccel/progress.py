"""The one progress helper of the project (core room): tqdm bars on stderr.

Bars are hidden when stderr is not a terminal (logs and CI stay clean) unless forced.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

from tqdm import tqdm  # the text bar: tqdm.auto adds asyncio (12 ms) for a notebook widget that the stderr bars never use

T = TypeVar("T")


def progress(items: Iterable[T], desc: str, total: int | None = None, disable: bool | None = None) -> Iterator[T]:
    """Iterate ``items`` with a progress bar on stderr."""
    yield from tqdm(items, desc=desc, total=total, disable=_disabled(disable), file=sys.stderr, leave=False)


def progress_bar(total: int, desc: str, disable: bool | None = None, **kwargs: Any) -> tqdm:
    """A manual bar (``update(n)``, ``close()``) on stderr, for work that is not one iterable."""
    return tqdm(total=total, desc=desc, file=sys.stderr, leave=False, disable=_disabled(disable), **kwargs)


def _disabled(disable: bool | None) -> bool:
    return (not sys.stderr.isatty()) if disable is None else bool(disable)
