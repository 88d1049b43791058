"""The stage registry: stage name -> (parameter schema, function(params, ctx) -> StageOutput).

A stage is a thin wrapper over library functions: it reads what earlier stages wrote (through
``ctx.upstream(name)``), calls the library, writes its files under the pipeline's output folder
(atomically) and returns a :class:`StageOutput` naming those files and a few JSON values that later
stages read. Stages never talk to each other any other way, so a cached stage can stand in for a
run one (its values and files come back from its manifest).

The nine stage names of the pipeline format are fixed (:data:`KNOWN_STAGES`); only those whose
library exists are registered in :data:`STAGES` (see :mod:`trackaccel.pipeline.library`). Naming a
known stage that is not available yet is an error that says so.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trackaccel.errors import Failure, InputError
from trackaccel.executor import get_executor
from trackaccel.pipeline.params import Param

if TYPE_CHECKING:  # pragma: no cover
    from trackaccel.executor import Executor
    from trackaccel.pipeline.runner import StageResult
    from trackaccel.pipeline.spec import PipelineSpec

log = logging.getLogger("trackaccel")

#: The stage names of the pipeline format, in their natural order (issue 6).
KNOWN_STAGES = ("ingest", "calibrate", "process", "batch", "stats", "damping", "fit", "settlement", "report")

#: Parameter keys that name a path below the output folder (a file, a table's base name or a
#: folder) in every built-in stage. A stage may name its own in :attr:`Stage.outputs`. Their
#: values are confined to the output folder and kept off the pipeline's inputs before anything
#: runs (:func:`trackaccel.pipeline.spec.parse_pipeline`).
OUTPUT_KEYS = ("folder", "output", "store", "figures", "displacement")


@dataclass
class StageOutput:
    """What a stage produced.

    Attributes
    ----------
    files : list of Path
        Every file the stage wrote (under the output folder). Hashed into the manifest; later
        stages' cache keys depend on their contents.
    values : dict
        JSON-serialisable values for later stages and for ``run --json`` (paths as strings
        relative to the pipeline root).
    failures : list of Failure (or dict)
        Items the stage could not process (:class:`trackaccel.errors.Failure`; a stage written
        elsewhere may still give ``{"item": ..., "reason": ...}`` dicts); the stage itself
        succeeded with the others.
    """

    files: list[Path] = field(default_factory=list)
    values: dict[str, Any] = field(default_factory=dict)
    failures: Sequence[Failure | dict[str, str]] = field(default_factory=list)


@dataclass(frozen=True)
class Stage:
    """A registered stage.

    Attributes
    ----------
    name : str
        The name used in pipeline files.
    summary : str
        One line for ``--help`` and the docs.
    params : mapping of str to Param
        The parameter schema (every allowed key, its type and default).
    run : callable
        ``run(params, ctx) -> StageOutput``.
    needs : tuple of str
        Stages that must come earlier in the pipeline (their outputs are read).
    uses : tuple of str
        Stages read when present earlier in the pipeline.
    inputs : callable, optional
        ``inputs(params, ctx) -> list[Path]``: files outside the output folder the stage reads
        (their SHA-256 goes into the cache key). Must not depend on upstream outputs.
    version : int
        Bumped when the stage's output for the same inputs changes, so old caches are redone.
    reads : callable, optional
        ``reads(params) -> names``: which of ``uses`` the stage reads with these parameters
        (default: all of them). A stage that does not read an upstream stage is not rerun when
        that stage's files change.
    outputs : tuple of str, optional
        The parameter keys naming paths below the output folder (default: those of
        :data:`OUTPUT_KEYS` the stage has).
    """

    name: str
    summary: str
    params: Mapping[str, Param]
    run: Callable[[dict[str, Any], StageContext], StageOutput]
    needs: tuple[str, ...] = ()
    uses: tuple[str, ...] = ()
    inputs: Callable[[dict[str, Any], StageContext], list[Path]] | None = None
    version: int = 1
    reads: Callable[[dict[str, Any]], tuple[str, ...]] | None = None
    outputs: tuple[str, ...] | None = None

    def output_keys(self) -> tuple[str, ...]:
        """The keys of this stage's parameters that name paths below the output folder."""
        keys = OUTPUT_KEYS if self.outputs is None else self.outputs
        return tuple(k for k in keys if k in self.params)

    def defaults(self) -> dict[str, Any]:
        return {k: p.default for k, p in self.params.items() if not p.required}

    def upstream_read(self, params: dict[str, Any]) -> tuple[str, ...]:
        """The upstream stages whose files this stage reads with these parameters (its cache key
        depends on exactly those): ``needs`` plus ``reads(params)``, or plus all of ``uses``."""
        extra = self.reads(params) if self.reads is not None else self.uses
        return tuple(dict.fromkeys((*self.needs, *extra)))


#: name -> Stage, for every stage whose library is available.
STAGES: dict[str, Stage] = {}


def register(stage: Stage, registry: dict[str, Stage] | None = None) -> Stage:
    """Add ``stage`` to ``registry`` (default :data:`STAGES`) and return it."""
    (STAGES if registry is None else registry)[stage.name] = stage
    return stage


def default_registry() -> dict[str, Stage]:
    """The built-in stages (importing their definitions on first call)."""
    # deferred on purpose: pipeline.library imports this module to register its stages
    from trackaccel.pipeline import library  # noqa: F401 - registers the stages

    return STAGES


