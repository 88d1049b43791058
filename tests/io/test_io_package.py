"""The package ``trackaccel.io`` binds its record-format names on first use (docs/architecture.md,
"Imports"): a command that reads only parameter TOML or a defect CSV does not import pyarrow."""

from __future__ import annotations

import subprocess
import sys

import trackaccel.io
import trackaccel.io.records


def test_the_package_offers_every_record_name_and_the_same_objects():
    # the lazy list in io/__init__ and the module's __all__ are one list of names, twice: they agree
    assert sorted(trackaccel.io.__all__) == sorted(trackaccel.io.records.__all__)
    for name in trackaccel.io.records.__all__:
        assert getattr(trackaccel.io, name) is getattr(trackaccel.io.records, name), name


def test_parameter_and_defect_readers_do_not_load_the_record_formats():
    code = ("import sys, trackaccel.io.params, trackaccel.io.defects; "
            "print(sorted(m for m in ('pyarrow', 'trackaccel.io.records') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
    code = "import sys, trackaccel.io as tio; tio.read; print('pyarrow' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "True"  # the first use loads them (the check above can fail)
