"""Run a pipeline: validate it in full, then run (or take from the cache) each stage in order.

Per stage the result says ``ran``, ``cached``, ``failed`` (with the one-line reason) or
``skipped`` (a stage it needs failed); ``--dry-run`` says ``would run`` or ``cached`` instead and
writes nothing. Independent work inside a stage (records of a batch, runs of a sweep) goes
through one :mod:`trackaccel.executor` shared by the whole run and closed at its end.

After the run, ``<output>/pipeline.json`` records the pipeline file, every stage's status,
parameters, cache key, input and output files with their SHA-256, the executor, and the
trackaccel/Python versions (:func:`trackaccel.provenance.provenance`).
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from trackaccel.errors import Failure, InputError, ParameterError, TrackaccelError
from trackaccel.executor import Executor, check_spec, get_executor
from trackaccel.fsutil import atomic_write_text
from trackaccel.jsonable import to_jsonable
from trackaccel.pipeline import cache
from trackaccel.pipeline.code import code_files
from trackaccel.pipeline.spec import PipelineSpec, confinement_problems, parse_pipeline
from trackaccel.pipeline.stages import Stage, StageContext, StageOutput, default_registry
from trackaccel.provenance import file_sha256, project_root, provenance, unrooted

log = logging.getLogger("trackaccel")

#: Stage statuses.
RAN, CACHED, FAILED, SKIPPED, WOULD_RUN = "ran", "cached", "failed", "skipped", "would run"


@dataclass
class StageResult:
    """The outcome of one stage.

    Attributes
    ----------
    id, stage : str
        The stage's id in the pipeline and its registered name.
    status : str
        ``"ran"``, ``"cached"``, ``"failed"``, ``"skipped"`` or (dry run) ``"would run"``.
    reason : str
        Why it failed, was skipped, or runs again (empty when cached).
    key : str
        Cache key (empty when it could not be computed).
    seconds : float
        Wall time of this run of the stage [s] (0 when cached; the manifest keeps the original).
    params : dict
        The parameters it ran with.
    inputs, files : list of dict
        ``{"path", "sha256"}`` of the files read and written.
    values : dict
        The stage's JSON values.
    failures : list of dict
        Items it could not process (``{"item", "reason"}``).
    """

    id: str
    stage: str
    status: str
    reason: str = ""
    key: str = ""
    seconds: float = 0.0
    params: dict[str, Any] = field(default_factory=dict)
    inputs: list[dict[str, str]] = field(default_factory=list)
    files: list[dict[str, str]] = field(default_factory=list)
    values: dict[str, Any] = field(default_factory=dict)
    failures: list[dict[str, str]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status in (RAN, CACHED, WOULD_RUN)

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "stage": self.stage,
            "status": self.status,
            "reason": self.reason,
            "key": self.key,
            "seconds": round(self.seconds, 4),
            "params": self.params,
            "inputs": self.inputs,
            "outputs": self.files,
            "values": self.values,
            "failures": self.failures,
        }


@dataclass
class PipelineResult:
    """The outcome of :func:`run_pipeline`.

    Attributes
    ----------
    spec : PipelineSpec
    stages : list of StageResult
        In run order.
    executor : dict
        Which executor was (or would be) used.
    wall_time_s : float
        Wall time of the whole run [s].
    dry_run : bool
    provenance : dict
        Inputs with SHA-256, parameters per stage, steps (see :mod:`trackaccel.provenance`).
    """

    spec: PipelineSpec
    stages: list[StageResult]
    executor: dict[str, Any]
    wall_time_s: float
    dry_run: bool = False
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when no stage failed or was skipped (item failures inside a stage do not count)."""
        return all(s.ok for s in self.stages)

    def status(self, stage_id: str) -> str:
        return self.stage(stage_id).status

    def stage(self, stage_id: str) -> StageResult:
        for s in self.stages:
            if s.id == stage_id:
                return s
        raise KeyError(stage_id)

    @property
    def outputs(self) -> list[str]:
        """Every output file (relative to the root), in stage order."""
        return [f["path"] for s in self.stages for f in s.files]

    def to_dict(self, *, portable: bool = False) -> dict[str, Any]:
        """The ``run --json`` object. ``portable``: the pipeline file and the output folder
        relative to the root, the root relative to the pipeline file's folder (as
        ``pipeline.json`` records them, so that copies of a project write the same record)."""
        spec = self.spec
        if portable:
            rel = cache.rel_to(spec.root)
            where = {"pipeline": rel(spec.path), "root": Path(os.path.relpath(spec.root, spec.path.parent)).as_posix(),
                     "output_dir": rel(spec.out_dir)}
            prov = dict(self.provenance)
            if "pipeline_file" in prov:
                prov["pipeline_file"] = {**prov["pipeline_file"], "path": rel(spec.path)}
            stages = [unrooted(s.to_dict(), spec.root) for s in self.stages]
        else:
            where = {"pipeline": str(spec.path), "root": str(spec.root), "output_dir": str(spec.out_dir)}
            prov = self.provenance
            stages = [s.to_dict() for s in self.stages]
        return {
            "pipeline": where["pipeline"],
            "name": self.spec.name,
            "ok": self.ok,
            "dry_run": self.dry_run,
            "root": where["root"],
            "output_dir": where["output_dir"],
            "executor": self.executor,
            "wall_time_s": round(self.wall_time_s, 4),
            "counts": {st: sum(1 for s in self.stages if s.status == st) for st in (RAN, CACHED, FAILED, SKIPPED, WOULD_RUN)},
            "stages": stages,
            "outputs": self.outputs,
            "failures": [{"stage": s["id"], **f} for s in stages for f in s["failures"]],
            "provenance": prov,
        }