def output_problem(out_dir: Path, rel: str | os.PathLike[str]) -> str | None:
    """Why ``rel`` is not a path below ``out_dir`` (None when it is).

    ``rel`` must be relative, and ``out_dir / rel`` resolved (``..`` and symlinks followed) must
    lie strictly inside ``out_dir`` resolved.
    """
    text = os.fspath(rel)
    if Path(text).is_absolute() or text.startswith("~"):
        return f"must be relative to the output folder {out_dir} (an absolute path is refused)"
    base = out_dir.resolve()
    target = (base / text).resolve()
    if target == base:
        return f"names the output folder {out_dir} itself (give a file or folder name below it)"
    if not target.is_relative_to(base):
        return f"resolves to {target}, outside the output folder {out_dir}"
    return None


class StageContext:
    """What a stage function sees besides its parameters.

    Attributes
    ----------
    pipeline : PipelineSpec
        The parsed pipeline.
    stage_id : str
        This stage's id in the pipeline.
    root : Path
        Folder relative paths in the pipeline are resolved against.
    out_dir : Path
        The output folder (``[pipeline] output``); stages write only below it.
    force : bool
        ``run --force``: a stage with a cache of its own (the batch's partitions) redoes it too.
    """

    def __init__(
        self,
        pipeline: PipelineSpec,
        stage_id: str,
        upstream: Mapping[str, StageResult],
        executor_factory: Callable[[], Executor] | None = None,
        *,
        force: bool = False,
    ) -> None:
        self.pipeline = pipeline
        self.stage_id = stage_id
        self.root = pipeline.root
        self.out_dir = pipeline.out_dir
        self.force = bool(force)
        self._upstream = dict(upstream)
        self._executor_factory = executor_factory

    # paths --------------------------------------------------------------------------------
    def path(self, p: str | os.PathLike[str]) -> Path:
        """``p`` resolved against the pipeline root (absolute paths are kept)."""
        p = Path(p).expanduser()
        return p if p.is_absolute() else self.root / p

    def output(self, rel: str | os.PathLike[str]) -> Path:
        """A path below the output folder.

        Raises
        ------
        InputError
            ``rel`` is absolute, or leads out of the output folder (``..``, a symlink), or is the
            output folder itself: the stage would write where it was not asked to.
        """
        why = output_problem(self.out_dir, rel)
        if why:
            raise InputError(self.pipeline.path, f"stage '{self.stage_id}': output path {str(rel)!r} {why}")
        return self.out_dir / rel

    def rel(self, p: str | os.PathLike[str]) -> str:
        """``p`` relative to the pipeline root when below it (for manifests and JSON)."""
        p = Path(p)
        try:
            return p.resolve().relative_to(self.root.resolve()).as_posix()
        except ValueError:
            return str(p)

    def glob(self, patterns: Iterable[str], *, what: str = "files") -> list[Path]:
        """Sorted, de-duplicated files matching ``patterns`` (relative to the root).

        Raises
        ------
        InputError
            A pattern that matches no file.
        """
        found: dict[Path, None] = {}
        for pat in patterns:
            p = self.path(pat)
            if any(ch in str(pat) for ch in "*?["):
                anchor = Path(p.anchor) if p.is_absolute() else self.root
                rel = p.relative_to(anchor) if p.is_absolute() else Path(pat)
                hits = sorted(q for q in anchor.glob(str(rel)) if q.is_file())
            else:
                hits = [p] if p.is_file() else []
            if not hits:
                raise InputError(self.pipeline.path, f"stage '{self.stage_id}': no {what} match {pat!r} (root {self.root})")
            for h in hits:
                found[h] = None
        return list(found)

    # upstream -----------------------------------------------------------------------------
    def upstream(self, name: str) -> StageResult | None:
        """The result of the latest earlier stage with this id or stage name, or None."""
        return self._upstream.get(name)

    def all_failed(self, what: str, failures: Sequence[Failure | Mapping[str, Any]]) -> InputError:
        """The one-line error of a stage none of whose items succeeded: ``stage 'ID': WHAT
        (item: reason; ...)``, naming the pipeline file. Raise what it returns."""
        why = "; ".join(f"{f.item}: {f.reason}" if f.item else f.reason for f in map(Failure.from_dict, failures))
        return InputError(self.pipeline.path, f"stage '{self.stage_id}': {what} ({why})")

    def need(self, name: str) -> StageResult:
        """Like :meth:`upstream` but the stage must be there (the spec checked it)."""
        res = self._upstream.get(name)
        if res is None:  # pragma: no cover - prevented by spec validation
            raise InputError(self.pipeline.path, f"stage '{self.stage_id}' needs stage '{name}' earlier in the pipeline")
        return res

    # work ---------------------------------------------------------------------------------
    @property
    def executor(self) -> Executor:
        """The run's executor (started on first use, shared by every stage, closed by the runner)."""
        if self._executor_factory is None:
            ex = get_executor("serial")
            self._executor_factory = lambda: ex
        return self._executor_factory()

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any], *, desc: str) -> list[Any]:
        """``executor.map(fn, items, return_exceptions=True)``: a bad item becomes a Failure."""
        return self.executor.map(fn, list(items), desc=f"{self.stage_id}: {desc}", return_exceptions=True)
