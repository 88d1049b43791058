"""One interface for independent work: a local process pool, serial, or Dask distributed.

Records in a batch, runs in a model sweep and evaluations in a fit are independent pieces of
work. They all go through :func:`get_executor`, which returns an :class:`Executor` whose
:meth:`Executor.map` keeps input order, shows a progress bar on stderr, and either propagates the
first failure or, with ``return_exceptions=True``, returns a :class:`Failure` in place of each item
that raised, so a batch can carry on past a bad file and report it.

Which executor ran the work never changes the numbers: the same pure function is called with the
same argument in every case (tested in ``tests/test_executor.py``).

Executors
---------
``"local"`` (default)
    :class:`concurrent.futures.ProcessPoolExecutor` with ``workers`` processes (default: the
    number of CPUs, ``os.cpu_count()``; 2 on the project's reference machine). Each worker
    watches its parent and exits within about a second when the parent is gone (killed with
    SIGKILL, say), so no orphaned worker keeps computing or holding memory. Each worker's BLAS
    runs on one thread (:data:`WORKER_BLAS_THREADS`): the workers already fill the cores, and a
    forked worker keeps its parent's BLAS pool of one thread per core, so two workers on two
    cores ran four BLAS threads that spun waiting for each other (the model fit's 8031 x 24
    normal equations took 60-260 ms a product instead of 0.25 ms: 3-4 s of CPU per batch run
    record; benchmarks/bench_batch.py).
``"serial"``
    Runs in the calling process, one item after the other. For debugging and tiny jobs.
``"dask-local"``
    Starts a :class:`dask.distributed.LocalCluster` (``workers`` single-threaded worker
    processes; ``processes=False`` gives threads in this process) and closes it on exit.
``"dask://HOST:PORT"`` (or ``"tcp://HOST:PORT"``)
    Connects a :class:`dask.distributed.Client` to an existing scheduler; the cluster is left
    running on exit, only the client is closed. An address where nothing listens fails in
    about :data:`CONNECT_TIMEOUT_S` with one line naming it (a TCP probe comes first, so a
    refused or unroutable address never waits for Dask's own retries).

Functions sent to ``local`` or Dask executors must be picklable (module-level functions, or
:func:`functools.partial` of them).
"""

from __future__ import annotations

import functools
import importlib.machinery
import inspect
import logging
import os
import pickle
import socket
import sys
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from trackaccel.errors import ParameterError
from trackaccel.progress import progress_bar

from threadpoolctl import threadpool_limits  # type: ignore[import-untyped]  # no py.typed

log = logging.getLogger("trackaccel")

#: Executor specs accepted by :func:`get_executor` (besides ``dask://HOST:PORT``).
SPECS = ("local", "serial", "dask-local")
#: How long to wait for a remote Dask scheduler to accept a TCP connection [s].
CONNECT_TIMEOUT_S = 1.5
#: How often a pool worker checks that its parent process is still there [s].
PARENT_POLL_S = 0.5
#: BLAS threads of each local pool worker (the pool itself is the parallelism).
WORKER_BLAS_THREADS = 1


def parse_address(spec: str) -> tuple[str, int] | None:
    """``(host, port)`` of a ``dask://HOST:PORT`` or ``tcp://HOST:PORT`` spec, else None."""
    s = spec.strip()
    for prefix in ("dask://", "tcp://"):
        if s.startswith(prefix):
            host, _, port = s[len(prefix):].rpartition(":")
            if host and port.isdigit():
                return host.strip("[]"), int(port)
    return None


def check_spec(spec: Any) -> None:
    """Refuse a malformed executor spec without starting anything (nothing is contacted).

    Raises
    ------
    ParameterError
        Not an :class:`Executor`, None, one of :data:`SPECS` nor ``dask://HOST:PORT``.
    """
    if spec is None or isinstance(spec, Executor):
        return
    if isinstance(spec, str) and (spec.strip() in SPECS or parse_address(spec) is not None):
        return
    raise ParameterError(f"unknown executor {spec!r}: use one of {', '.join(SPECS)} or dask://HOST:PORT")


