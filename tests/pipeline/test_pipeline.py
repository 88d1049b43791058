"""Pipelines as data: validation in full before anything runs, caching by content hash, stage
status and failure handling, executor independence, and the ``run`` command.

Most tests use a tiny registry of arithmetic stages defined here (their outputs are exact, so a
cache hit and a rerun are told apart by content), plus the real thesis pipeline for the command.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from trackaccel.cli import main
from trackaccel.errors import InputError, ParameterError
from trackaccel.pipeline import SpecError, parse_pipeline, run_pipeline
from trackaccel.pipeline.params import REQUIRED, Param
from trackaccel.pipeline.stages import Stage, StageOutput, register

REPO = Path(__file__).resolve().parents[2]


# ----------------------------------------------------------------------------------------------
# a small registry: numbers in text files; read -> scale -> total, and an independent 'count'
# ----------------------------------------------------------------------------------------------
def _read_numbers(path: str) -> float:
    """Sum of the numbers in a file (module level: picklable for process and Dask executors)."""
    text = Path(path).read_text()
    try:
        return sum(float(w) for w in text.split())
    except ValueError:
        raise InputError(path, "not a list of numbers") from None


def _read_inputs(params, ctx):
    return ctx.glob(params["inputs"], what="number files")


def _read_run(params, ctx):
    files = _read_inputs(params, ctx)
    sums = ctx.map(_read_numbers, [str(f) for f in files], desc="files")
    out, failures, good = ctx.output("sums.json"), [], {}
    for f, s in zip(files, sums, strict=True):
        if not s and not isinstance(s, float):
            failures.append({"item": ctx.rel(f), "reason": s.message})
        else:
            good[ctx.rel(f)] = s
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(good, sort_keys=True))
    return StageOutput(files=[out], values={"sums": str(out)}, failures=failures)


def _scale_run(params, ctx):
    sums = json.loads(Path(ctx.need("read").values["sums"]).read_text())
    out = ctx.output("scaled.json")
    out.write_text(json.dumps({k: v * params["factor"] for k, v in sums.items()}, sort_keys=True))
    return StageOutput(files=[out], values={"scaled": str(out)})


def _total_run(params, ctx):
    scaled = json.loads(Path(ctx.need("scale").values["scaled"]).read_text())
    if params["fail"]:
        raise ParameterError("total: asked to fail")
    out = ctx.output("total.txt")
    total = sum(scaled.values()) + params["offset"]
    out.write_text(f"{total!r}\n")
    return StageOutput(files=[out], values={"total": total})


def _count_inputs(params, ctx):
    return [ctx.path(params["file"])]


def _count_run(params, ctx):
    n = len(ctx.path(params["file"]).read_text().split())
    out = ctx.output("count.txt")
    out.write_text(f"{n}\n")
    return StageOutput(files=[out], values={"count": n})


def make_registry():
    reg: dict[str, Stage] = {}
    register(Stage("read", "sum each number file", {"inputs": Param("glob", REQUIRED, "number files")}, _read_run, inputs=_read_inputs), reg)
    register(Stage("scale", "multiply", {"factor": Param("float", 1.0, "factor [-]", min=0)}, _scale_run, needs=("read",)), reg)
    register(
        Stage(
            "total",
            "add up",
            {"offset": Param("float", 0.0, "added [-]"), "fail": Param("bool", False, "raise"), "mode": Param("str", "sum", "how", choices=("sum",))},
            _total_run,
            needs=("scale",),
        ),
        reg,
    )
    register(Stage("count", "count words", {"file": Param("path", REQUIRED, "a file")}, _count_run, inputs=_count_inputs), reg)
    return reg


PIPE = """
[pipeline]
name = "toy"
root = "."
output = "out"

[[stages]]
stage = "read"
inputs = "data/*.txt"

[[stages]]
stage = "scale"
factor = {factor}

[[stages]]
stage = "total"
offset = 0.5
fail = {fail}

