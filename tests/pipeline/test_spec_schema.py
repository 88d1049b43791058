"""Pipeline files through the one configuration check (trackaccel.schema, msgspec): the shipped
pipelines decode to exactly what they say, and each class of bad input is one line naming the
file, the stage and the key, before anything is written."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from trackaccel.errors import InputError
from trackaccel.pipeline import SpecError, parse_pipeline, run_pipeline
from trackaccel.pipeline.params import REQUIRED, Param, check_value
from trackaccel.pipeline.stages import Stage, StageOutput, default_registry, register

REPO = Path(__file__).resolve().parents[2]


def _expected(value, kind):
    """What the file's value means for a parameter of that kind, written out here: a number
    given as an integer is a float, a single glob is a list of one."""
    if kind == "float":
        return float(value)
    if kind == "list[float]":
        return [float(v) for v in value]
    if kind == "glob" and isinstance(value, str):
        return [value]
    return value


@pytest.mark.parametrize("name", ["thesis", "quick"])
def test_shipped_pipelines_decode_to_their_file_values(name):
    path = REPO / "pipelines" / f"{name}.toml"
    doc = tomllib.loads(path.read_text(encoding="utf-8"))
    reg = default_registry()
    spec = parse_pipeline(path)
    assert spec.name == doc["pipeline"].get("name", path.stem)
    assert spec.root == (path.parent / doc["pipeline"]["root"]).resolve()
    assert [s.stage for s in spec.stages] == [e["stage"] for e in doc["stages"]]
    for st, entry in zip(spec.stages, doc["stages"], strict=True):
        given = {k: v for k, v in entry.items() if k not in ("stage", "id")}
        assert set(st.given) == set(given)
        schema = reg[st.stage].params
        for key, p in schema.items():
            want = _expected(given[key], p.kind) if key in given else p.default
            got = st.params[key]
            assert got == want and type(got) is type(want), (st.id, key, got, want)


def _tiny_registry():
    def run(params, ctx):
        out = ctx.output("n.txt")
        out.write_text(str(params["n"]))
        return StageOutput(files=[out], values={"n": params["n"]})

    reg: dict[str, Stage] = {}
    register(Stage("make", "write n", {
        "n": Param("int", REQUIRED, "how many", min=1, max=9),
        "scale": Param("float", 1.0, "factor [-]", min=0),
        "mode": Param("str", "a", "which", choices=("a", "b")),
        "files": Param("glob", ["x/*.txt"], "inputs"),
    }, run), reg)
    return reg


@pytest.mark.parametrize(
    ("body", "key", "what"),
    [
        ('n = 2\ncolour = "red"\n', "colour", "unknown key 'colour' (allowed: stage, id, n, scale, mode, files)"),
        ('n = "two"\n', "n", "must be an integer, got str 'two'"),
        ("n = 2.0\n", "n", "must be an integer, got float 2.0"),
        ("n = true\n", "n", "must be an integer, got bool True"),
        ("n = 2\nscale = nan\n", "scale", "must be a number, got float nan"),
        ("n = 2\nscale = inf\n", "scale", "must be a number, got float inf"),
        ("n = 12\n", "n", "12 is above the maximum 9"),
        ("n = 2\nscale = -0.5\n", "scale", "-0.5 is below the minimum 0"),
        ('n = 2\nmode = "c"\n', "mode", "'c' is not one of 'a', 'b'"),
        ("n = 2\nfiles = []\n", "files", "must be a glob pattern or a list of them"),
        ('n = 2\nfiles = ["ok", "  "]\n', "files", "must be a glob pattern or a list of them"),
        ('scale = 2.0\n', "n", "missing required key 'n'"),
    ],
)
def test_each_bad_key_is_one_line_naming_file_stage_and_key(tmp_path, body, key, what):
    p = tmp_path / "bad.toml"
    p.write_text(f'[pipeline]\noutput = "out"\n\n[[stages]]\nstage = "make"\n{body}')
    with pytest.raises(SpecError) as ei:
        run_pipeline(p, registry=_tiny_registry())
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith(f"{p}: ")
    assert "stage 1 (line 4) 'make'" in msg and f"'{key}'" in msg
    assert what in msg, msg
    assert not (tmp_path / "out").exists()  # validated before anything is written (issue 11)


@pytest.mark.parametrize(
    ("text", "what"),
    [
        ('[pipeline]\noutput = 3\n', "[pipeline]: key 'output' must be a string, got int 3"),
        ('[pipeline]\nouptut = "x"\n', "[pipeline]: unknown key 'ouptut' (allowed: name, description, root, output, executor)"),
        ('pipeline = 3\n', "'pipeline' must be a table ([pipeline])"),
        ('stages = [1, 2]\n', "'stages' must be an array of tables ([[stages]] entries)"),
        ('[extra]\n', "unknown top-level key 'extra' (allowed: pipeline, stages)"),
        ('[[stages]]\nstage = "make"\nid = "2x"\nn = 1\n', "key 'id' must be a name of letters, digits, '_' or '-', got '2x'"),
    ],
)
def test_bad_tables_name_the_key(tmp_path, text, what):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(InputError) as ei:
        parse_pipeline(p, _tiny_registry())
    assert str(ei.value).startswith(f"{p}: ") and "\n" not in str(ei.value)
    assert what in str(ei.value)


def test_every_problem_is_listed_once(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[pipeline]\nroot = 1\n[[stages]]\nstage = "make"\nn = 0\nmode = "z"\nwhat = 1\n')
    with pytest.raises(SpecError) as ei:
        parse_pipeline(p, _tiny_registry())
    assert len(ei.value.problems) == 4, ei.value.problems


def test_check_value_normalises_like_the_file_means():
    assert check_value(Param("float", 1.0), 3) == (3.0, None)
    assert check_value(Param("glob", None), "a/*.txt") == (["a/*.txt"], None)
    assert check_value(Param("list[int]", None, choices=(1, 2, 3, 4)), [1, 4]) == ([1, 4], None)
    assert check_value(Param("list[int]", None, choices=(1, 2, 3, 4)), [1, 5])[1] == "5 is not one of 1, 2, 3, 4"
    assert check_value(Param("list[float]", None, min=0), [1, -2])[1] == "-2 is below the minimum 0"
    assert check_value(Param("int", 1, choices=(1, -1)), -1) == (-1, None)
    assert check_value(Param("table", {}), {"highpass_hz": 5.0}) == ({"highpass_hz": 5.0}, None)
    assert check_value(Param("path", None), "a\x00b")[1].startswith("contains a NUL character")
    assert check_value(Param("path", None), "")[1] == "must be a path string (relative to the pipeline root), got str ''"
