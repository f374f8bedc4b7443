"""Struct2Hair: a full-head 3D strand hairstyle from one portrait.

The pipeline of W. Zhang's thesis *Hairstyle Modelling Based on A Single Image*, as a
plain library (no web, no database).  See ``docs/ARCHITECTURE.md`` for the modules.
"""

from .errors import Struct2HairError
from .strands import Strands

__all__ = ["Strands", "Struct2HairError", "__version__"]
__version__ = "0.1.0"