[[stages]]
stage = "count"
file = "notes.txt"
"""


@pytest.fixture()
def toy(tmp_path):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "a.txt").write_text("1 2 3\n")
    (tmp_path / "data" / "b.txt").write_text("10 20\n")
    (tmp_path / "notes.txt").write_text("three little words\n")

    def write(factor="2", fail="false"):
        p = tmp_path / "toy.toml"
        p.write_text(PIPE.format(factor=factor, fail=fail))
        return p

    write()
    return tmp_path, write, make_registry()


def _statuses(res):
    return {s.id: s.status for s in res.stages}


# ----------------------------------------------------------------------------------------------
# caching
# ----------------------------------------------------------------------------------------------
def test_first_run_then_cached(toy):
    root, write, reg = toy
    r1 = run_pipeline(write(), registry=reg, executor="serial")
    assert _statuses(r1) == {"read": "ran", "scale": "ran", "total": "ran", "count": "ran"}
    # (1+2+3 + 10+20) * 2 + 0.5 = 72.5: the stages really ran and passed data along
    assert (root / "out" / "total.txt").read_text() == "72.5\n"
    assert r1.stage("total").values["total"] == 72.5
    assert (root / "out" / ".cache" / "total.json").is_file()
    r2 = run_pipeline(write(), registry=reg, executor="serial")
    assert set(_statuses(r2).values()) == {"cached"}
    assert r2.stage("total").values["total"] == 72.5  # values come back from the manifest
    assert r2.executor["started"] is False  # a cached run starts no workers


def test_changed_parameter_reruns_stage_and_downstream_only(toy):
    root, write, reg = toy
    run_pipeline(write(), registry=reg, executor="serial")
    r = run_pipeline(write(factor="3"), registry=reg, executor="serial")
    assert _statuses(r) == {"read": "cached", "scale": "ran", "total": "ran", "count": "cached"}
    assert "factor" in r.stage("scale").reason
    assert (root / "out" / "total.txt").read_text() == "108.5\n"  # 36 * 3 + 0.5


def test_changed_input_file_reruns_exactly_affected(toy):
    root, write, reg = toy
    run_pipeline(write(), registry=reg, executor="serial")
    (root / "notes.txt").write_text("now four little words\n")
    r = run_pipeline(write(), registry=reg, executor="serial")
    assert _statuses(r) == {"read": "cached", "scale": "cached", "total": "cached", "count": "ran"}
    assert r.stage("count").values["count"] == 4
    assert "notes.txt" in r.stage("count").reason
    (root / "data" / "b.txt").write_text("10 21\n")
    r = run_pipeline(write(), registry=reg, executor="serial")
    assert _statuses(r) == {"read": "ran", "scale": "ran", "total": "ran", "count": "cached"}
    assert (root / "out" / "total.txt").read_text() == "74.5\n"


def test_upstream_rerun_with_identical_output_keeps_downstream_cached(toy):
    """The key is the content of the inputs, not the fact that upstream ran."""
    root, write, reg = toy
    run_pipeline(write(), registry=reg, executor="serial")
    r = run_pipeline(write(), registry=reg, executor="serial", force=False)
    (root / "data" / "a.txt").write_text("3 2 1\n")  # new bytes, same sum
    r = run_pipeline(write(), registry=reg, executor="serial")
    assert _statuses(r) == {"read": "ran", "scale": "cached", "total": "cached", "count": "cached"}


def test_deleted_or_edited_output_reruns_its_stage(toy):
    root, write, reg = toy
    run_pipeline(write(), registry=reg, executor="serial")
    (root / "out" / "count.txt").unlink()
    (root / "out" / "total.txt").write_text("tampered\n")
    r = run_pipeline(write(), registry=reg, executor="serial")
    assert r.status("count") == "ran" and "missing" in r.stage("count").reason
    assert r.status("total") == "ran" and "changed" in r.stage("total").reason
    assert (root / "out" / "total.txt").read_text() == "72.5\n"


def test_force_reruns_everything(toy):
    _, write, reg = toy
    run_pipeline(write(), registry=reg, executor="serial")
    r = run_pipeline(write(), registry=reg, executor="serial", force=True)
    assert set(_statuses(r).values()) == {"ran"}


def test_dry_run_writes_nothing_and_reports_plan(toy):
    root, write, reg = toy
    r = run_pipeline(write(), registry=reg, dry_run=True)
    assert set(_statuses(r).values()) == {"would run"}
    assert not (root / "out").exists()
    run_pipeline(write(), registry=reg, executor="serial")
    r = run_pipeline(write(factor="5"), registry=reg, dry_run=True)
    assert _statuses(r) == {"read": "cached", "scale": "would run", "total": "would run", "count": "cached"}
    assert (root / "out" / "total.txt").read_text() == "72.5\n"  # untouched


# ----------------------------------------------------------------------------------------------
# failures
# ----------------------------------------------------------------------------------------------
def test_failed_stage_skips_dependents_not_others(toy):
    root, write, reg = toy
    run_pipeline(write(), registry=reg, executor="serial")
    r = run_pipeline(write(factor="4", fail="true"), registry=reg, executor="serial")
    assert _statuses(r) == {"read": "cached", "scale": "ran", "total": "failed", "count": "cached"}
    assert r.stage("total").reason == "total: asked to fail"
    assert not r.ok
    assert not (root / "out" / ".cache" / "total.json").exists()  # retried next time
    r = run_pipeline(write(factor="4"), registry=reg, executor="serial")
    assert r.status("total") == "ran" and r.ok


def test_bad_item_is_reported_and_batch_goes_on(toy):
    root, write, reg = toy
    (root / "data" / "c.txt").write_text("7 eight 9\n")
    r = run_pipeline(write(), registry=reg, executor="serial")
    assert r.ok and r.status("read") == "ran"
    # the reason names the file relative to the root, as the item does (copies of a project agree)
    assert r.stage("read").failures == [{"item": "data/c.txt", "reason": "data/c.txt: not a list of numbers"}]
    assert (root / "out" / "total.txt").read_text() == "72.5\n"  # the good files still count
    assert r.to_dict()["failures"][0]["stage"] == "read"


@pytest.mark.parametrize("executor", ["local", pytest.param("dask-local", marks=pytest.mark.slow)])
def test_same_outputs_whichever_executor(toy, executor):
    root, write, reg = toy
    for i in range(6):
        (root / "data" / f"x{i}.txt").write_text(" ".join(str(0.1 * k * (i + 1)) for k in range(50)) + "\n")
    ref = run_pipeline(write(), registry=reg, executor="serial")
    ref_files = {f["path"]: f["sha256"] for s in ref.stages for f in s.files}
    shutil.rmtree(root / "out")
    kwargs = {"workers": 1} if executor == "dask-local" else {"workers": 2}
    r = run_pipeline(write(), registry=reg, executor=executor, **kwargs)
    assert r.executor["spec"] == executor and r.executor["started"] is True
    assert {f["path"]: f["sha256"] for s in r.stages for f in s.files} == ref_files


# ----------------------------------------------------------------------------------------------
# validation: every problem at once, naming file, stage and key; nothing runs
# ----------------------------------------------------------------------------------------------
BAD = """
[pipeline]
root = "."
output = "out"
colour = "blue"

