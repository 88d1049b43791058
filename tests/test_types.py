"""mypy over the packages that type-check (issue 9, part 2): a type error in them fails the suite.

The list grows as packages are fixed. ``model.simulate`` joined on 2026-12-16 (third session), with the pipeline, report, accuracy and
executor modules; what is left outside the list: ``synth.chain``, ``estimate.context``, ``plots``
(``stats``, ``signal``, ``modal``) and ``cli`` (``stats``, ``damping``, ``modes``).
Configuration: ``[tool.mypy]`` in pyproject.toml. The cache lives in the system's temporary folder,
one per checkout (mypy checks every cached file's hash, so a stale cache is never trusted). Measured
on 2026-12-16, cold: 31 s of CPU for this list (21 s without ``settlement``, which pulls in the
catalog, fit and polars' stubs), 111 s wall on the 2-core machine at load 11; warm: a few seconds.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CACHE = Path(tempfile.gettempdir()) / f"trackaccel-mypy-{hashlib.sha256(str(ROOT).encode()).hexdigest()[:12]}"

#: Packages and modules that pass mypy; add to this list, never remove from it.
CHECKED = (
    "trackaccel.errors",
    "trackaccel.record",
    "trackaccel.fsutil",
    "trackaccel.provenance",
    "trackaccel.jsonable",
    "trackaccel.schema",
    "trackaccel.io",
    "trackaccel.signal",
    "trackaccel.model",  # the package's __init__ only; its modules one by one below
    "trackaccel.model.assembly",
    "trackaccel.model.contact",
    "trackaccel.model.defects",
    "trackaccel.model.elements",
    "trackaccel.model.energy",
    "trackaccel.model.explicit",
    "trackaccel.model.modal",
    "trackaccel.model.params",
    "trackaccel.model.sections",
    "trackaccel.model.result",
    "trackaccel.model.weld_profiles",
    "trackaccel.model.problem",
    "trackaccel.model.kernels",
    "trackaccel.model.solver",
    "trackaccel.settlement",
    "trackaccel.catalog",
    "trackaccel.pipeline.params",
    "trackaccel.pipeline.spec",
    "trackaccel.bogie_plan",
    "trackaccel.batch",
    "trackaccel.stats",
    "trackaccel.fit",
    "trackaccel.accuracy",
    "trackaccel.report",
    "trackaccel.pipeline.stages",
    "trackaccel.pipeline.library.signal_chain",
    "trackaccel.pipeline.library.model",
    "trackaccel.pipeline.library.report",
    "trackaccel.pipeline.library.batch",
    "trackaccel.pipeline.library._common",
    "trackaccel.pipeline.library.stats",
    "trackaccel.pipeline.library.damping",
    "trackaccel.pipeline.runner",
    "trackaccel.executor",
    "trackaccel.model.simulate",
)
#: Whole packages among CHECKED (``-p``: every module in them); the rest are single modules (``-m``).
PACKAGES = {"trackaccel.io", "trackaccel.signal", "trackaccel.catalog", "trackaccel.batch", "trackaccel.settlement",
            "trackaccel.stats", "trackaccel.fit", "trackaccel.accuracy", "trackaccel.report"}

mypy_api = pytest.importorskip("mypy.api", reason="mypy is in the test extra: pip install -e .[test]")


@pytest.mark.slow
def test_checked_packages_pass_mypy():
    args = ["--config-file", str(ROOT / "pyproject.toml"), "--cache-dir", str(CACHE)]
    for name in CHECKED:
        args += ["-p" if name in PACKAGES else "-m", name]
    env = dict(os.environ, MYPYPATH=str(ROOT / "src"))
    proc = subprocess.run([sys.executable, "-m", "mypy", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Success: no issues found" in proc.stdout


def test_a_type_error_is_caught(tmp_path):
    """The check can fail: mypy with the project's settings rejects a wrong return type."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f(x: int) -> str:\n    return x\n", encoding="utf-8")
    out, err, status = mypy_api.run(["--config-file", str(ROOT / "pyproject.toml"),
                                     "--cache-dir", str(CACHE), str(bad)])
    assert status == 1, out + err
    assert "Incompatible return value type" in out
