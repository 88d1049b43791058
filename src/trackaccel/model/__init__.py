"""The thesis's vehicle/track model (chapter 3): parameters, assembly, contact, defects, solvers,
energy. Import submodules directly; ``simulate`` is re-exported lazily.
"""

from __future__ import annotations

from typing import Any

__all__ = ["simulate"]


def __getattr__(name: str) -> Any:
    if name == "simulate":
        from trackaccel.model.simulate import simulate

        return simulate
    raise AttributeError(name)