[[stages]]
stage = "read"
inputs = "data/*.txt"
input = "typo"

[[stages]]
stage = "scale"
factor = "two"

[[stages]]
stage = "smooth"

[[stages]]
stage = "total"
mode = "mean"
"""


def test_spec_reports_every_problem_and_nothing_runs(toy):
    root, _, reg = toy
    p = root / "bad.toml"
    p.write_text(BAD)
    with pytest.raises(SpecError) as ei:
        run_pipeline(p, registry=reg)
    err = ei.value
    msg = str(err)
    assert msg.startswith(str(p)) and "\n" not in msg
    assert len(err.problems) == 5, err.problems
    assert "[pipeline]: unknown key 'colour'" in msg
    assert "stage 1 (line 7) 'read': unknown key 'input' (allowed: stage, id, inputs)" in msg
    assert "stage 2 (line 12) 'scale': key 'factor' must be a number, got str 'two'" in msg
    assert "unknown stage 'smooth' (allowed: count, read, scale, total)" in msg
    assert "'total': key 'mode' 'mean' is not one of 'sum'" in msg
    assert not (root / "out").exists()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('[[stages]]\nstage = "scale"\n', "needs a 'read' stage earlier"),
        ('[[stages]]\nstage = "count"\n', "missing required key 'file'"),
        ('[[stages]]\nstage = "count"\nfile = 3\n', "key 'file' must be a path"),
        ('[[stages]]\nstage = "count"\nfile = "n"\n[[stages]]\nstage = "count"\nfile = "m"\n', "id 'count' is used twice"),
        ('[[stages]]\nstage = "read"\ninputs = ["a"]\n[[stages]]\nstage = "scale"\nfactor = -1\n', "below the minimum 0"),
        ('[[stages]]\nfactor = 1\n', "missing key 'stage'"),
        ('[pipeline]\nexecutor = "gpu"\n', "executor 'gpu' is not one of"),
        ('[pipeline]\nroot = "a\\u0000b"\n', "key 'root' contains a NUL character"),
        ('[[stages]]\nstage = "count"\nfile = "n\\u0000"\n', "key 'file' contains a NUL character"),
        ('[pipeline\n', "not valid TOML"),
        ("", "pipeline file is empty"),
    ],
)
def test_spec_errors(tmp_path, text, match):
    p = tmp_path / "p.toml"
    p.write_text(text)
    with pytest.raises(InputError, match=match):
        parse_pipeline(p, make_registry())


def test_missing_pipeline_and_missing_inputs_fail_before_running(tmp_path):
    with pytest.raises(InputError, match="pipeline file not found"):
        parse_pipeline(tmp_path / "nope.toml", make_registry())
    p = tmp_path / "p.toml"
    p.write_text('[pipeline]\noutput = "out"\n[[stages]]\nstage = "count"\nfile = "notes.txt"\n'
                 '[[stages]]\nstage = "read"\ninputs = "data/*.dat"\n')
    with pytest.raises(InputError) as ei:
        run_pipeline(p, registry=make_registry())
    assert "stage 'count': input file" in str(ei.value) and "not found" in str(ei.value)
    assert "no number files match 'data/*.dat'" in str(ei.value)
    assert not (tmp_path / "out").exists()


def test_known_but_unavailable_stage_says_so(tmp_path):
    """A stage name of the format that the registry does not provide is named as such."""
    p = tmp_path / "p.toml"
    p.write_text('[[stages]]\nstage = "settlement"\n')
    with pytest.raises(SpecError, match="stage 'settlement' is not available in this version of trackaccel .available: count, read"):
        parse_pipeline(p, make_registry())


# ----------------------------------------------------------------------------------------------
# the shipped pipelines and the command
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["thesis", "quick"])
def test_shipped_pipelines_validate(name, tmp_path):
    spec = parse_pipeline(REPO / "pipelines" / f"{name}.toml")
    assert spec.root == REPO and spec.stages
    assert spec.out_dir.is_relative_to(REPO / "reports")
    # and every input they name is in the repository (the pre-flight of a real run)
    r = run_pipeline(_copy_repo_pipeline(tmp_path, name), dry_run=True)
    assert [s.status for s in r.stages] == ["would run"] * len(spec.stages)
    if name == "thesis":  # the main command reproduces the whole thesis chain
        assert {s.stage for s in spec.stages} >= {"ingest", "calibrate", "process", "batch", "stats",
                                                  "damping", "fit", "settlement", "report"}


def _copy_repo_pipeline(tmp_path, name):
    """The shipped pipeline, run on the repo's raw/ but writing into tmp_path."""
    text = (REPO / "pipelines" / f"{name}.toml").read_text()
    text = text.replace('root = ".."', f'root = "{REPO.as_posix()}"').replace(
        'output = "reports', f'output = "{(tmp_path / "reports").as_posix()}'
    )
    assert str(REPO) in text and str(tmp_path) in text
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return p


