"""The built-in stages: thin wrappers over the trackaccel library, registered in STAGES.

Each stage reads what earlier stages wrote (``ctx.need(name).values``), calls library functions,
writes its files under the output folder with atomic writes, and returns a StageOutput. A stage is
added here only once the library functions it wraps exist (never a placeholder).

Result tables are written twice, as Parquet (with the stage's provenance as JSON in the schema
metadata under the key ``trackaccel``) and as CSV, both atomically.
"""

# importing the modules registers their stages
from trackaccel.pipeline.library import (  # noqa: F401
    batch,  # batch
    damping,  # damping
    model,  # fit, settlement
    report,  # report
    signal_chain,  # ingest, calibrate, process
    stats,  # stats
)
from trackaccel.pipeline.library._common import write_table

__all__ = ["write_table"]
