"""riskmap: semantic risk-aware costmaps from Mask R-CNN trained on synthetic industrial data.

Layers, each importing only those below it: ``utils`` < ``classes`` / ``data`` < ``modeling`` /
``config`` < ``engine`` < ``costmap`` < ``experiments``; ``render`` (Blender) stands apart.
Importing this package stays light (no torch, no bpy).
"""

__version__ = "0.1.0"