def test_cli_dry_run_and_errors(tmp_path):
    p = _copy_repo_pipeline(tmp_path, "quick")
    runner = CliRunner()
    r = runner.invoke(main, ["run", str(p), "--dry-run"])
    assert r.exit_code == 0, r.output
    assert "would run" in r.stdout and "[dry run]" in r.stdout
    assert not (tmp_path / "reports").exists()
    bad = tmp_path / "bad.toml"
    bad.write_text('[[stages]]\nstage = "damping"\ncatalgo = "raw/catalog"\n')
    r = runner.invoke(main, ["run", str(bad)])
    assert r.exit_code == 2
    assert r.stderr.count("\n") == 1 and "unknown key 'catalgo'" in r.stderr and str(bad) in r.stderr
    r = runner.invoke(main, ["run", str(p), "--executor", "cloud"])
    assert r.exit_code == 2 and "unknown executor 'cloud'" in r.stderr
    r = runner.invoke(main, ["run", str(tmp_path / "missing.toml")])
    assert r.exit_code == 2 and "pipeline file not found" in r.stderr


def test_thesis_damping_reproduces_table_4_5_4_6(tmp_path):
    """The damping stage on the catalog's Tables 4.5/4.6 peaks gives the thesis's "average of
    these decrements is 24 %" (4.11.5), printed as a whole percent, so within +-0.5."""
    import polars as pl

    thesis = parse_pipeline(REPO / "pipelines" / "thesis.toml")
    (damping,) = [s for s in thesis.stages if s.stage == "damping"]  # the thesis's own settings
    p = tmp_path / "damping.toml"
    p.write_text(f'[pipeline]\nroot = "{REPO.as_posix()}"\noutput = "{(tmp_path / "reports").as_posix()}"\n'
                 f'[[stages]]\nstage = "damping"\ncatalog = "{damping.params["catalog"]}"\n')
    r = run_pipeline(p, executor="serial")
    assert r.status("damping") == "ran", r.stage("damping").reason
    df = pl.read_parquet(tmp_path / "reports" / "damping.parquet")
    assert sorted(df["run"].to_list()) == [67, 76]
    assert abs(df["thesis_decrement_percent"].mean() - 24.0) < 0.5
    # the standard damping ratio from the same peaks is far lower (natural log, zeta formula)
    assert (df["damping_percent_of_critical"] < 10).all()


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_quick_pipeline_command_numbers_and_cache(tmp_path):
    """``trackaccel run quick.toml --json``, then cached; ingest -> calibrate -> process gives
    exactly the library's numbers, and the tone factor reproduces Table 4.2 (run 85) within the
    0.2 % of issue 2; a changed process key reruns process only."""
    import polars as pl

    from trackaccel.catalog import load_table
    from trackaccel.io import read
    from trackaccel.signal.calibrate import calibrate
    from trackaccel.signal.integrate import displacement

    p = _copy_repo_pipeline(tmp_path, "quick")
    runner = CliRunner()  # the command, as a user runs it (its --json is PipelineResult.to_dict())
    r1 = runner.invoke(main, ["run", str(p), "--json", "--executor", "local", "--workers", "2"])
    assert r1.exit_code == 0, r1.output
    d1 = json.loads(r1.stdout)
    assert d1["ok"] is True and d1["name"] == "quick"
    assert {s["status"] for s in d1["stages"]} == {"ran"}
    assert d1["outputs"] and Path(d1["output_dir"]).is_relative_to(tmp_path)
    for f in d1["outputs"]:
        assert (REPO / f).is_file() or Path(f).is_file()
    assert d1["provenance"]["pipeline_file"]["sha256"]
    assert all(len(i["sha256"]) == 64 for i in d1["provenance"]["inputs"])
    r2 = runner.invoke(main, ["run", str(p), "--json"])
    assert {s["status"] for s in json.loads(r2.stdout)["stages"]} == {"cached"}
    rec = json.loads((Path(d1["output_dir"]) / "pipeline.json").read_text())
    assert rec["counts"]["cached"] == len(d1["stages"])

    r = run_pipeline(p, executor="serial")  # all cached: the API gives the stage values back
    assert r.ok and all(s.status == "cached" for s in r.stages)
    out = r.spec.out_dir
    t42 = load_table("calibration", REPO / "raw" / "catalog").filter(pl.col("run") == 85)
    factor = r.stage("calibrate").values["factor"]
    assert abs(factor / t42["calibration_factor"][0] - 1) < 2e-3
    # the same numbers as calling the library directly on the raw files
    direct = calibrate(read(REPO / "raw/records/R85_tone.txt"), gain=1000.0, accelerometer_factor=0.9987)
    assert factor == direct.calibration_factor
    res = displacement(read(REPO / "raw/records/R97Z.txt"), preset="thesis", factor=factor)
    table = pl.read_parquet(out / "results.parquet")
    assert table["record"].to_list() == ["R97Z"]
    assert table["peak_displacement_mm"][0] == res.peak_displacement_mm
    assert table["peak_down_mm"][0] == res.peak_down_mm
    assert pl.read_csv(out / "results.csv")["peak_up_mm"][0] == pytest.approx(res.peak_up_mm, rel=1e-12)
    png = out / "figures" / "R97Z_displacement.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the table carries its provenance: input hashes, parameters, the pipeline
    import pyarrow.parquet as pq

    meta = json.loads(pq.read_schema(out / "results.parquet").metadata[b"trackaccel"])
    assert meta["parameters"]["preset"] == "thesis" and meta["steps"][0]["name"] == "process"
    assert [Path(i["path"]).name for i in meta["inputs"]] == ["R97Z.parquet"]
    # a changed process parameter reruns process only; the store and calibration stay cached
    text = p.read_text().replace('stage = "process"\npreset = "thesis"\n', 'stage = "process"\npreset = "thesis"\nhighpass_hz = 5.0\n')
    assert "highpass_hz = 5.0" in text
    p.write_text(text)
    r2 = run_pipeline(p, executor="serial")
    assert {s.id: s.status for s in r2.stages} == {"ingest": "cached", "calibrate": "cached", "process": "ran", "damping": "cached"}
    low = displacement(read(REPO / "raw/records/R97Z.txt"), preset="thesis", factor=factor, highpass_hz=5.0)
    assert pl.read_parquet(out / "results.parquet")["peak_displacement_mm"][0] == low.peak_displacement_mm


