"""The executor interface: same numbers whichever executor ran the work, order kept, failures
reported per item, clean shutdown. A real Dask LocalCluster is started (small, in-process
threads) so the Dask path is exercised end to end, including connecting by address."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from trackaccel.errors import InputError, ParameterError
from trackaccel.executor import DaskExecutor, Failure, LocalPoolExecutor, get_executor, is_failure
from trackaccel.record import Record


def _laplacian(n: int) -> np.ndarray:
    """The n x n second-difference matrix (2 on the diagonal, -1 beside it)."""
    return 2.0 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1)


def _analytic_eigs(n: int) -> np.ndarray:
    # Eigenvalues of the second-difference matrix: 2 - 2 cos(k pi / (n + 1)), k = 1..n.
    k = np.arange(1, n + 1)
    return np.sort(2.0 - 2.0 * np.cos(k * np.pi / (n + 1)))


SIZES = [3, 17, 5, 40, 2, 11, 29, 8]  # uneven sizes, so items finish out of order


@pytest.fixture(scope="module")
def dask_threads():
    ex = get_executor("dask-local", workers=2, processes=False)
    yield ex
    ex.close()


def _all_executors(dask_threads):
    return [get_executor("serial"), get_executor("local", workers=2), dask_threads]


def test_same_numbers_every_executor_and_analytic(dask_threads):
    mats = [_laplacian(n) for n in SIZES]
    outs = {}
    for ex in _all_executors(dask_threads):
        outs[ex.spec] = ex.map(np.linalg.eigvalsh, mats, desc="eig")
        if ex is not dask_threads:
            ex.close()
    ref = outs["serial"]
    for spec, out in outs.items():
        assert len(out) == len(SIZES), spec
        for n, got, want in zip(SIZES, out, ref, strict=True):
            assert got.shape == (n,), spec  # input order kept
            np.testing.assert_array_equal(got, want)  # bit-identical, not merely close
    # and the numbers are right: LAPACK's symmetric eigensolver is backward stable, so the error
    # is a few ulps of the norm (||A|| <= 4): 1e-12 leaves ample margin yet fails for any real bug.
    for n, got in zip(SIZES, ref, strict=True):
        np.testing.assert_allclose(got, _analytic_eigs(n), rtol=0, atol=1e-12)


@pytest.mark.parametrize("spec", ["serial", "local", "dask"])
def test_return_exceptions_keeps_going(spec, dask_threads):
    ex = dask_threads if spec == "dask" else get_executor(spec, workers=2)
    out = ex.map(float, ["1.5", "x", "3", "", "-2"], return_exceptions=True)
    assert [o for o in out if not is_failure(o)] == [1.5, 3.0, -2.0]
    fails = [o for o in out if is_failure(o)]
    assert [f.index for f in fails] == [1, 3]
    assert all(isinstance(f.error, ValueError) and f.kind == "ValueError" for f in fails)
    assert "'x'" in fails[0].message
    assert not fails[0]  # a Failure is falsy
    with pytest.raises(ValueError, match="'x'"):
        ex.map(float, ["1.5", "x", "3"])
    if ex is not dask_threads:
        ex.close()


@pytest.mark.parametrize("spec", ["local", "dask"])
def test_project_errors_cross_process_boundaries(spec, dask_threads):
    """An InputError raised in a worker arrives whole (source, line, message), not as a pickling
    error, so a batch can name the bad file."""
    ex = dask_threads if spec == "dask" else get_executor(spec, workers=2)
    make = functools.partial(Record, fs=32000.0)
    out = ex.map(make, [np.ones(4), np.array([1.0, np.nan]), np.zeros(3)], return_exceptions=True)
    assert isinstance(out[0], Record) and out[0].n == 4 and out[2].n == 3
    assert isinstance(out[1], Failure) and isinstance(out[1].error, InputError)
    assert out[1].error.source == "<record>"
    assert "NaN or infinite" in out[1].message
    if ex is not dask_threads:
        ex.close()


def test_connect_to_running_scheduler_by_address():
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", dashboard_address="127.0.0.1:0"
    ) as cluster:
        address = cluster.scheduler_address  # tcp://127.0.0.1:PORT
        with get_executor("dask://" + address.split("://", 1)[1]) as ex:
            assert isinstance(ex, DaskExecutor)
            assert ex.workers == 1
            out = ex.map(np.linalg.eigvalsh, [_laplacian(n) for n in (4, 9)])
        np.testing.assert_allclose(out[1], _analytic_eigs(9), rtol=0, atol=1e-12)
        # closing the executor closed our client only: the cluster still serves a new client
        with get_executor(address) as again:
            assert again.map(float, ["2"]) == [2.0]


def test_context_manager_releases_pool():
    with get_executor("local", workers=1) as ex:
        assert isinstance(ex, LocalPoolExecutor)
        assert ex.map(abs, [-1, 2, -3]) == [1, 2, 3]
        assert ex._pool is not None
    assert ex._pool is None
    assert get_executor("serial").map(abs, []) == []
    # a borrowed view survives being closed by code that closes what it is given
    with get_executor("local", workers=1) as owner:
        with get_executor(owner.borrowed()) as view:
            assert view.map(abs, [-4]) == [4]
        assert owner._pool is not None and owner.map(abs, [-5]) == [5]


@pytest.mark.parametrize(
    ("spec", "workers", "match"),
    [
        ("threads", None, "unknown executor 'threads'.*local, serial, dask-local"),
        ("dask://nohostport", None, "dask://HOST:PORT"),
        ("local", 0, "positive integer"),
        ("local", 1.5, "positive integer"),
    ],
)
def test_bad_spec_is_a_parameter_error(spec, workers, match):
    with pytest.raises(ParameterError, match=match):
        get_executor(spec, workers=workers)


def test_unreachable_scheduler_is_one_line_error():
    with pytest.raises(ParameterError, match="cannot connect"):
        DaskExecutor("tcp://127.0.0.1:9", timeout="1s")


@pytest.mark.slow  # 10-18 s (fast set: make test under 90 s; CI runs it)
def test_model_sweep_same_numbers_on_every_executor(dask_threads):
    """A ballast-stiffness sweep through the track model (the fit's job function): bit-identical
    peaks from serial, the local pool and Dask, and the physics of a beam on elastic foundation:
    a stiffer ballast deflects less, with a log-log slope near the Winkler beam's -3/4
    (w0 = P beta / 2k, beta ~ k^(1/4)). The bogie's second axle adds less as k grows (steeper),
    the pads in series soften the dependence (shallower), and -1 is the limit of a load spread
    over a fixed length, so the slope must lie in (-1, -0.6)."""
    from trackaccel.fit import peak_displacement_mm, site_params

    kbs = (20e6, 40e6, 80e6)
    items = [site_params(3, "aqmh4228", 110.0, kb) for kb in kbs]  # site 3: no weld dip
    outs = []
    for ex in _all_executors(dask_threads):
        outs.append(ex.map(peak_displacement_mm, items, desc="kb sweep"))
        if ex is not dask_threads:
            ex.close()
    assert outs[0] == outs[1] == outs[2]
    w = np.array(outs[0])
    assert np.all(np.diff(w) < 0)
    slopes = np.diff(np.log(w)) / np.diff(np.log(kbs))
    assert np.all((slopes > -1.0) & (slopes < -0.6)), slopes


def test_local_pool_recovers_after_a_worker_dies():
    """A worker that dies (here: os._exit) fails its items; the pool is replaced, not left broken."""
    import os
    from concurrent.futures.process import BrokenProcessPool

    with get_executor("local", workers=1) as ex:
        out = ex.map(functools.partial(os._exit), [3], return_exceptions=True)
        assert isinstance(out[0], Failure) and isinstance(out[0].error, BrokenProcessPool)
        assert ex.map(abs, [-1, -2]) == [1, 2]


def _fail_at(x: float) -> float:
    """Sleeps so that later items finish first; fails for negative input."""
    import time

    time.sleep(0.2 if x == -1.0 else 0.0)
    if x < 0:
        raise ValueError(f"negative item {x}")
    return x


@pytest.mark.parametrize("spec", ["serial", "local", "dask"])
def test_first_failure_in_input_order_is_raised(spec, dask_threads):
    """Item 1 fails slowly, item 3 fails at once: every executor raises item 1's error, as a
    serial loop would, not whichever failure happened to arrive first."""
    ex = dask_threads if spec == "dask" else get_executor(spec, workers=2)
    with pytest.raises(ValueError, match=r"negative item -1\.0"):
        ex.map(_fail_at, [0.0, -1.0, 2.0, -3.0, 4.0])
    if ex is not dask_threads:
        ex.close()


def test_unreachable_scheduler_fails_fast_with_one_line():
    """Nothing listens on the port: one line naming the address in about a second, not Dask's
    10 s of retries (bound 5 s: the 1.5 s probe plus a loaded machine's slack)."""
    import socket
    import time

    with socket.socket() as s:  # a port that was free a moment ago
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    with pytest.raises(ParameterError) as ei:
        get_executor(f"dask://127.0.0.1:{port}")
    took = time.perf_counter() - t0
    msg = str(ei.value)
    assert f"127.0.0.1:{port}" in msg and "cannot connect" in msg and "\n" not in msg
    assert took < 5.0, took


def test_unreachable_scheduler_costs_one_attempt_per_pipeline_run(tmp_path, monkeypatch):
    """Every stage needing the executor fails with the same line, but the connection is tried once."""
    from trackaccel import executor as E
    from trackaccel.pipeline.runner import _LazyExecutor

    calls = []

    def refuse(host, port, timeout):
        calls.append((host, port))
        raise ConnectionRefusedError(111, "Connection refused")

    monkeypatch.setattr(E, "_probe", refuse)
    lazy = _LazyExecutor("dask://127.0.0.1:1", None)
    for _ in range(3):
        with pytest.raises(ParameterError, match="Connection refused"):
            lazy()
    assert calls == [("127.0.0.1", 1)]


_ORPHAN = r"""
import os, sys, time
sys.path.insert(0, sys.argv[1])
from trackaccel.executor import LocalPoolExecutor

def pid(_):
    return os.getpid()

if __name__ == "__main__":
    ex = LocalPoolExecutor(2)
    print(" ".join(str(p) for p in set(ex.map(pid, range(8)))), flush=True)
    time.sleep(60)  # killed by the test while its workers idle
"""


def test_pool_workers_exit_when_their_parent_is_killed(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    import trackaccel

    script = tmp_path / "orphan.py"
    script.write_text(_ORPHAN)
    src = str(Path(trackaccel.__file__).resolve().parents[1])
    proc = subprocess.Popen([sys.executable, str(script), src], stdout=subprocess.PIPE, text=True)
    try:
        workers = [int(p) for p in proc.stdout.readline().split()]
        assert workers and proc.pid not in workers
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()

        def alive(p):
            try:
                os.kill(p, 0)
            except ProcessLookupError:
                return False
            with open(f"/proc/{p}/stat") as fh:  # a zombie waiting for init is gone too
                return fh.read().split()[2] != "Z"

        deadline = time.monotonic() + 10.0  # the watch polls every 0.5 s; slack for a busy machine
        while any(alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in workers if alive(p)]
    finally:
        if proc.poll() is None:
            proc.kill()


def _blas_threads(_item: object) -> int:
    from threadpoolctl import threadpool_info  # deferred: only this test asks a worker

    return max(p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas")


def test_local_pool_workers_run_blas_on_one_thread():
    # the pool is the parallelism: a worker's BLAS threads (one per core when inherited from the
    # parent) only spun against the other workers (bench_batch: 3-4 s of CPU per run record)
    with get_executor("local", workers=2) as ex:
        assert ex.map(_blas_threads, [0, 1]) == [1, 1]
