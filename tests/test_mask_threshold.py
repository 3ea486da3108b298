"""RISKMAP.MASK_THRESHOLD: the probability at which predicted masks are binarized."""

import numpy as np
import pytest
import torch

from riskmap.config import ConfigError, load_config
from riskmap.modeling import build_model


def _predict(threshold: float):
    cfg = load_config("configs/cpu/safety_plain.yaml")
    cfg.defrost()
    cfg.MODEL.WEIGHTS = ""
    cfg.RISKMAP.MASK_THRESHOLD = threshold
    cfg.freeze()
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    image = torch.as_tensor(np.random.default_rng(0).integers(0, 255, (3, 96, 128), np.uint8))
    with torch.no_grad():
        return model([{"image": image, "height": 192, "width": 256}])[0]["instances"]


def test_a_lower_threshold_keeps_the_boxes_and_grows_the_masks():
    a, b = _predict(0.5), _predict(0.3)
    assert len(a) == len(b) > 0
    assert torch.equal(a.pred_boxes.tensor, b.pred_boxes.tensor)
    assert a.pred_masks.shape[-2:] == (192, 256)  # pasted at the input's own size
    ma, mb = a.pred_masks.numpy(), b.pred_masks.numpy()
    assert (mb | ~ma).all()  # every pixel kept at 0.5 is kept at 0.3
    assert mb.sum() > ma.sum()


def test_the_threshold_is_checked():
    cfg = load_config("configs/cpu/safety_plain.yaml")
    from riskmap.config import check_config

    cfg.defrost()
    cfg.RISKMAP.MASK_THRESHOLD = 1.0
    with pytest.raises(ConfigError, match="MASK_THRESHOLD must be in"):
        check_config(cfg)