def test_docs_list_every_stage_and_key():
    """docs/pipelines.md documents every registered stage and every one of its keys."""
    from trackaccel.pipeline import default_registry

    doc = (REPO / "docs" / "pipelines.md").read_text()
    for name, st in default_registry().items():
        head = f"### `{name}`"
        assert head in doc, name
        section = doc.split(head, 1)[1].split("\n### ", 1)[0]
        for key in st.params:
            assert f"| `{key}` |" in section, (name, key)


def test_batch_stage_reports_bad_recording_and_goes_on(tmp_path):
    """A corrupt recording is a per-item failure of the batch stage, not a stage failure."""
    rec = tmp_path / "recordings"
    rec.mkdir()
    shutil.copy(REPO / "raw" / "records" / "R85_tone.txt", rec / "R85_tone.txt")
    (rec / "R97.txt").write_text("0.0 0.1\n0.00003125 zero\n")
    p = tmp_path / "b.toml"
    p.write_text(f'[pipeline]\nroot = "{REPO.as_posix()}"\noutput = "{(tmp_path / "out").as_posix()}"\n'
                 f'[[stages]]\nstage = "batch"\nrecordings = "{rec.as_posix()}"\n')
    r = run_pipeline(p, executor="serial")
    assert r.status("batch") == "ran", r.stage("batch").reason
    fails = r.stage("batch").failures
    assert len(fails) == 1 and fails[0]["item"].endswith("R97.txt") and "R97.txt" in fails[0]["reason"]
    assert r.stage("batch").values["rows"] == 0
    manifest = Path(r.stage("batch").values["manifest"])  # outside the root: an absolute path
    assert manifest.is_file() and manifest.is_relative_to(tmp_path / "out" / "batch")
    assert run_pipeline(p, executor="serial").status("batch") == "cached"


def test_run_lock_blocks_a_second_writer_and_stale_lock_is_taken_over(toy):
    import os
    import subprocess
    import sys

    root, write, reg = toy
    lock = root / "out" / ".cache" / "run.lock"
    lock.parent.mkdir(parents=True)
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        lock.write_text(str(sleeper.pid))  # a live process holds the folder
        with pytest.raises(InputError, match=f"another trackaccel run .pid {sleeper.pid}."):
            run_pipeline(write(), registry=reg, executor="serial")
        assert not (root / "out" / "total.txt").exists()
    finally:
        sleeper.kill()
        sleeper.wait()
    assert sleeper.pid != os.getpid()
    r = run_pipeline(write(), registry=reg, executor="serial")  # its pid is gone now: stale, taken over
    assert r.ok and not lock.exists()


