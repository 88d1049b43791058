"""trackaccel: railway track accelerometer records to displacement, damping, ballast stiffness
and settlement.

The method follows the 1994 thesis *Rail Surface Geometry Defects and Track Settlement*
(chapters 3 to 6 and Appendix 1), with its known errors corrected (see ``docs/decisions.md``).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("trackaccel")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+src"

from trackaccel.errors import InputError, ParameterError, QualityError, TrackaccelError
from trackaccel.record import ChannelMeta, Record, Step

__all__ = [
    "ChannelMeta",
    "InputError",
    "ParameterError",
    "QualityError",
    "Record",
    "Step",
    "TrackaccelError",
    "__version__",
]
