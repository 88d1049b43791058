"""The thesis's vehicle/track model (chapter 3): parameters, assembly, contact, defects, solvers,
energy. Import submodules directly: ``from trackaccel.model.simulate import simulate`` (or use
``trackaccel.simulate``). A package-level ``simulate`` re-export is deliberately absent: the
submodule of the same name would shadow it once imported.
"""

from __future__ import annotations
