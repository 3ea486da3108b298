"""The imgaug mapper: masks move with the image, boxes stay tight, vanished instances go."""

from __future__ import annotations

import os
import re

import imgaug.augmenters as iaa
import numpy as np
import pycocotools.mask as mask_util
import pytest
from detectron2.structures import BoxMode
from inprocess import REPO, run_python
from PIL import Image
from scipy.ndimage import binary_erosion

from riskmap.config import load_config
from riskmap.data.coco_builder import build_coco
from riskmap.data.mapper import RiskmapDatasetMapper, build_augmenter
from riskmap.data.mask_packing import pack_masks, unpack_boxes_and_masks
from riskmap.data.synthetic import write_raw_dataset

H, W = 90, 160
COLOURS = [(230, 40, 40), (40, 230, 40), (40, 40, 230), (230, 230, 40)]


def _rle(mask):
    rle = mask_util.encode(np.asfortranarray(mask.astype(np.uint8)))
    rle["counts"] = rle["counts"].decode()
    return rle


@pytest.fixture()
def sample(tmp_path):
    """An image with four solid-colour objects (one a ring with a hole) and its dataset dict."""
    img = np.full((H, W, 3), 90, np.uint8)
    yy, xx = np.mgrid[0:H, 0:W]
    masks = [
        (yy >= 10) & (yy < 40) & (xx >= 5) & (xx < 50),
        ((yy - 64) ** 2 + (xx - 40) ** 2 <= 18**2) & ((yy - 64) ** 2 + (xx - 40) ** 2 >= 8**2),
        (yy >= 20) & (yy < 80) & (xx >= 100) & (xx < 130),
        (yy >= 5) & (yy < 15) & (xx >= 140) & (xx < 158),
    ]
    for m, c in zip(masks, COLOURS):
        img[m] = c
    path = tmp_path / "img.png"
    Image.fromarray(img).save(path)
    anns = []
    for k, m in enumerate(masks):
        ys, xs = np.nonzero(m)
        anns.append({"bbox": [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1),
                              int(ys.max() - ys.min() + 1)], "bbox_mode": BoxMode.XYWH_ABS,
                     "category_id": k, "segmentation": _rle(m), "iscrowd": 0})
    return {"file_name": str(path), "height": H, "width": W, "image_id": 1,
            "annotations": anns}


def _cfg(min_size=H, max_size=W):
    return load_config(None, ["INPUT.MIN_SIZE_TRAIN", f"({min_size},)",
                              "INPUT.MAX_SIZE_TRAIN", str(max_size), "INPUT.MIN_SIZE_TEST",
                              str(min_size), "INPUT.MAX_SIZE_TEST", str(max_size),
                              "RISKMAP.AUGMENT.ENABLED",
                              "True", "RISKMAP.GROUPING", "individual"])


