"""Moved to the rigsim core: `rigsim.extras` (no Mitsuba needed). This name stays importable for code
written against `rigsim.render.gt_io`; new code imports `rigsim.extras`."""

from ..extras import *  # noqa: F403
from ..extras import __all__  # noqa: F401
