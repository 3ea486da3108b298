"""riskmap: semantic risk-aware costmaps from Mask R-CNN trained on synthetic industrial data.

Modules: ``classes`` (Table 1), ``exr`` (EXR I/O), ``coco_builder`` (raw renders -> COCO),
``datasets`` (detectron2 registration). Rendering, training, sweeps and the costmap have
their own modules; importing this package stays light (no torch, no bpy).
"""

__version__ = "0.1.0"
