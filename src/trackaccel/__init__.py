"""trackaccel: railway track accelerometer records to displacement, damping, ballast stiffness
and settlement.

The method follows the 1994 thesis *Rail Surface Geometry Defects and Track Settlement*
(chapters 3 to 6 and Appendix 1), with its known errors corrected (see ``docs/decisions.md``).
"""

import importlib

from trackaccel._version import __version__
from trackaccel.errors import InputError, ParameterError, QualityError, TrackaccelError
from trackaccel.record import ChannelMeta, Record, Step

#: The Python API that mirrors the command line: ``trackaccel.<name>`` -> the library function
#: behind ``trackaccel <command>``. Imported on first use so ``import trackaccel`` stays light.
API: dict[str, str] = {
    "read": "trackaccel.io:read",  # readers behind ingest / every command taking FILE
    "ingest": "trackaccel.cli.ingest:ingest_files",  # trackaccel ingest
    "calibrate": "trackaccel.signal.calibrate:calibrate",  # trackaccel calibrate
    "process_record": "trackaccel.estimate.process:process_record",  # trackaccel process
    "displacement": "trackaccel.estimate.methods:displacement",  # trackaccel process --method/--preset
    "user_context": "trackaccel.estimate.context:user_context",  # trackaccel process --vehicle/--speed/...
    "RecordContext": "trackaccel.estimate.context:RecordContext",  # the context process_record takes
    "analyse_damping": "trackaccel.signal.damping:analyse_record",  # trackaccel damping
    "site_statistics": "trackaccel.stats:site_statistics",  # trackaccel stats
    "load_catalog": "trackaccel.catalog:load_catalog",
    "simulate": "trackaccel.model.simulate:simulate",  # trackaccel simulate
    "modes": "trackaccel.model.modal:modes",  # trackaccel modes
    "synthesize_run": "trackaccel.synth.recording:synthesize_run",  # trackaccel synth
    "run_batch": "trackaccel.batch:run_batch",  # trackaccel batch
    "fit_site": "trackaccel.fit:fit_site",  # trackaccel fit
    "settlement_study": "trackaccel.settlement:settlement_study",  # trackaccel settlement
    "build_reports": "trackaccel.report:build_reports",  # trackaccel report
    "run_pipeline": "trackaccel.pipeline.runner:run_pipeline",  # trackaccel run
    "run_accuracy_study": "trackaccel.accuracy:run_study",  # trackaccel accuracy
    "run_accuracy_matrix": "trackaccel.accuracy:run_matrix",  # trackaccel accuracy --cases/--noise all
}


def __getattr__(name: str):
    target = API.get(name)
    if target is None:
        raise AttributeError(f"module 'trackaccel' has no attribute {name!r}")

    mod, attr = target.split(":")
    return getattr(importlib.import_module(mod), attr)


__all__ = [
    *API,
    "ChannelMeta",
    "InputError",
    "ParameterError",
    "QualityError",
    "Record",
    "Step",
    "TrackaccelError",
    "__version__",
]
