"""The compiled kernels loaded from numba's cache without its registry refresh
(``trackaccel.model.kernels.lean_cache_load``) give the same bits as the ordinary load, and the
lean load really skips the refresh (numba's lowering modules stay unimported).

Each case runs in a fresh interpreter: the first call of a cached function in a process is what
is being tested.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from trackaccel.model.kernels import FULL_LOAD_ENV, LEAN_LOAD_NUMBA, _numba_minor

SRC = Path(__file__).resolve().parents[2] / "src"

# both fixed-step schemes (the two lean-loaded kernels), a short run over the site 1 weld
SCRIPT = r"""
import hashlib, json, sys
import numpy as np
from trackaccel.model.kernels import _newmark_kernel
from trackaccel.model.explicit import _zhai_kernel
from trackaccel.model.params import default_params
from trackaccel.model.simulate import simulate
p = default_params("aqmh4228", speed_kmh=110.0, start_bay=9.0, end_bay=13.0).replace(defect__name="site1")
out = []
for scheme in ("newmark", "zhai"):
    r = simulate(p, scheme=scheme, energy=False)
    out += [r.contact_force.ravel(), r.sleeper_w.ravel(), r.seat_peak_down.ravel(), r.ballast_energy.ravel()]
print(json.dumps({
    "sha": hashlib.sha256(np.concatenate(out).tobytes()).hexdigest(),
    "refreshed": "numba.np.npyimpl" in sys.modules,
    "hits": sum(sum(k.stats.cache_hits.values()) for k in (_newmark_kernel, _zhai_kernel)),
    "misses": sum(sum(k.stats.cache_misses.values()) for k in (_newmark_kernel, _zhai_kernel)),
}))
"""


def _run(full: bool) -> dict:
    env = {k: v for k, v in os.environ.items() if k != FULL_LOAD_ENV}
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    if full:
        env[FULL_LOAD_ENV] = "1"
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(_numba_minor() not in LEAN_LOAD_NUMBA, reason="lean load only for the checked numba versions")
def test_lean_cache_load_gives_the_same_bits_and_skips_the_refresh():
    full = _run(full=True)  # also fills the cache when it is cold (the first run compiles)
    assert full["refreshed"]  # the ordinary load imports numba's lowering modules
    lean = _run(full=False)
    if lean["misses"]:
        pytest.skip("numba's cache is not usable here (every process compiles)")
    assert lean["hits"] == 2
    assert lean["sha"] == full["sha"]  # bit for bit: the same machine code, read from the same cache
    assert not lean["refreshed"]  # the refresh was skipped
