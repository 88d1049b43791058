"""Read and validate a pipeline file (``pipelines/*.toml``) in full before anything runs.

The format (see ``docs/pipelines.md``)::

    [pipeline]
    name = "thesis"                 # optional, default: the file name
    description = "..."             # optional
    root = ".."                     # folder that relative paths mean, relative to this file
    output = "reports"              # output folder, relative to root
    executor = "local"              # optional default for --executor

    [[stages]]
    stage = "ingest"                # one of the registered stage names
    id = "ingest"                   # optional, unique; default: the stage name
    inputs = ["raw/records/*.txt"]  # the stage's own parameters, as in its schema
    ...

Every problem in the file (TOML syntax, unknown section or key, unknown stage, unknown or
mistyped parameter, a stage whose required upstream stage is missing, duplicate ids) is collected
and reported together in one :class:`SpecError` naming the file, stage and key, and listing what is
allowed. Types and ranges are checked the one way every configuration is (:mod:`trackaccel.schema`,
msgspec): the tables' keys against :data:`PIPELINE_TYPES`, a stage's keys against its parameters'
declared types (:func:`trackaccel.pipeline.params.check_value`).

Confinement (:func:`confinement_problems`): every output key of a stage (``folder``, ``output``,
``store``, ...) must name a path strictly inside the output folder, and no output (the output
folder, its run record and cache, or a stage's output path) may be, or lie inside, an input of
the same pipeline (a ``path`` or ``glob`` key of any stage); a stage output folder may not hold
one either. So a pipeline file cannot write outside its output folder nor over its own data.
"""

from __future__ import annotations

import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from msgspec import Meta

from trackaccel.errors import InputError
from trackaccel.executor import SPECS
from trackaccel.pipeline.params import check_value
from trackaccel.pipeline.stages import KNOWN_STAGES, Stage, default_registry, output_problem
from trackaccel.schema import FieldError, Text, check_table
from trackaccel.schema import check_value as check_value_as

#: Keys of the ``[pipeline]`` table.
PIPELINE_KEYS = ("name", "description", "root", "output", "executor")
#: Their declared types (checked by :func:`trackaccel.schema.check_table`): strings without NUL.
PIPELINE_TYPES: dict[str, Any] = dict.fromkeys(PIPELINE_KEYS, Text)
#: Keys of a ``[[stages]]`` entry that are not stage parameters.
STAGE_META_KEYS = ("stage", "id")
#: The top level of a pipeline file.
_TOP_TYPES: dict[str, Any] = {"pipeline": dict[str, Any], "stages": list[dict[str, Any]]}
#: A stage id: a name of letters, digits, '_' or '-'.
_ID_TYPE = Annotated[str, Meta(pattern=r"^[A-Za-z][A-Za-z0-9_-]*$")]


class SpecError(InputError):
    """A pipeline file that cannot be run. ``problems`` lists every problem found (one line each)."""

    def __init__(self, source, problem, *, line=None, field=None, problems=()):  # noqa: D107
        super().__init__(source, problem, line=line, field=field)
        self.problems = list(problems) or [problem]


@dataclass(frozen=True)
class StageSpec:
    """One validated stage of a pipeline.

    Attributes
    ----------
    id : str
        Unique id in the pipeline (cache manifests are named after it).
    stage : str
        The registered stage name.
    params : dict
        Every parameter of the stage's schema: the file's values, the defaults for the rest.
    given : tuple of str
        The parameter keys the file set explicitly.
    line : int or None
        Line of the ``[[stages]]`` header in the file.
    """

    id: str
    stage: str
    params: dict[str, Any]
    given: tuple[str, ...] = ()
    line: int | None = None


@dataclass(frozen=True)
class PipelineSpec:
    """A validated pipeline.

    Attributes
    ----------
    path : Path
        The pipeline file.
    name, description : str
    root : Path
        Absolute folder against which relative paths are resolved.
    out_dir : Path
        Absolute output folder.
    executor : str or None
        The file's default executor spec.
    stages : tuple of StageSpec
        In run order.
    """

    path: Path
    name: str
    description: str
    root: Path
    out_dir: Path
    executor: str | None
    stages: tuple[StageSpec, ...] = field(default_factory=tuple)

    @property
    def cache_dir(self) -> Path:
        """Where stage manifests live: ``<output>/.cache``."""
        return self.out_dir / ".cache"

    def stage(self, stage_id: str) -> StageSpec:
        for s in self.stages:
            if s.id == stage_id:
                return s
        raise KeyError(stage_id)


