"""The one base of every error the costmap raises on bad input (a parameter, a frame's files, a
grid, a bag, a video option, a map file): a CLI catches :class:`CostmapError` alone and prints
its message; each module subclasses it for its own kind."""


class CostmapError(ValueError):
    """Bad input to the costmap; the message names the file or key and the fix."""