def test_cli_failed_stage_exit_status_1_and_reason(tmp_path):
    """process on records in volts with neither a calibrate stage nor 'factor' fails with its
    reason; ingest still ran; the exit status is 1."""
    p = tmp_path / "p.toml"
    p.write_text(f'[pipeline]\nroot = "{REPO.as_posix()}"\noutput = "{(tmp_path / "out").as_posix()}"\n'
                 '[[stages]]\nstage = "ingest"\ninputs = "raw/records/R97Z.txt"\n'
                 '[[stages]]\nstage = "process"\nplots = false\n')
    r = CliRunner().invoke(main, ["run", str(p), "--json", "--executor", "serial"])
    assert r.exit_code == 1
    d = json.loads(r.stdout)
    st = {s["id"]: s for s in d["stages"]}
    assert st["ingest"]["status"] == "ran" and st["process"]["status"] == "failed"
    assert "records are in volts; give 'factor'" in st["process"]["reason"]
    assert d["ok"] is False
    # with the factor given, it runs (ingest stays cached)
    p.write_text(p.read_text() + "factor = 1925.0\n")
    r = CliRunner().invoke(main, ["run", str(p), "--json"])
    assert r.exit_code == 0, r.output
    assert [s["status"] for s in json.loads(r.stdout)["stages"]] == ["cached", "ran"]


def test_two_stages_writing_the_same_file_is_an_error(toy):
    root, write, reg = toy
    p = root / "twice.toml"
    p.write_text('[pipeline]\noutput = "out"\n[[stages]]\nstage = "count"\nfile = "notes.txt"\n'
                 '[[stages]]\nstage = "count"\nid = "count-again"\nfile = "data/a.txt"\n')
    r = run_pipeline(p, registry=reg, executor="serial")
    assert r.status("count") == "ran" and r.status("count-again") == "failed"
    assert "wrote out/count.txt, which stage 'count' wrote before it" in r.stage("count-again").reason


@pytest.mark.slow  # end to end (fast set: make test under 90 s; CI runs it)
def test_fit_settlement_report_chain_matches_library(tmp_path):
    """fit -> settlement -> report for one site, kept small (one vehicle, coarse tolerance, two
    traffic cells): the stage results are the library's, the settlement uses the fitted TOML,
    and the report shows both."""
    from trackaccel.fit import fit_site
    from trackaccel.settlement import load_site_params, read_traffic, settlement_study

    traffic = tmp_path / "traffic.csv"
    traffic.write_text("direction,speed_kmh,axle_load_t,bogies\neastbound,80,21,100\nwestbound,80,21,50\n")
    p = tmp_path / "p.toml"
    p.write_text(
        f'[pipeline]\nroot = "{REPO.as_posix()}"\noutput = "{(tmp_path / "out").as_posix()}"\n'
        '[[stages]]\nstage = "fit"\nsites = [2]\nvehicles = ["aqmh4228"]\nxtol = 0.05\ngrid = 2\nkb_range = [1.0e7, 4.0e7]\n'
        f'[[stages]]\nstage = "settlement"\nsites = [2]\ntraffic = "{traffic.as_posix()}"\nfigures = false\n'
        '[[stages]]\nstage = "report"\nsites = [2]\nstats = false\n'
    )
    r = run_pipeline(p, executor="serial")  # executors agree (tested above); serial reuses compiled kernels
    assert r.ok, [(s.id, s.status, s.reason) for s in r.stages]
    kb = r.stage("fit").values["sites"]["2"]["kb_n_per_m"]
    direct = fit_site(2, ("aqmh4228",), xtol=0.05, n_grid=2, kb_range=(1.0e7, 4.0e7), executor="serial")
    assert kb == direct.kb_n_per_m  # same numbers as the library
    toml = tmp_path / "out" / "fit" / "site2.toml"
    params, _ = load_site_params(2, toml)
    assert params.track.kb == pytest.approx(kb, rel=1e-12)  # the settlement read the fitted kb
    want = settlement_study(params, read_traffic(traffic), site=2, executor="serial")
    got = json.loads((tmp_path / "out" / "settlement" / "site-2" / "site2-settlement.json").read_text())
    assert got["energy_j_per_sleeper"] == pytest.approx(list(want.energy_j_per_sleeper), rel=1e-12)
    assert got["model_runs"] == 4  # two cells, each over the dip and over perfect rail
    html = (tmp_path / "out" / "site-2" / "index.html").read_text()
    assert "fitted kb" in html and "Settlement" in html
    assert (tmp_path / "out" / "index.html").is_file()
    assert (tmp_path / "out" / "site-2" / "report.pdf").read_bytes()[:5] == b"%PDF-"


def _peek_run(params, ctx):
    read = ctx.upstream("read")
    out = ctx.output("peek.txt")
    out.write_text("sees read\n" if read is not None else "blind\n")
    return StageOutput(files=[out])


