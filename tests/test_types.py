"""mypy over the packages that type-check (issue 9, part 2): a type error in them fails the suite.

The list grew package by package; since 2026-12-24 (fourth session) it is all of ``trackaccel``
(163 modules): the last ones outside it (``synth.chain``, ``estimate.context``, ``estimate.process``,
``plots.stats``/``signal``/``modal``, ``cli.stats``/``damping``/``modes``) were fixed, and mypy 2.5
found one more (``report.sections``: an image tuple). The test extra pins mypy's minor version
(pyproject.toml): its rules change between releases, and a fresh install must not fail CI on code
that did not change. Configuration: ``[tool.mypy]`` in pyproject.toml. The cache lives in the
system's temporary folder, one per checkout (mypy checks every cached file's hash, so a stale cache
is never trusted).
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

#: Packages and modules that pass mypy; add to this list, never remove from it. Since 2026-12-24 the
#: whole package: every module under src/trackaccel.
CHECKED = ("trackaccel",)
#: Whole packages among CHECKED (``-p``: every module in them); the rest are single modules (``-m``).
PACKAGES = {"trackaccel"}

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
