"""Provenance: what went into a result (inputs with their hashes, parameters, steps, version)."""

from __future__ import annotations

import hashlib
import json
import os
import platform
from pathlib import Path
from typing import Any


def file_sha256(path: str | os.PathLike[str], chunk: int = 1 << 20) -> str:
    """SHA-256 hex digest of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def params_hash(params: Any) -> str:
    """Stable short hash of a JSON-serialisable parameter object (keys sorted)."""
    blob = json.dumps(params, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def provenance(
    inputs: list[str | os.PathLike[str]] | None = None,
    params: dict[str, Any] | None = None,
    steps: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """A JSON-serialisable provenance block for a result.

    Records the trackaccel version, Python and platform, every input file with its SHA-256, the
    parameters and the processing steps applied.
    """
    from trackaccel import __version__

    files = []
    for p in inputs or []:
        p = Path(p)
        files.append({"path": str(p), "sha256": file_sha256(p) if p.is_file() else None})
    return {
        "trackaccel_version": __version__,
        "python": platform.python_version(),
        "inputs": files,
        "parameters": params or {},
        "steps": steps or [],
    }
