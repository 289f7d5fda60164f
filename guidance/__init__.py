"""usv-intercept guidance core: pure math, no I/O, no clock (DESIGN sec. 1-3)."""

from .errors import GuidanceError
from .geometry import Boundary, Region

__all__ = ["GuidanceError", "Boundary", "Region"]
