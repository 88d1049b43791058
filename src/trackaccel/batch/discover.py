"""What a recordings folder holds, matched against the catalog: runs, tones and truths by file name.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from trackaccel.errors import InputError

log = logging.getLogger("trackaccel")


#: Suffixes of recordings (as :mod:`trackaccel.io` reads them).
RECORD_SUFFIXES = (".txt", ".dat", ".asc", ".csv", ".tsv", ".mat", ".parquet", ".pq")


_RUN_RE = re.compile(r"^R(\d+)(_tone)?$", re.IGNORECASE)


@dataclass(frozen=True)
class Inventory:
    """What a recordings folder holds, matched against the catalog.

    Attributes
    ----------
    runs : dict[int, Path]
        Digitised run -> its recording.
    tones : dict[int, Path]
        Test day -> its calibration tone.
    truths : dict[int, Path]
        Run -> its ``.truth.parquet``.
    failed : list of (Path, str)
        Files that look like recordings but cannot be used (unknown run, duplicate).
    ignored : list of Path
        Files that are not named like recordings (README, plots, ...).
    """

    runs: dict[int, Path]
    tones: dict[int, Path]
    truths: dict[int, Path]
    failed: list[tuple[Path, str]] = field(default_factory=list)
    ignored: list[Path] = field(default_factory=list)


def discover(recordings_dir: str | os.PathLike[str], catalog) -> Inventory:
    """Match the files of a recordings folder to the catalog's runs and test days.

    Parameters
    ----------
    recordings_dir : path
        Folder of ``R<run>.<ext>``, ``R<run>_tone.<ext>`` and ``R<run>.truth.parquet`` files.
    catalog : trackaccel.catalog.Catalog

    Returns
    -------
    Inventory

    Raises
    ------
    InputError
        The folder does not exist or holds no recording.
    """
    d = Path(recordings_dir)
    if not d.is_dir():
        raise InputError(d, "recordings folder not found")
    runs: dict[int, Path] = {}
    tones: dict[int, Path] = {}
    truths: dict[int, Path] = {}
    failed: list[tuple[Path, str]] = []
    ignored: list[Path] = []
    cal_runs = {int(r["calibration_run"]): int(r["test"]) for r in catalog.test_days.iter_rows(named=True)}
    digitised = set(int(r) for r in catalog.windows["run"].unique().to_list())
    # parquet before text: a folder holding both keeps the exact store
    order = {s: i for i, s in enumerate((".parquet", ".pq", ".mat", ".txt", ".dat", ".asc", ".csv", ".tsv"))}
    files = sorted((p for p in d.iterdir() if p.is_file() and not p.name.startswith(".")),
                   key=lambda p: (p.name.split(".")[0].lower(), order.get(p.suffix.lower(), 99), p.name))
    for p in files:
        name = p.name
        if name.lower().endswith(".truth.parquet"):
            m = _RUN_RE.match(name[: -len(".truth.parquet")])
            if m and not m.group(2):
                truths[int(m.group(1))] = p
            else:
                ignored.append(p)
            continue
        if p.suffix.lower() not in RECORD_SUFFIXES:
            ignored.append(p)
            continue
        m = _RUN_RE.match(p.stem)
        if not m:
            ignored.append(p)
            log.warning("%s: not named R<run> or R<run>_tone; ignored", p)
            continue
        run = int(m.group(1))
        is_tone = bool(m.group(2)) or run in cal_runs
        if is_tone:
            if run not in cal_runs:
                failed.append((p, f"run {run} is not a calibration run of the catalog (calibration runs: "
                                  f"{', '.join(str(r) for r in sorted(cal_runs))})"))
                continue
            test = cal_runs[run]
            if test in tones:
                failed.append((p, f"second calibration tone for test {test} (using {tones[test].name})"))
                continue
            tones[test] = p
        else:
            if run not in digitised:
                failed.append((p, f"run {run} has no bogie windows in the catalog (digitised runs: "
                                  f"{', '.join(str(r) for r in sorted(digitised))})"))
                continue
            if run in runs:
                failed.append((p, f"second recording of run {run} (using {runs[run].name})"))
                continue
            runs[run] = p
    if not runs and not tones and not failed:
        raise InputError(d, "no recordings (R<run>.<ext>) in this folder")
    return Inventory(runs=runs, tones=tones, truths=truths, failed=failed, ignored=ignored)
