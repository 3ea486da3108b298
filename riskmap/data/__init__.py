"""Data: the raw render format (EXR passes, ``scene.json``), the reader of rendered sequences
(``sequence``), the pixel-exact COCO builder, the dataset name ``<dataset>_<grouping>_<split>``
(``names``), detectron2 dataset registration, the training
mapper with its mask-packing kernels, synthetic raw datasets for tests and dataset statistics.
Imports nothing from engine or experiments."""
