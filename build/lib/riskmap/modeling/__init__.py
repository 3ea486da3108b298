"""Model components registered with detectron2 (the CPU preset's ResNet-18 FPN backbone)."""