def test_conditional_upstream_read_decides_the_cache(toy):
    """A stage that does not read an optional upstream stage (reads(params) leaves it out) neither
    sees it nor reruns when its files change; with the key set, it does both."""
    root, write, reg = toy
    register(Stage("peek", "look upstream", {"look": Param("bool", False, "read the read stage")}, _peek_run,
                   uses=("read",), reads=lambda p: ("read",) if p["look"] else ()), reg)
    p = root / "peek.toml"

    def pipe(look):
        p.write_text(f'[pipeline]\noutput = "out"\n[[stages]]\nstage = "read"\ninputs = "data/*.txt"\n'
                     f'[[stages]]\nstage = "peek"\nlook = {look}\n')
        return p

    run_pipeline(pipe("false"), registry=reg, executor="serial")
    assert (root / "out" / "peek.txt").read_text() == "blind\n"
    (root / "data" / "a.txt").write_text("5 5\n")
    r = run_pipeline(pipe("false"), registry=reg, executor="serial")
    assert _statuses(r) == {"read": "ran", "peek": "cached"}
    r = run_pipeline(pipe("true"), registry=reg, executor="serial")
    assert r.status("peek") == "ran" and (root / "out" / "peek.txt").read_text() == "sees read\n"
    (root / "data" / "a.txt").write_text("6 5\n")
    r = run_pipeline(pipe("true"), registry=reg, executor="serial")
    assert _statuses(r) == {"read": "ran", "peek": "ran"}


def test_mangled_pipeline_files_give_only_project_errors(tmp_path_factory):
    """Truncated, byte-flipped and spliced versions of thesis.toml either parse or raise the
    project's own error (one line naming the file), never anything else."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as hs

    from trackaccel.errors import TrackaccelError

    original = (REPO / "pipelines" / "thesis.toml").read_bytes()
    folder = tmp_path_factory.mktemp("mangled")

    @settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(cut=hs.integers(0, len(original)), flips=hs.lists(hs.tuples(hs.integers(0, len(original) - 1),
                                                                       hs.integers(0, 255)), max_size=4),
           junk=hs.one_of(hs.binary(max_size=20), hs.sampled_from([b'"\\u0000"', b'\\u0000', b"\x00", b'= "\\u0000x"\n'])))
    def check(cut, flips, junk):
        data = bytearray(original[:cut] + junk + original[cut:][: len(original) // 3])
        for pos, byte in flips:
            if pos < len(data):
                data[pos] = byte
        p = folder / "m.toml"
        p.write_bytes(bytes(data))
        try:
            parse_pipeline(p)
        except TrackaccelError as err:
            msg = str(err)
            assert msg.startswith(str(p)) and "\n" not in msg

    check()


def test_paths_the_system_rejects_are_one_line_errors(tmp_path):
    """A path longer than the file system allows (in an input key or as the output folder) is
    the project's error with a shortened path, not an OSError traceback."""
    long = "a" * 5000
    p = tmp_path / "p.toml"
    p.write_text(f'[pipeline]\nroot = "{REPO.as_posix()}"\noutput = "{long}"\n[[stages]]\nstage = "damping"\n')
    with pytest.raises(InputError, match="cannot write the output folder: File name too long") as ei:
        run_pipeline(p)
    assert len(str(ei.value)) < 300
    p.write_text(f'[pipeline]\nroot = "{REPO.as_posix()}"\n[[stages]]\nstage = "ingest"\ninputs = "{long}/*.txt"\n')
    r = CliRunner().invoke(main, ["run", str(p), "--dry-run"])
    assert r.exit_code == 2 and "cannot use its input paths: File name too long" in r.stderr
    assert r.stderr.count("\n") == 1 and len(r.stderr) < 400


def test_code_closure_follows_imports_not_package_reexports(tmp_path):
    """The code fingerprint covers the modules a stage can reach through imports (also inside
    functions, and relative ones) and the data folders of the packages it imports from; not
    modules it never imports, nor TYPE_CHECKING-only imports, nor parent packages it does not
    import from by name."""
    from trackaccel.pipeline.code import _data_files, module_closure

    pkg = tmp_path / "pkg"
    (pkg / "templates").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from pkg import c\n")
    (pkg / "a.py").write_text("def f():\n    from pkg.b import g\n    return g()\n")
    (pkg / "b.py").write_text("from . import d\n\ndef g():\n    return d.y\n")
    (pkg / "c.py").write_text("x = 1\n")
    (pkg / "d.py").write_text("y = 2\n")
    (pkg / "t.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg import c\n")
    (pkg / "templates" / "page.j2").write_text("{{ x }}\n")
    names = lambda files: sorted(f.name for f in files)  # noqa: E731
    (pkg / "e.py").write_text("from pkg import VERSION\n")  # a name from the package: __init__ counts
    assert names(module_closure(["pkg.a"], pkg, "pkg")) == ["a.py", "b.py", "d.py"]
    assert names(module_closure(["pkg.t"], pkg, "pkg")) == ["t.py"]
    assert names(module_closure(["pkg.e"], pkg, "pkg")) == ["__init__.py", "c.py", "e.py"]
    assert names(_data_files(module_closure(["pkg.e"], pkg, "pkg"))) == ["page.j2"]
    assert names(_data_files(module_closure(["pkg.a"], pkg, "pkg"))) == []