class _LazyExecutor:
    """Makes the executor on first use, so cached runs and dry runs start no workers.

    An executor that cannot be made (an unreachable scheduler) is tried once per run: every later
    stage gets the same error at once instead of waiting for the connection again.
    """

    def __init__(self, spec: str | Executor | None, workers: int | None) -> None:
        self.spec = spec
        self.workers = workers
        self.made: Executor | None = None
        self.error: TrackaccelError | None = None
        self.owned = not isinstance(spec, Executor)

    def __call__(self) -> Executor:
        if self.error is not None:
            raise self.error
        if self.made is None:
            try:
                self.made = get_executor(self.spec, workers=self.workers)
            except TrackaccelError as err:
                self.error = err
                raise
        return self.made

    def describe(self) -> dict[str, Any]:
        if self.made is not None:
            return {**self.made.describe(), "started": True}
        if isinstance(self.spec, Executor):
            return {**self.spec.describe(), "started": False}
        return {"spec": self.spec or "local", "workers": self.workers, "started": False}

    def close(self) -> None:
        if self.made is not None and self.owned:
            self.made.close()


def _upstream_inputs(stage: Stage, params: dict[str, Any], upstream: Mapping[str, StageResult]) -> list[dict[str, str]]:
    files: list[dict[str, str]] = []
    for dep in stage.upstream_read(params):
        res = upstream.get(dep)
        if res is not None:
            files.extend(res.files)
    return files


