"""Reuse of a run's partition: its receipt (key and SHA-256 of every file written), why a partition
is stale, and the clean-up of what an interrupted or changed batch leaves.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

from trackaccel.batch.figure import _plot_path
from trackaccel.batch.process import RunTask, process_run
from trackaccel.batch.table import RECEIPT, TRACES_FILE
from trackaccel.provenance import file_sha256
from trackaccel.receipts import read_receipt, receipt_problem, write_receipt

log = logging.getLogger("trackaccel")


def _remove_temporaries(out: Path) -> None:
    """Remove the hidden temporaries a killed batch may leave (``.<name>.*.part``)."""
    for p in out.rglob(".*.part"):
        try:
            p.unlink()
            log.info("removed temporary %s left by an interrupted batch", p)
        except OSError:
            pass


def _drop_partition(part: Path) -> None:
    (part.parent / RECEIPT).unlink(missing_ok=True)
    if part.is_file():
        part.unlink()
        part.with_name(TRACES_FILE).unlink(missing_ok=True)
        log.warning("%s: removed (its input failed)", part)


def _stale(task: RunTask) -> str | None:
    """Why a run's existing partition cannot be reused (None: it can).

    Reuse needs the run's receipt to hold the run's key and every file it lists (the partition,
    its figures) to have the SHA-256 recorded when it was written. The key inside the partition's
    own metadata is not consulted: an edited partition keeps it.
    """
    part = Path(task.partition)
    if not part.is_file():
        return "no partition yet"
    receipt = part.parent / RECEIPT
    why = receipt_problem(receipt, task.key, [part, part.with_name(TRACES_FILE)])
    if why is None and task.plots_dir and (read_receipt(receipt) or {}).get("plots") != _plots_label(task):
        return "its figures were not written"
    return why


def _plots_label(task: RunTask) -> str | None:
    """The figures folder of a run as its receipt records it (relative to the partition)."""
    if not task.plots_dir:
        return None
    return Path(os.path.relpath(task.plots_dir, Path(task.partition).parent)).as_posix()


def process_and_receipt(task: RunTask) -> dict[str, Any]:
    """:func:`process_run`, then the run's receipt: its key and the SHA-256 of the partition and
    figures just written (what a later batch checks before reusing them)."""
    res = process_run(task)
    part = Path(task.partition)
    files = [part, part.with_name(TRACES_FILE)]
    if task.plots_dir:
        files += [q for q in (_plot_path(task, w.letter) for w in task.windows) if q.is_file()]
    write_receipt(part.parent / RECEIPT, task.key, files, run=task.run, plots=_plots_label(task),
                   failed_windows=list(res.get("failed_windows", [])))
    return {**res, "sha256": file_sha256(part)}