@dataclass(frozen=True)
class Failure:
    """The failure of one item of a :meth:`Executor.map` with ``return_exceptions=True``.

    Attributes
    ----------
    index : int
        Position of the item in the input.
    error : BaseException
        The exception the function raised for that item.
    """

    index: int
    error: BaseException

    @property
    def message(self) -> str:
        """One line: the error's own message (for a TrackaccelError it names the input)."""
        text = str(self.error).replace("\n", " ").strip()
        return text or type(self.error).__name__

    @property
    def kind(self) -> str:
        """The exception class name, e.g. ``"InputError"``."""
        return type(self.error).__name__

    def __bool__(self) -> bool:  # a failure is falsy, so ``[r for r in out if r]`` drops them
        return False


def is_failure(obj: Any) -> bool:
    """True when ``obj`` is a :class:`Failure` returned by ``map(..., return_exceptions=True)``."""
    return isinstance(obj, Failure)


def _default_workers() -> int:
    return max(1, os.cpu_count() or 1)


class Executor:
    """Base class: run a function over independent items. Use :func:`get_executor` to make one.

    Attributes
    ----------
    spec : str
        The spec string that made this executor (``"local"``, ``"serial"``, ``"dask-local"``,
        ``"dask://HOST:PORT"``).
    workers : int
        Number of parallel workers (1 for serial; for a remote Dask cluster, its worker count when
        known).
    """

    spec: str = ""
    workers: int = 1

    def map(
        self,
        fn: Callable[[Any], Any],
        items: Iterable[Any],
        *,
        desc: str = "",
        return_exceptions: bool = False,
    ) -> list[Any]:
        """Apply ``fn`` to every item, in parallel where the executor allows; keep input order.

        Parameters
        ----------
        fn : callable
            A pure function of one argument (picklable for process and Dask executors).
        items : iterable
            The arguments.
        desc : str
            Label of the progress bar (shown on stderr when it is a terminal).
        return_exceptions : bool
            False (default): the exception of the first failing item in input order propagates
            (as a serial loop would raise it: the items before it are finished, those after it
            cancelled where they have not started). True: each failing item's result is a
            :class:`Failure` with its index and exception, and the rest go on.

        Returns
        -------
        list
            ``[fn(item) for item in items]``, in input order.
        """
        items = list(items)
        if not items:
            return []
        return self._map(fn, items, desc or "work", return_exceptions)

    def _map(self, fn, items, desc, return_exceptions):  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:
        """Release workers (idempotent)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def describe(self) -> dict[str, Any]:
        """A JSON-serialisable description (for provenance)."""
        return {"spec": self.spec, "workers": self.workers}

    def borrowed(self) -> Executor:
        """A view of this executor whose ``close()`` does nothing.

        For handing a shared executor to code that closes what it is given (``with
        get_executor(ex) as e: ...``); the owner still closes the real one.
        """
        return _Borrowed(self)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(spec={self.spec!r}, workers={self.workers})"


class _Borrowed(Executor):
    """See :meth:`Executor.borrowed`."""

    def __init__(self, inner: Executor) -> None:
        self._inner = inner
        self.spec = inner.spec
        self.workers = inner.workers

    def _map(self, fn, items, desc, return_exceptions):
        return self._inner._map(fn, items, desc, return_exceptions)

    def describe(self) -> dict[str, Any]:
        return self._inner.describe()

    def borrowed(self) -> Executor:
        return self

    @property
    def client(self):  # Dask users may want the client
        return getattr(self._inner, "client", None)


class SerialExecutor(Executor):
    """Runs every item in the calling process, in order."""

    def __init__(self) -> None:
        self.spec = "serial"
        self.workers = 1

    def _map(self, fn, items, desc, return_exceptions):
        out: list[Any] = []
        with progress_bar(len(items), desc) as bar:
            for i, item in enumerate(items):
                try:
                    out.append(fn(item))
                except Exception as err:
                    if not return_exceptions:
                        raise
                    out.append(Failure(i, err))
                bar.update(1)
        return out


class LocalPoolExecutor(Executor):
    """A :class:`concurrent.futures.ProcessPoolExecutor`, started on first use."""

    def __init__(self, workers: int | None = None) -> None:
        self.spec = "local"
        self.workers = int(workers) if workers else _default_workers()
        self._pool: ProcessPoolExecutor | None = None

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, initializer=_init_worker,
                                             initargs=(os.getpid(),))
        return self._pool

    def _map(self, fn, items, desc, return_exceptions):
        pool = self._get_pool()
        futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
        results: list[Any] = [None] * len(items)
        errors: dict[int, BaseException] = {}
        with progress_bar(len(items), desc) as bar:
            for fut in as_completed(futures):
                i = futures[fut]
                err = fut.exception()
                if err is None:
                    results[i] = fut.result()
                else:
                    errors[i] = err
                    if not return_exceptions:
                        # as serial would: the first failing item in input order is raised, so
                        # drop the items after it and let the ones before it finish
                        for other, j in futures.items():
                            if j > i:
                                other.cancel()
                        earlier = [f for f, j in futures.items() if j < i]
                        wait(earlier)
                        for f in earlier:
                            if not f.cancelled() and (exc := f.exception()) is not None:
                                errors[futures[f]] = exc
                        break
                bar.update(1)
        if any(isinstance(e, BrokenProcessPool) for e in errors.values()):
            # a worker died (killed, out of memory, a crash in C code): this pool is unusable now;
            # the next map starts a fresh one
            log.warning("a worker process of the local pool died; starting a new pool for later work")
            if self._pool is not None:
                self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
        if errors and not return_exceptions:
            raise errors[min(errors)]
        for i, err in errors.items():
            results[i] = Failure(i, err)
        return results

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _init_worker(parent: int) -> None:
    """Pool-worker initializer: BLAS on :data:`WORKER_BLAS_THREADS` threads for the rest of the
    worker's life (the numbers do not change beyond the last bits of a product's rounding), then
    :func:`_watch_parent`."""
    threadpool_limits(limits=WORKER_BLAS_THREADS, user_api="blas")
    _watch_parent(parent)


def _watch_parent(parent: int, poll_s: float | None = None) -> None:
    """Pool-worker initializer: a daemon thread that ends this process when ``parent`` is gone.

    A worker blocked on its task queue never learns that its parent was killed (SIGKILL runs no
    clean-up, and the queue's pipe stays open in the sibling workers), so it would live on. The
    parent's death is seen as a change of ``os.getppid()`` (the orphan is re-parented to init or
    a sub-reaper); the check runs every :data:`PARENT_POLL_S` seconds, also while a task
    computes (the thread needs the GIL only for a moment).
    """
    poll = PARENT_POLL_S if poll_s is None else poll_s

    def watch() -> None:
        while True:
            if os.getppid() != parent:
                os._exit(1)  # no clean-up: the parent that would collect the results is gone
            threading.Event().wait(poll)

    threading.Thread(target=watch, name="trackaccel-parent-watch", daemon=True).start()


def _probe(host: str, port: int, timeout: float) -> None:
    """Open and close a TCP connection to ``host:port`` (OSError when nothing answers in time)."""
    with socket.create_connection((host, port), timeout=timeout):
        pass


class DaskExecutor(Executor):
    """A :class:`dask.distributed.Client`: on a LocalCluster it owns, or on an existing scheduler.

    Parameters
    ----------
    address : str or None
        ``tcp://HOST:PORT`` of a running scheduler, or None to start a LocalCluster.
    workers : int, optional
        LocalCluster worker count (default ``os.cpu_count()``).
    processes : bool
        LocalCluster workers as processes (True, default) or threads in this process (False).
    timeout : str
        How long to wait for a remote scheduler, as Dask reads it (``"10s"``).
    """

    def __init__(
        self,
        address: str | None = None,
        *,
        workers: int | None = None,
        processes: bool = True,
        timeout: str = "10s",
    ) -> None:
        try:
            from distributed import Client, LocalCluster  # deferred: optional Dask, heavy
        except ImportError as err:  # pragma: no cover - dask[distributed] is a dependency
            raise ParameterError(f"executor needs dask.distributed, which cannot be imported: {err}") from None
        self._cluster = None
        # The scheduler and client log every connection at INFO to the 'distributed' loggers, which
        # propagate to a root handler (the command line's); keep them at WARNING unless trackaccel
        # itself is asked for debug output.
        if logging.getLogger("trackaccel").getEffectiveLevel() > logging.DEBUG:
            for name in ("distributed", "distributed.scheduler", "distributed.core", "distributed.worker", "distributed.nanny"):
                if logging.getLogger(name).getEffectiveLevel() < logging.WARNING:
                    logging.getLogger(name).setLevel(logging.WARNING)
        if address is None:
            self.spec = "dask-local"
            self.workers = int(workers) if workers else _default_workers()
            self._cluster = LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=processes,
                dashboard_address="127.0.0.1:0",  # random free port: never collides with 8787
                silence_logs=logging.CRITICAL,  # a failing item is reported by map, not logged twice
            )
            self._client = Client(self._cluster)
        else:
            self.spec = "dask://" + address.split("://", 1)[-1]
            hostport = parse_address(address)
            try:
                if hostport is not None:  # fail in a second, not after Dask's retries
                    _probe(*hostport, timeout=CONNECT_TIMEOUT_S)
                self._client = Client(address, timeout=timeout)
            except Exception as err:  # noqa: BLE001 - whatever the handshake with a stranger raises
                if isinstance(err, TimeoutError):
                    why = f"no answer within {CONNECT_TIMEOUT_S:g} s"
                elif isinstance(err, OSError):
                    why = err.strerror or str(err) or type(err).__name__
                else:  # something answered, but not as a Dask scheduler does (garbage handshake)
                    why = f"the handshake failed ({type(err).__name__})"
                raise ParameterError(f"executor {self.spec}: cannot connect to the Dask scheduler at "
                                     f"{address.split('://', 1)[-1]}: {why} (is a Dask scheduler running there?)") from None
            n = len(self._client.scheduler_info().get("workers", {}))
            self.workers = n or 1
        log.info("dask executor %s (%d workers): %s", self.spec, self.workers, self._client)

    @property
    def client(self):
        """The underlying :class:`dask.distributed.Client`."""
        return self._client

    def _map(self, fn, items, desc, return_exceptions):
        from distributed import as_completed  # deferred: optional Dask, heavy

        fn = _portable(fn)
        # pure=False: every call runs (no deduplication of equal arguments across calls).
        futures = self._client.map(fn, items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[Any] = [None] * len(items)
        errors: dict[int, BaseException] = {}
        try:
            with progress_bar(len(items), desc) as bar:
                for fut in as_completed(futures):
                    i = index[fut.key]
                    if fut.status == "error":
                        errors[i] = fut.exception()
                    elif fut.status == "cancelled":
                        errors[i] = RuntimeError(f"item {i} was cancelled by the Dask cluster")
                    else:
                        results[i] = fut.result()
                    if i in errors and not return_exceptions:
                        # as serial would: raise the first failing item in input order
                        from distributed import wait  # deferred: optional Dask

                        self._client.cancel(futures[i + 1:])
                        wait(futures[:i])
                        for j, f in enumerate(futures[:i]):
                            if f.status == "error":
                                errors[j] = f.exception()
                        break
                    bar.update(1)
        finally:
            if errors and not return_exceptions:
                self._client.cancel(futures)
        if errors and not return_exceptions:
            raise errors[min(errors)]
        for i, err in errors.items():
            results[i] = Failure(i, err)
        return results

    def describe(self) -> dict[str, Any]:
        return {"spec": self.spec, "workers": self.workers}

    def close(self) -> None:
        client, cluster = self._client, self._cluster
        self._client = None  # type: ignore[assignment]  # closed: later calls are refused
        self._cluster = None
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _call_pickled(payload: bytes, item: Any) -> Any:
    """Run a function sent by value (see :func:`_portable`) on one item."""
    return pickle.loads(payload)(item)


def _portable(fn: Any) -> Any:
    """``fn``, or a wrapper that carries it by value when a worker could not import its module.

    Dask pickles a module-level function by reference (module and name). A worker process that
    cannot import that module (``__main__`` of a script, a test file loaded by path) fails to
    deserialise the task and loses its connection, and the run hangs. Such a function is pickled
    by value with cloudpickle instead and called through :func:`_call_pickled`, which every
    worker can import.
    """
    inner = fn
    while isinstance(inner, functools.partial):
        inner = inner.func
    mod = inspect.getmodule(inner)
    name = getattr(mod, "__name__", None)
    if mod is None or name is None:
        return fn
    top = name.partition(".")[0]
    if name != "__main__" and (
        top in sys.builtin_module_names
        or top in sys.stdlib_module_names
        or importlib.machinery.PathFinder.find_spec(top, sys.path) is not None
    ):
        return fn
    import cloudpickle  # type: ignore[import-untyped]  # deferred: comes with Dask, needed only for a Dask cluster

    registered = name in cloudpickle.list_registry_pickle_by_value()
    try:
        if not registered and name != "__main__":
            cloudpickle.register_pickle_by_value(mod)
        payload = cloudpickle.dumps(fn)
    finally:
        if not registered and name != "__main__":
            cloudpickle.unregister_pickle_by_value(mod)
    log.debug("dask: sending %r by value (module %s is not importable by workers)", fn, name)
    return functools.partial(_call_pickled, payload)


def get_executor(spec: str | Executor | None = None, *, workers: int | None = None, processes: bool = True) -> Executor:
    """Make the executor named by ``spec``.

    Parameters
    ----------
    spec : str, Executor or None
        ``"local"`` (default when None), ``"serial"``, ``"dask-local"``, or ``"dask://HOST:PORT"``
        (``"tcp://HOST:PORT"`` is accepted too). An :class:`Executor` is returned as it is.
    workers : int, optional
        Parallel workers for ``local`` and ``dask-local`` (default ``os.cpu_count()``).
    processes : bool
        For ``dask-local`` only: worker processes (True) or threads in this process (False).

    Returns
    -------
    Executor
        Use it as a context manager so workers are released::

            with get_executor("dask-local") as ex:
                out = ex.map(fn, items, desc="records")

    Raises
    ------
    ParameterError
        Unknown spec, bad worker count, or an unreachable scheduler.
    """
    if isinstance(spec, Executor):
        return spec
    if workers is not None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ParameterError(f"executor workers must be a positive integer, got {workers!r}")
    if not isinstance(spec, (str, type(None))):
        raise ParameterError(f"unknown executor {spec!r}: use one of {', '.join(SPECS)} or dask://HOST:PORT")
    s = (spec or "local").strip()
    if s == "local":
        return LocalPoolExecutor(workers)
    if s == "serial":
        return SerialExecutor()
    if s == "dask-local":
        return DaskExecutor(None, workers=workers, processes=processes)
    for prefix in ("dask://", "tcp://"):
        if s.startswith(prefix):
            hostport = parse_address(s)
            if hostport is None:
                raise ParameterError(f"executor {s!r}: expected dask://HOST:PORT, e.g. dask://127.0.0.1:8786")
            return DaskExecutor(f"tcp://{s[len(prefix):]}")
    raise ParameterError(
        f"unknown executor {spec!r}: use one of {', '.join(SPECS)} or dask://HOST:PORT"
    )
