"""Pipelines as data: ``pipelines/*.toml`` files listing named stages with their parameters.

- :mod:`~trackaccel.pipeline.spec` reads and validates a pipeline file in full;
- :mod:`~trackaccel.pipeline.stages` is the registry (name -> parameter schema and function);
- :mod:`~trackaccel.pipeline.library` defines the built-in stages as thin wrappers over the library;
- :mod:`~trackaccel.pipeline.cache` keeps a manifest per stage keyed by its inputs and parameters;
- :mod:`~trackaccel.pipeline.runner` runs a pipeline through one :mod:`trackaccel.executor`.

The format is described in ``docs/pipelines.md``.
"""

from trackaccel.pipeline.runner import PipelineResult, StageResult, run_pipeline
from trackaccel.pipeline.spec import PipelineSpec, SpecError, StageSpec, parse_pipeline
from trackaccel.pipeline.stages import (
    KNOWN_STAGES,
    Stage,
    StageContext,
    StageOutput,
    default_registry,
)

__all__ = [
    "KNOWN_STAGES",
    "PipelineResult",
    "PipelineSpec",
    "SpecError",
    "Stage",
    "StageContext",
    "StageOutput",
    "StageResult",
    "StageSpec",
    "default_registry",
    "parse_pipeline",
    "run_pipeline",
]