def run_pipeline(
    path: str | os.PathLike[str],
    *,
    executor: str | Executor | None = None,
    force: bool = False,
    dry_run: bool = False,
    workers: int | None = None,
    registry: Mapping[str, Stage] | None = None,
) -> PipelineResult:
    """Run the pipeline in ``path``; stages whose inputs and parameters are unchanged are cached.

    Parameters
    ----------
    path : str or PathLike
        A pipeline TOML file (format: ``docs/pipelines.md``).
    executor : str or Executor, optional
        ``"local"``, ``"serial"``, ``"dask-local"`` or ``"dask://HOST:PORT"``; default: the file's
        ``[pipeline] executor``, else ``"local"``. An Executor passed in is used and not closed.
    force : bool
        Run every stage even if its cache is valid.
    dry_run : bool
        Validate and report what would run; write nothing, start no workers.
    workers : int, optional
        Worker count for ``local`` / ``dask-local``.
    registry : mapping, optional
        Stage registry (default: the built-in stages).

    Returns
    -------
    PipelineResult
        Per-stage status, files, values and failures; ``result.ok`` is False when a stage failed.

    Raises
    ------
    InputError, SpecError, ParameterError
        The pipeline file is wrong, an executor spec is malformed, or a stage's input files are
        missing. All of these are found before any stage runs.
    """
    t_start = time.perf_counter()
    reg = default_registry() if registry is None else registry
    spec = parse_pipeline(path, reg)
    ex_spec = executor if executor is not None else spec.executor
    check_spec(ex_spec)
    lazy = _LazyExecutor(ex_spec, workers)

    # Pre-flight: every stage's own input files must exist before anything runs.
    external: dict[str, list[Path]] = {}
    problems: list[str] = []
    for ss in spec.stages:
        st = reg[ss.stage]
        ctx = StageContext(spec, ss.id, {}, lazy)
        try:
            external[ss.id] = list(st.inputs(ss.params, ctx)) if st.inputs else []
            missing = [p for p in external[ss.id] if not Path(p).is_file()]
        except TrackaccelError as err:
            if isinstance(err, InputError) and Path(err.source) == spec.path:
                problems.append(err.problem)
            else:
                problems.append(str(err))
            continue
        except OSError as err:  # a path the system rejects (too long, no permission, ...)
            problems.append(f"stage '{ss.id}': cannot use its input paths: {err.strerror or err}"
                            f"{' (' + _short(err.filename) + ')' if getattr(err, 'filename', None) else ''}")
            continue
        for p in missing:
            problems.append(f"stage '{ss.id}': input file {_short(p)} not found")
    if not problems:  # the files the globs found may not be outputs either
        found = [(sid, "inputs", p) for sid, files in external.items() for p in files]
        problems += confinement_problems(spec.stages, reg, spec.root, spec.out_dir, files=found)
    if problems:
        raise InputError(spec.path, "; ".join(problems))
    input_files = {Path(p).resolve() for files in external.values() for p in files}

    rel = cache.rel_to(spec.root)

    def resolve(p: str) -> Path:
        q = Path(p)
        return q if q.is_absolute() else spec.root / q

    results: list[StageResult] = []
    upstream: dict[str, StageResult] = {}
    try:
        lock = None if dry_run else _acquire_lock(spec)
    except OSError as err:
        raise InputError(_short(spec.out_dir), f"cannot write the output folder: {err.strerror or err}") from None
    try:
        for ss in spec.stages:
            st = reg[ss.stage]
            res = StageResult(id=ss.id, stage=ss.stage, status=FAILED, params=ss.params)
            reads = st.upstream_read(ss.params)
            blocked = [d for d in reads if d in upstream and not upstream[d].ok]
            pending = [d for d in reads if d in upstream and upstream[d].status == WOULD_RUN]
            if blocked:
                res.status = SKIPPED
                res.reason = f"upstream stage '{upstream[blocked[0]].id}' {upstream[blocked[0]].status}"
            elif pending:
                res.status = WOULD_RUN
                res.reason = f"after upstream stage '{upstream[pending[0]].id}'"
            else:
                ext = [{"path": rel(p), "sha256": file_sha256(p)} for p in external[ss.id]]
                res.inputs = ext + _upstream_inputs(st, ss.params, upstream)
                code = code_files(st.run)
                res.key = cache.cache_key(st.name, st.version, ss.params, res.inputs, code=code)
                cached_reason = "forced (--force)" if force else None
                m = None
                if not force:
                    m = cache.load_manifest(spec.cache_dir, ss.id)
                    if m is None:
                        cached_reason = "no cache"
                    elif m.key != res.key:
                        cached_reason = _why_changed(m, ss.params, res.inputs, code)
                    else:
                        cached_reason = cache.outputs_intact(m, resolve)
                if cached_reason is None and m is not None:
                    res.status = CACHED
                    res.files, res.values, res.failures = m.files, m.values, m.failures
                elif dry_run:
                    res.status = WOULD_RUN
                    res.reason = cached_reason or ""
                else:
                    res.reason = cached_reason or ""
                    log.info("stage %s: running (%s)", ss.id, res.reason)
                    _run_stage(st, ss, spec, upstream, lazy, res, rel, code, force=force, inputs=input_files)
            if res.status == RAN:
                log.info("stage %s: ran in %.2f s", ss.id, res.seconds)
            else:
                log.info("stage %s: %s%s", ss.id, res.status, f" ({res.reason})" if res.reason else "")
            results.append(res)
            upstream[ss.id] = res
            upstream[ss.stage] = res
    finally:
        lazy.close()
        if lock is not None:
            lock.unlink(missing_ok=True)

    wall = time.perf_counter() - t_start
    prov = provenance(
        params={s.id: s.params for s in results},
        steps=[{"name": s.stage, "id": s.id, "status": s.status, "key": s.key} for s in results],
    )
    seen: dict[str, str] = {}
    for s in results:
        for f in s.inputs:
            seen.setdefault(f["path"], f["sha256"])
    prov["inputs"] = [{"path": p, "sha256": h} for p, h in seen.items()]
    prov["pipeline_file"] = {"path": str(spec.path), "sha256": file_sha256(spec.path)}
    result = PipelineResult(spec=spec, stages=results, executor=lazy.describe(), wall_time_s=wall, dry_run=dry_run, provenance=prov)
    if not dry_run:
        atomic_write_text(spec.out_dir / "pipeline.json", json.dumps(to_jsonable(result.to_dict(portable=True)), indent=1))
    return result


