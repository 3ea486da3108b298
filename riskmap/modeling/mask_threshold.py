"""The probability at which a predicted mask is binarized, as a config key.

detectron2 pastes each 28 x 28 mask probability map into the image and keeps the pixels at
>= 0.5 (``detector_postprocess``' fixed default). Tiny CPU models are under-confident on thin
parts (people's limbs, lattice racks): their masks come out at about half the true area.
``RISKMAP.MASK_THRESHOLD`` sets the cut; 0.5 keeps detectron2's behaviour.
"""

from __future__ import annotations

import types

from detectron2.modeling.postprocessing import detector_postprocess


def _inference(self, batched_inputs, detected_instances=None, do_postprocess=True):
    results = type(self).inference(self, batched_inputs, detected_instances,
                                   do_postprocess=False)
    if not do_postprocess:
        return results
    # As GeneralizedRCNN._postprocess, with the threshold: each input's own output size.
    return [{"instances": detector_postprocess(r, inp.get("height", r.image_size[0]),
                                               inp.get("width", r.image_size[1]),
                                               mask_threshold=self._mask_threshold)}
            for r, inp in zip(results, batched_inputs)]


def use_mask_threshold(model, threshold: float) -> None:
    """Binarize ``model``'s (a GeneralizedRCNN) pasted masks at ``threshold`` (0..1)."""
    if threshold == 0.5 or not hasattr(model, "roi_heads"):
        return
    model._mask_threshold = float(threshold)
    model.inference = types.MethodType(_inference, model)
