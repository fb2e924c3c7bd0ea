"""Moved to the rigsim core: `rigsim.riginfo` (no Mitsuba needed). This name stays importable for code
written against `rigsim.render.riginfo`; new code imports `rigsim.riginfo`."""

from ..riginfo import *  # noqa: F403
from ..riginfo import __all__  # noqa: F401
