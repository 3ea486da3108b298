"""The environment as a user meets it: each library does its job on a hand-built case, and one
Mask R-CNN step on the CPU gives finite losses and gradients."""

import numpy as np
import pytest
from tiny_runs import scratch_batch


def test_bpy_builds_a_mesh():
    import bpy

    assert bpy.app.version >= (5, 0, 0)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cube_add(size=2.0, location=(1.0, 0.0, 0.0))
    cube = bpy.context.active_object
    verts = np.array([v.co[:] for v in cube.data.vertices])
    assert len(verts) == 8 and len(cube.data.polygons) == 6
    assert np.allclose(np.abs(verts), 1.0)
    assert tuple(cube.location) == (1.0, 0.0, 0.0)


def test_openexr_round_trip(tmp_path):
    import OpenEXR

    # Values a float32 holds exactly but a float16 does not (2**24 - 1, 1/3 in float32).
    data = np.array([[0.0, 1.0 / 3.0], [16777215.0, -2.5]], np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"Y": data}) as f:
        f.write(str(tmp_path / "a.exr"))
    with OpenEXR.File(str(tmp_path / "a.exr"), separate_channels=True) as f:
        back = f.channels()["Y"].pixels
    assert back.dtype == np.float32 and np.array_equal(back, data)


def test_pycocotools_rle_area_box_and_iou():
    from pycocotools import mask as mask_util

    a = np.zeros((20, 30), np.uint8, order="F")
    a[2:12, 5:15] = 1  # 10 x 10 at x 5, y 2
    b = np.zeros_like(a)
    b[7:17, 10:20] = 1  # shifted by 5 in x and y: overlap 5 x 5
    rles = mask_util.encode(np.asfortranarray(np.stack([a, b], axis=2)))
    assert mask_util.area(rles).tolist() == [100, 100]
    assert mask_util.toBbox(rles).tolist() == [[5, 2, 10, 10], [10, 7, 10, 10]]
    assert np.array_equal(mask_util.decode(rles)[:, :, 0], a)
    iou = mask_util.iou([rles[0]], [rles[1]], [0])
    assert iou[0, 0] == pytest.approx(25 / 175)


def test_imgaug_flip_and_blur_on_known_arrays():
    import imgaug.augmenters as iaa

    img = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    assert np.array_equal(iaa.Fliplr(1.0)(image=img), img[:, ::-1])
    flat = np.full((9, 9, 3), 77, np.uint8)
    assert np.array_equal(iaa.MotionBlur(k=5)(image=flat), flat)  # blur keeps a flat image


def test_torchvision_roi_align_and_nms_known_values():
    import torch
    from detectron2.layers import ROIAlign, batched_nms
    from torchvision.ops import nms, roi_align

    # A linear ramp f(y, x) = 10 y + x: bilinear sampling is exact, so each bin is the value at
    # its centre. Box x 2..6, y 3..7, 2 x 2 bins of 2 px; aligned=True shifts by half a pixel.
    ys, xs = torch.meshgrid(torch.arange(10.0), torch.arange(10.0), indexing="ij")
    feat = (10 * ys + xs)[None, None]
    box = torch.tensor([[0.0, 2.0, 3.0, 6.0, 7.0]])
    want = torch.tensor([[37.5, 39.5], [57.5, 59.5]])
    got = roi_align(feat, box, output_size=(2, 2), spatial_scale=1.0, sampling_ratio=2,
                    aligned=True)
    assert torch.allclose(got[0, 0], want)
    got = ROIAlign((2, 2), spatial_scale=1.0, sampling_ratio=2, aligned=False)(feat, box)
    assert torch.allclose(got[0, 0], want + 10 * 0.5 + 0.5)

    boxes = torch.tensor([[0.0, 0, 10, 10], [1, 1, 11, 11], [20, 20, 30, 30], [0, 0, 10, 10]])
    scores = torch.tensor([0.9, 0.8, 0.7, 0.95])
    # Boxes 0 and 1 overlap with IoU 81 / 119 = 0.68; box 3 equals box 0.
    assert nms(boxes[:3], scores[:3], 0.5).tolist() == [0, 2]
    assert nms(boxes[:3], scores[:3], 0.7).tolist() == [0, 1, 2]
    assert nms(boxes, scores, 0.5).tolist() == [3, 2]
    # Per class (box 3 in class 1): equal boxes of different classes both stay.
    assert batched_nms(boxes, scores, torch.tensor([0, 0, 0, 1]), 0.5).tolist() == [3, 0, 2]


def test_mask_rcnn_forward_backward_cpu():
    import torch
    from detectron2 import model_zoo
    from detectron2.config import get_cfg
    from detectron2.modeling import build_model
    from detectron2.utils.events import EventStorage

    cfg = get_cfg()
    cfg.merge_from_file(model_zoo.get_config_file(
        "COCO-InstanceSegmentation/mask_rcnn_R_50_FPN_3x.yaml"))
    cfg.MODEL.DEVICE = "cpu"
    cfg.MODEL.WEIGHTS = ""
    cfg.MODEL.RESNETS.DEPTH = 18
    cfg.MODEL.RESNETS.RES2_OUT_CHANNELS = 64
    cfg.MODEL.RESNETS.NORM = "GN"
    cfg.MODEL.ROI_HEADS.NUM_CLASSES = 3
    cfg.MODEL.ROI_HEADS.BATCH_SIZE_PER_IMAGE = 32
    torch.manual_seed(0)
    model = build_model(cfg)
    model.train()
    batch = scratch_batch(64, 96)  # one 30x40-px box and its mask
    with EventStorage(0):
        losses = model(batch)
    assert set(losses) == {"loss_cls", "loss_box_reg", "loss_mask", "loss_rpn_cls",
                           "loss_rpn_loc"}
    assert all(torch.isfinite(v) and v >= 0 for v in losses.values()), losses
    # Fresh 4-way classifier (3 classes + background): cross-entropy near ln 4.
    assert losses["loss_cls"].item() == pytest.approx(np.log(4), abs=0.3)
    sum(losses.values()).backward()
    named = dict(model.named_parameters())
    # FREEZE_AT 2: the stem and res2 are frozen, every other parameter gets a finite gradient.
    frozen = {n for n, p in named.items() if not p.requires_grad}
    assert frozen and all(n.startswith(("backbone.bottom_up.stem.", "backbone.bottom_up.res2."))
                          for n in frozen)
    for n, p in named.items():
        if p.requires_grad:
            assert p.grad is not None and torch.isfinite(p.grad).all(), n
    for part in ("backbone.bottom_up.res5.", "backbone.fpn_", "proposal_generator.",
                 "roi_heads.box_predictor.", "roi_heads.mask_head."):
        assert any(p.grad.abs().sum() > 0 for n, p in named.items()
                   if n.startswith(part) and p.requires_grad), part
