"""Built-in scene generators (importing this package registers them).

=========  ===============================================================
things     OmniThings-like random object clutter in a textured enclosure
house      OmniHouse-like furnished rooms
urban      street canyon; ``weather`` = sunny / cloudy / sunset
stress     parameterised visibility-conflict scenes
analytic   exact spheres / planes / boxes for renderer tests
=========  ===============================================================
"""

from . import analytic, house, stress, things, urban  # noqa: F401

__all__ = ["analytic", "house", "stress", "things", "urban"]