def _stage_header_lines(text: str) -> list[int]:
    """1-based line numbers of the ``[[stages]]`` headers, in order."""
    return [i for i, ln in enumerate(text.splitlines(), 1) if re.match(r"^\s*\[\[\s*stages\s*\]\]", ln)]


def _fmt_allowed(names) -> str:
    return ", ".join(sorted(names)) if names else "(none)"


def parse_pipeline(path: str | os.PathLike[str], registry: Mapping[str, Stage] | None = None) -> PipelineSpec:
    """Read and validate a pipeline file.

    Parameters
    ----------
    path : str or PathLike
        The ``.toml`` file.
    registry : mapping, optional
        Stage name -> :class:`~trackaccel.pipeline.stages.Stage`; default: the built-in stages.

    Returns
    -------
    PipelineSpec

    Raises
    ------
    InputError
        The file is missing, unreadable or not TOML.
    SpecError
        Anything else wrong with it; every problem is listed.
    """
    path = Path(path)
    reg = default_registry() if registry is None else registry
    if not path.is_file():
        raise InputError(path, "pipeline file not found" if not path.exists() else "not a file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(path, f"cannot read pipeline file: {err}") from None
    if not text.strip():
        raise InputError(path, "pipeline file is empty")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        m = re.search(r"\(at line (\d+)", str(err))
        raise InputError(path, f"not valid TOML: {err}", line=int(m.group(1)) if m else None) from None

    problems: list[str] = []
    top, errs = check_table(_TOP_TYPES, doc)
    for e in errs:
        if e.reason == "unknown":
            problems.append(f"unknown top-level key '{e.key}' (allowed: {', '.join(_TOP_TYPES)})")
        elif e.key == "pipeline":
            problems.append("'pipeline' must be a table ([pipeline])")
        else:
            problems.append("'stages' must be an array of tables ([[stages]] entries)")
    strs, errs = check_table(PIPELINE_TYPES, top.get("pipeline", {}))
    for e in errs:
        if e.reason == "unknown":
            problems.append(f"[pipeline]: unknown key '{e.key}' (allowed: {', '.join(PIPELINE_KEYS)})")
        elif e.reason == "text":
            problems.append(f"[pipeline]: key '{e.key}' contains a NUL character (\\u0000)")
        else:
            problems.append(f"[pipeline]: key '{e.key}' must be a string, got {type(e.value).__name__} {e.value!r}")
    root = (path.parent / strs.get("root", ".")).resolve()
    out_dir = (root / strs.get("output", "reports")).resolve()
    executor = strs.get("executor")
    if executor is not None:
        if executor not in SPECS and not re.match(r"^(dask|tcp)://[^:/]+:\d+$", executor):
            problems.append(
                f"[pipeline]: executor {executor!r} is not one of {', '.join(SPECS)} or dask://HOST:PORT"
            )

    raw_stages = top.get("stages", [])
    header_lines = _stage_header_lines(text)

    specs: list[StageSpec] = []
    seen_ids: set[str] = set()
    seen_stages: set[str] = set()
    for i, entry in enumerate(raw_stages):
        line = header_lines[i] if i < len(header_lines) else None
        where = f"stage {i + 1}" + (f" (line {line})" if line else "")
        name = entry.get("stage")
        if not isinstance(name, str) or not name:
            problems.append(f"{where}: missing key 'stage' (the stage name: {_fmt_allowed(reg)})")
            continue
        where = f"{where} '{name}'"
        if name not in reg:
            if name in KNOWN_STAGES:
                problems.append(
                    f"{where}: stage '{name}' is not available in this version of trackaccel "
                    f"(available: {_fmt_allowed(reg)})"
                )
            else:
                problems.append(f"{where}: unknown stage '{name}' (allowed: {_fmt_allowed(reg)})")
            continue
        st = reg[name]
        sid = entry.get("id", name)
        try:
            check_value_as(_ID_TYPE, sid, key="id")
        except FieldError:
            problems.append(f"{where}: key 'id' must be a name of letters, digits, '_' or '-', got {sid!r}")
            sid = name
        if sid in seen_ids:
            problems.append(f"{where}: id '{sid}' is used twice (give the stage a distinct 'id')")
        seen_ids.add(sid)
        params = st.defaults()
        given = []
        for key, val in entry.items():
            if key in STAGE_META_KEYS:
                continue
            p = st.params.get(key)
            if p is None:
                allowed = [*STAGE_META_KEYS, *st.params]
                problems.append(f"{where}: unknown key '{key}' (allowed: {', '.join(allowed)})")
                continue
            val, why = check_value(p, val)
            if why:
                problems.append(f"{where}: key '{key}' {why}")
                continue
            params[key] = val
            given.append(key)
        for key, p in st.params.items():
            if p.required and key not in entry:  # a bad value is reported once, as bad
                problems.append(f"{where}: missing required key '{key}' ({p.describe()})")
        for dep in st.needs:
            if dep not in seen_stages:
                problems.append(f"{where}: needs a '{dep}' stage earlier in the pipeline")
        seen_stages.add(name)
        specs.append(StageSpec(id=sid, stage=name, params=params, given=tuple(given), line=line))

    if not problems:
        problems.extend(confinement_problems(specs, reg, root, out_dir))
    if problems:
        n = len(problems)
        head_msg = problems[0] if n == 1 else f"{n} problems: " + "; ".join(problems)
        raise SpecError(path, head_msg, problems=problems)

    return PipelineSpec(
        path=path.resolve(),
        name=strs.get("name", path.stem),
        description=strs.get("description", ""),
        root=root,
        out_dir=out_dir,
        executor=executor,
        stages=tuple(specs),
    )


_GLOB_CHARS = "*?["


def _is_file(p: Path) -> bool:
    try:
        return p.is_file()
    except OSError:  # a name the system rejects (too long): the runner's pre-flight reports it
        return False


def _input_paths(ss: StageSpec, st: Stage, root: Path) -> list[tuple[str, Path]]:
    """``(key, resolved path)`` of every input a stage names: its ``path`` keys, and the fixed
    folder part of each ``glob`` pattern (``raw/records/*.txt`` -> ``raw/records``)."""
    outs = set(st.output_keys())
    found: list[tuple[str, Path]] = []
    for key, p in st.params.items():
        val = ss.params.get(key)
        if key in outs or val is None or p.kind not in ("path", "glob"):
            continue
        for v in (val if isinstance(val, list) else [val]):
            parts = Path(v).expanduser().parts
            fixed = []
            for part in parts:
                if any(ch in part for ch in _GLOB_CHARS):
                    break
                fixed.append(part)
            if not fixed:
                continue
            q = Path(*fixed)
            found.append((key, (q if q.is_absolute() else root / q).resolve()))
    return found


def confinement_problems(specs: list[StageSpec] | tuple[StageSpec, ...], reg: Mapping[str, Stage],
                         root: Path, out_dir: Path,
                         files: list[tuple[str, str, Path]] | None = None) -> list[str]:
    """Every output path that leaves the output folder or meets an input of the pipeline.

    Parameters
    ----------
    specs : list of StageSpec
    reg : mapping
        The stage registry.
    root, out_dir : Path
        The pipeline's root and output folder (absolute).
    files : list of (stage id, key, Path), optional
        Input files found for the stages (their globs expanded), checked besides the keys.

    Returns
    -------
    list of str
        One problem per offending key, naming the stage, the key and the path.
    """
    problems: list[str] = []
    inputs: list[tuple[str, str, Path]] = []  # (stage id, key, path)
    for ss in specs:
        inputs += [(ss.id, key, p) for key, p in _input_paths(ss, reg[ss.stage], root)]
    inputs += [(sid, key, Path(p).resolve()) for sid, key, p in files or ()]

    def clash(target: Path, *, holds: bool) -> str | None:
        for sid, key, p in inputs:
            if target == p or target.is_relative_to(p):
                return f"is or lies inside input {p} (stage '{sid}' key '{key}')"
            if holds and p.is_relative_to(target):
                return f"holds input {p} (stage '{sid}' key '{key}')"
            if holds and p.with_suffix("") == target and _is_file(p):
                return f"is the base name of input file {p} (stage '{sid}' key '{key}')"
        return None

    base = out_dir.resolve()
    for what, target in (("output", base), ("run record", base / "pipeline.json"), ("cache", base / ".cache")):
        why = clash(target, holds=what != "output")
        if why:
            problems.append(f"[pipeline]: key 'output' = {str(out_dir)!r}: the {what} {target} {why}; "
                            "outputs may not overwrite inputs")
    for ss in specs:
        st = reg[ss.stage]
        where = f"stage '{ss.id}'" + (f" (line {ss.line})" if ss.line else "")
        for key in st.output_keys():
            val = ss.params.get(key)
            if not isinstance(val, str):
                continue
            why = output_problem(out_dir, val)
            if why:
                problems.append(f"{where}: key '{key}' = {val!r} {why}")
                continue
            target = (base / val).resolve()
            why = clash(target, holds=True)
            if why:
                problems.append(f"{where}: key '{key}' = {val!r} writes {target}, which {why}; "
                                "outputs may not overwrite inputs")
    return problems