def _check_tight_and_content(out, min_fraction=0.98, label=None):
    inst = out["instances"]
    image = out["image"].numpy().transpose(1, 2, 0)[..., ::-1]  # BGR -> RGB
    masks = inst.gt_masks.tensor.numpy()
    boxes = inst.gt_boxes.tensor.numpy()
    assert len(inst) > 0
    for m, box, cls in zip(masks, boxes, inst.gt_classes.tolist()):
        ys, xs = np.nonzero(m)
        assert box.tolist() == [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
        colour = np.array(COLOURS[cls])
        near = np.abs(image.astype(int) - colour).max(axis=2) < 40
        # Interpolation blurs the image's object borders (the mask's are nearest-neighbour),
        # so compare the interiors: the mask's interior shows the object's colour ...
        inner = binary_erosion(m)
        assert near[inner].mean() > min_fraction, (label, cls, out["image"].shape)
        # ... and the interior of the object's colour region lies in its mask.
        assert m[binary_erosion(near)].mean() > min_fraction, cls
    return masks


def test_flip_and_perspective_keep_masks_on_content(sample):
    cfg = _cfg()
    mapper = RiskmapDatasetMapper(cfg, is_train=True)
    full = build_augmenter(cfg.RISKMAP.AUGMENT)
    flip = full.find_augmenters_by_name("flip")[0]
    persp = full.find_augmenters_by_name("perspective")[0]
    for aug, seed in ((flip, 0), (persp, 1), (iaa.Sequential([flip, persp]), 2)):
        mapper.augmenter = aug
        mapper._seeded = True
        import imgaug

        imgaug.seed(seed)
        out = mapper(sample)
        masks = _check_tight_and_content(out, label=seed)
        if aug is flip:  # exactly mirrored
            first = np.zeros((H, W), bool)
            first[10:40, 5:50] = True
            assert (masks[0] == first[:, ::-1]).all()


def test_resize_and_every_augmenter(sample):
    cfg = _cfg(min_size=60, max_size=200)
    mapper = RiskmapDatasetMapper(cfg, is_train=True)
    names = [a.name for a in build_augmenter(cfg.RISKMAP.AUGMENT)]
    assert names == ["flip", "motion_blur", "dropout_noise", "hue_saturation", "perspective"]
    for _ in range(8):
        out = mapper(sample)
        assert min(out["image"].shape[1:]) == 60  # perspective changes the aspect a little
        inst = out["instances"]
        for m, box in zip(inst.gt_masks.tensor.numpy(), inst.gt_boxes.tensor.numpy()):
            ys, xs = np.nonzero(m)
            assert box.tolist() == [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]


def test_plain_mapper_is_exact(sample):
    cfg = _cfg()
    mapper = RiskmapDatasetMapper(cfg, is_train=True, augment=False)
    out = mapper(sample)
    inst = out["instances"]
    assert len(inst) == 4
    for a, m, box in zip(sample["annotations"], inst.gt_masks.tensor.numpy(),
                         inst.gt_boxes.tensor.numpy()):
        assert (mask_util.decode(a["segmentation"]).astype(bool) == m).all()
        x, y, w, h = a["bbox"]
        assert box.tolist() == [x, y, x + w, y + h]
    test_out = RiskmapDatasetMapper(cfg, is_train=False)(sample)
    assert "instances" not in test_out and test_out["image"].shape == (3, H, W)


def test_vanished_instance_is_dropped():
    masks = [np.zeros((10, 12), bool) for _ in range(40)]  # two packed channels
    masks[3][2:4, 5:9] = True
    masks[35][7:10, 0:2] = True
    packed = pack_masks(masks, 10, 12)
    assert packed.shape == (10, 12, 2)
    keep, boxes, out = unpack_boxes_and_masks(packed, 40)
    assert keep.tolist() == [3, 35]
    assert boxes.tolist() == [[5, 2, 9, 4], [0, 7, 2, 10]]
    assert (out[0] == masks[3]).all() and (out[1] == masks[35]).all()


def test_augmented_mapper_drops_objects_moved_out(sample):
    cfg = _cfg()
    mapper = RiskmapDatasetMapper(cfg, is_train=True)
    # A pure translation to the left that pushes the left-hand objects out of the image.
    mapper.augmenter = iaa.Affine(translate_px={"x": -(W - 60)}, order=0)
    mapper._seeded = True
    out = mapper(sample)
    assert sorted(out["instances"].gt_classes.tolist()) == [2, 3]


def test_show_augmentations_draws_the_grid(tmp_path):
    """tools/show_augmentations.py on a built dataset: a grid of 1 + draws tiles; bad index."""
    raw = write_raw_dataset(tmp_path / "raw", 3, width=W, height=H, seed=1, with_depth=False)
    build_coco(raw, tmp_path / "datasets" / "augshow", split=(3, 0, 0), seed=0, workers=1,
               progress=False)
    # A process of its own: the datasets of DETECTRON2_DATASETS are registered when it starts.
    env = dict(os.environ, DETECTRON2_DATASETS=str(tmp_path / "datasets"))
    out = tmp_path / "grid.png"
    args = ["--config-file", REPO / "configs" / "cpu" / "safety_aug.yaml", "--out", out,
            "--draws", "5", "--columns", "3", "RISKMAP.DATASET", "augshow",
            "INPUT.MIN_SIZE_TRAIN", f"({H},)", "INPUT.MAX_SIZE_TRAIN", W]
    p = run_python("tools/show_augmentations.py", *args, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    grid = np.asarray(Image.open(out).convert("RGB"))
    # 6 tiles in 3 columns: 2 rows of H x W tiles, each with a 4 px white gutter.
    assert grid.shape == (2 * (H + 4), 3 * (W + 4), 3)
    first = grid[:H, :W].astype(int)
    assert np.abs(first - grid[:H, W + 4:2 * W + 4].astype(int)).mean() > 1, \
        "an augmented tile equals the original"

    bad = run_python("tools/show_augmentations.py", "--index", "7", *args, env=env, timeout=300)
    assert bad.returncode == 2 and "--index 7 out of range" in bad.stderr, bad.stderr


def test_rle_decoded_into_the_packed_map_equals_full_masks():
    """pack_annotations (compressed RLE painted straight into bits) == decode + pack_masks."""
    from riskmap.data.mask_packing import annotation_mask, pack_annotations

    rng = np.random.default_rng(0)
    h, w = 37, 53
    masks = [rng.random((h, w)) < p for p in rng.uniform(0.0, 0.9, size=40)]  # 2 channels
    masks[3][:] = False  # an empty mask
    masks[5][:] = True  # a full one
    segs = [_rle(m) for m in masks]
    segs[7] = [[2.0, 2.0, 30.0, 3.0, 20.0, 25.0]]  # a polygon goes the slow way
    segs[8] = dict(segs[8], counts=segs[8]["counts"].encode())  # bytes counts
    full = [annotation_mask(s, h, w) for s in segs]
    assert np.array_equal(pack_annotations(segs, h, w), pack_masks(full, h, w))
    keep, _, unpacked = unpack_boxes_and_masks(pack_annotations(segs, h, w), len(segs))
    assert 3 not in keep
    assert all(np.array_equal(unpacked[j], full[i]) for j, i in enumerate(keep))


def test_dropout_and_noise_distributions():
    """DropoutAndNoise: drop fraction p, noise std as configured, the same on all channels."""
    from riskmap.data.mapper import DropoutAndNoise

    flat = np.full((400, 500, 3), 128, np.uint8)
    out = DropoutAndNoise((0.1, 0.1), (0.0, 0.0), seed=1)(image=flat).astype(int)
    assert abs((out.sum(axis=2) == 0).mean() - 0.1) < 0.005
    assert set(np.unique(out)) == {0, 128}
    out = DropoutAndNoise((0.0, 0.0), (5.0, 5.0), seed=1)(image=flat).astype(int)
    assert abs(out.mean() - 128) < 0.05 and abs(out.std() - 5.0) < 0.05
    assert (out[..., 0] == out[..., 1]).all() and (out[..., 1] == out[..., 2]).all()
    bright = np.full((100, 100, 3), 250, np.uint8)
    assert DropoutAndNoise((0.0, 0.0), (30.0, 30.0), seed=2)(image=bright).max() == 255  # clip


@pytest.mark.parametrize("fault", ["truncated", "missing", "not_an_image"])
def test_mapper_names_the_file_it_cannot_decode(sample, fault):
    path = sample["file_name"]
    data = open(path, "rb").read()
    if fault == "truncated":
        open(path, "wb").write(data[: len(data) // 2])
    elif fault == "missing":
        os.remove(path)
    else:
        open(path, "wb").write(b"no image at all")
    mapper = RiskmapDatasetMapper(_cfg(), is_train=True, augment=False)
    with pytest.raises(OSError, match=re.escape(path)) as e:
        mapper(sample)
    assert "truncated or corrupt" in str(e.value)