def _short(p: Any, n: int = 120) -> str:
    """A path for a message: at most ``n`` characters (the middle elided)."""
    s = str(p)
    return s if len(s) <= n else s[: n // 2 - 2] + "..." + s[-(n // 2 - 1):]


def _acquire_lock(spec: PipelineSpec) -> Path:
    """Take ``<output>/.cache/run.lock`` (holding our PID), so two runs never write one folder.

    A lock left by a process that no longer exists (a killed run) is taken over.
    """
    spec.cache_dir.mkdir(parents=True, exist_ok=True)
    lock = spec.cache_dir / "run.lock"
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                pid = int(lock.read_text().strip() or 0)
            except (OSError, ValueError):
                pid = 0
            if pid and pid != os.getpid() and _alive(pid):
                raise InputError(spec.out_dir, f"another trackaccel run (pid {pid}) is writing this output folder; "
                                 f"wait for it, or remove {lock} if no run is going on") from None
            log.warning("taking over a stale lock %s (pid %s is not running)", lock, pid or "?")
            lock.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(str(os.getpid()))
        return lock
    raise InputError(spec.out_dir, f"cannot take the run lock {lock}")  # pragma: no cover - racing runs


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def _why_changed(m: cache.Manifest, params: dict[str, Any], inputs: list[dict[str, str]], code: dict[str, str]) -> str:
    if m.params != params:
        keys = sorted(k for k in set(m.params) | set(params) if m.params.get(k) != params.get(k))
        return "parameters changed: " + ", ".join(keys) if keys else "parameters changed"
    old = {i["path"]: i["sha256"] for i in m.inputs}
    new = {i["path"]: i["sha256"] for i in inputs}
    changed = sorted(p for p in set(old) | set(new) if old.get(p) != new.get(p))
    if changed:
        more = f" (+{len(changed) - 3} more)" if len(changed) > 3 else ""
        return "inputs changed: " + ", ".join(changed[:3]) + more
    edited = sorted(f for f in set(m.code) | set(code) if m.code.get(f) != code.get(f))
    if edited:
        more = f" (+{len(edited) - 3} more)" if len(edited) > 3 else ""
        return "code changed: " + ", ".join(edited[:3]) + more
    return "stage or trackaccel version changed"


def _run_stage(st: Stage, ss, spec: PipelineSpec, upstream, lazy, res: StageResult, rel, code, *,
               force: bool = False, inputs: set[Path] | frozenset[Path] = frozenset()) -> None:
    # a stage sees only the upstream stages its cache key covers, so what it reads is what it hashed
    reads = set(st.upstream_read(ss.params))
    visible = {k: v for k, v in upstream.items() if v.stage in reads}
    ctx = StageContext(spec, ss.id, visible, lazy, force=force)
    out_root = spec.out_dir.resolve()
    t0 = time.perf_counter()
    try:
        with project_root(spec.root):  # results record paths relative to the project
            out = st.run(dict(ss.params), ctx)
        if not isinstance(out, StageOutput):  # pragma: no cover - programming error in a stage
            raise TypeError(f"stage {st.name} returned {type(out).__name__}, not StageOutput")
        files = []
        for p in out.files:
            p = Path(p)
            if not p.is_file():
                raise InputError(p, f"stage '{ss.id}' said it wrote this file, but it is not there")
            q = p.resolve()
            if not q.is_relative_to(out_root):
                raise InputError(spec.path, f"stage '{ss.id}' wrote {q}, outside the output folder {spec.out_dir}")
            if q in inputs:
                raise InputError(spec.path, f"stage '{ss.id}' wrote {q}, an input of this pipeline")
            files.append({"path": rel(p), "sha256": file_sha256(p)})
        owners = {f["path"]: r.id for r in {id(r): r for r in upstream.values()}.values() for f in r.files}
        clash = [f["path"] for f in files if f["path"] in owners]
        if clash:
            raise ParameterError(
                f"{spec.path}: stage '{ss.id}' wrote {clash[0]}, which stage '{owners[clash[0]]}' wrote "
                f"before it{f' (and {len(clash) - 1} more)' if len(clash) > 1 else ''}; give one of them a "
                "distinct output/folder key"
            )
        res.files = files
        res.values = to_jsonable(out.values)
        res.failures = unrooted([Failure.from_dict(f).to_dict() for f in out.failures], spec.root)
        res.seconds = time.perf_counter() - t0
        res.status = RAN
        cache.save_manifest(
            spec.cache_dir,
            cache.Manifest(
                stage_id=ss.id, stage=st.name, key=res.key, params=ss.params, inputs=res.inputs,
                files=res.files, values=res.values, failures=res.failures, seconds=res.seconds, code=code,
            ),
        )
    except TrackaccelError as err:
        res.status, res.reason = FAILED, str(err)
    except Exception as err:
        if os.environ.get("TRACKACCEL_DEBUG"):
            raise
        log.debug("stage %s crashed", ss.id, exc_info=True)
        res.status, res.reason = FAILED, f"internal error: {type(err).__name__}: {err}".replace("\n", " ")
    if res.status == FAILED:
        res.seconds = time.perf_counter() - t0
        cache.drop_manifest(spec.cache_dir, ss.id)