def test_code_change_reruns_the_stage(tmp_path):
    """Editing the code a stage runs reruns it (reason names the file); other stages stay cached."""
    import importlib.util

    src = tmp_path / "mystage.py"
    src.write_text("from pathlib import Path\nfrom trackaccel.pipeline.stages import StageOutput\n\n"
                   "def run(params, ctx):\n    out = ctx.output('x.txt')\n    out.parent.mkdir(parents=True, exist_ok=True)\n"
                   "    out.write_text('one')\n    return StageOutput(files=[out])\n")
    spec = importlib.util.spec_from_file_location("mystage_mod", src)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    reg = make_registry()
    register(Stage("mine", "test stage", {}, mod.run), reg)
    (tmp_path / "notes.txt").write_text("a b\n")
    p = tmp_path / "p.toml"
    p.write_text('[pipeline]\noutput = "out"\n[[stages]]\nstage = "mine"\n[[stages]]\nstage = "count"\nfile = "notes.txt"\n')
    run_pipeline(p, registry=reg, executor="serial")
    assert set(_statuses(run_pipeline(p, registry=reg, executor="serial")).values()) == {"cached"}
    src.write_text(src.read_text() + "\n# a comment is a change of the source too\n")
    r = run_pipeline(p, registry=reg, executor="serial")
    assert _statuses(r) == {"mine": "ran", "count": "cached"}
    assert r.stage("mine").reason.startswith("code changed: ") and "mystage.py" in r.stage("mine").reason


def test_cli_list_stages_matches_the_registry():
    from trackaccel.pipeline import KNOWN_STAGES, default_registry

    r = CliRunner().invoke(main, ["run", "--list-stages", "--json"])
    assert r.exit_code == 0, r.output
    rows = json.loads(r.stdout)
    assert [row["stage"] for row in rows] == list(KNOWN_STAGES)
    reg = default_registry()
    for row in rows:
        assert row["available"] is (row["stage"] in reg)
        if row["available"]:
            assert [k["key"] for k in row["keys"]] == list(reg[row["stage"]].params)
    text = CliRunner().invoke(main, ["run", "--list-stages"]).stdout
    assert "process: Displacement" in text and "highpass_hz" in text
    r = CliRunner().invoke(main, ["run"])
    assert r.exit_code == 2 and "give a PIPELINE file" in r.stderr


def test_run_on_a_dask_scheduler_address(toy):
    """``executor="dask://HOST:PORT"`` (``--executor``) runs the stages' work on an existing scheduler and leaves
    it running; the outputs are those of the serial run."""
    from distributed import Client, LocalCluster

    root, write, reg = toy
    ref = run_pipeline(write(), registry=reg, executor="serial")
    ref_files = {f["path"]: f["sha256"] for s in ref.stages for f in s.files}
    shutil.rmtree(root / "out")
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                      dashboard_address="127.0.0.1:0") as cluster:
        spec = "dask://" + cluster.scheduler_address.split("://", 1)[1]
        r = run_pipeline(write(), registry=reg, executor=spec)
        assert r.ok and r.executor["spec"] == spec and r.executor["started"] is True
        assert {f["path"]: f["sha256"] for s in r.stages for f in s.files} == ref_files
        with Client(cluster.scheduler_address) as c:  # still serving
            assert c.submit(abs, -3).result() == 3


def test_cli_item_failures_exit_1_unless_allowed(tmp_path):
    """A stage that succeeded with some items failed: exit 1 and one line saying so (the summary
    lists the item); --allow-failures keeps exit 0."""
    (tmp_path / "records").mkdir()
    shutil.copy(REPO / "raw" / "records" / "R97Z.txt", tmp_path / "records" / "R97Z.txt")
    (tmp_path / "records" / "R98.txt").write_text("0.0 0.1\n0.00003125 zero\n")
    p = tmp_path / "p.toml"
    p.write_text('[pipeline]\noutput = "out"\n[[stages]]\nstage = "ingest"\ninputs = "records/*.txt"\n')
    runner = CliRunner()
    r = runner.invoke(main, ["run", str(p), "--executor", "serial"])
    assert r.exit_code == 1, r.output
    assert "failed item records/R98.txt" in r.stdout and "ran" in r.stdout
    assert "1 item(s) failed inside stage(s) ingest" in r.stderr and "--allow-failures" in r.stderr
    r = runner.invoke(main, ["run", str(p), "--allow-failures", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["ok"] is True and [f["item"] for f in d["failures"]] == ["records/R98.txt"]
    # the run record names no absolute path of this folder
    assert str(tmp_path) not in (tmp_path / "out" / "pipeline.json").read_text()
