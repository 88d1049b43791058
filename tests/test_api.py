"""The Python API mirrors the command line: every command has a library function behind it."""

import pytest

import trackaccel
from trackaccel.cli import COMMANDS

# command -> the trackaccel.<name> function it wraps
MIRROR = {
    "ingest": "ingest",
    "calibrate": "calibrate",
    "process": "displacement",
    "damping": "analyse_damping",
    "stats": "site_statistics",
    "simulate": "simulate",
    "modes": "modes",
    "synth": "synthesize_run",
    "batch": "run_batch",
    "fit": "fit_site",
    "settlement": "settlement_study",
    "report": "build_reports",
    "run": "run_pipeline",
    "accuracy": "run_accuracy_study",
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_has_a_library_function(command):
    assert command in MIRROR, f"command {command!r} has no entry in the API mirror"
    fn = getattr(trackaccel, MIRROR[command])
    assert callable(fn) and not isinstance(fn, type(trackaccel))


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError):
        trackaccel.no_such_function  # noqa: B018
