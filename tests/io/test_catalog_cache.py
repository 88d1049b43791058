"""The process-level memo of validated catalogs: a hit only while every table file is unchanged."""

from __future__ import annotations

import os
import shutil

import pytest

from trackaccel.catalog import load_catalog
from trackaccel.errors import InputError

from ..conftest import REPO


def test_a_second_load_is_the_same_catalog_until_a_table_changes(tmp_path):
    folder = tmp_path / "catalog"
    shutil.copytree(REPO / "raw" / "catalog", folder)
    a = load_catalog(folder)
    assert load_catalog(folder) is a  # unchanged files: the validated catalog is reused
    runs = folder / "runs.csv"
    text = runs.read_text(encoding="utf-8")
    # the same bytes rewritten: a new mtime is a new key (the read is redone, the content equal)
    runs.write_text(text, encoding="utf-8")
    b = load_catalog(folder)
    assert b is not a and b.runs.equals(a.runs)
    # a changed speed is seen, even with the size kept and the mtime moved by 1 ns only
    st = runs.stat()
    lines = text.splitlines(keepends=True)
    col = lines[0].rstrip("\n").split(",").index("speed_kmh")
    i = next(k for k, ln in enumerate(lines[1:], 1) if ln.split(",")[col][-1:] in "012345678"
             and ln.split(",")[col][-1:].isdigit())
    row = lines[i].split(",")
    row[col] = row[col][:-1] + str(int(row[col][-1]) + 1)
    lines[i] = ",".join(row)
    changed = "".join(lines)
    assert len(changed) == len(text) and changed != text
    runs.write_text(changed, encoding="utf-8")
    os.utime(runs, ns=(st.st_atime_ns, st.st_mtime_ns + 1))
    c = load_catalog(folder)
    assert c is not b and not c.runs.equals(b.runs)


def test_a_failed_validation_is_not_kept(tmp_path):
    folder = tmp_path / "catalog"
    shutil.copytree(REPO / "raw" / "catalog", folder)
    (folder / "runs.csv").write_text("run,test\nabc,1\n", encoding="utf-8")
    for _ in range(2):  # the error every time, not a remembered catalog
        with pytest.raises(InputError, match="runs.csv"):
            load_catalog(folder)
