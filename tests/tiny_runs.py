"""The tiny CPU trainings of the tests and what they write or score: the quick settings, a
training batch, wandb's offline run files read back, COCO ground truth of hand-placed boxes."""

from __future__ import annotations

import contextlib
import io
import json
import struct
from pathlib import Path

import numpy as np
import pycocotools.mask as mask_util
from inprocess import REPO
from pycocotools.coco import COCO

from riskmap.classes import load_class_table

CPU_CONFIG = REPO / "configs" / "cpu" / "individual_plain.yaml"
DATASET = "tinysynth"
CATEGORIES = ["human", "rack", "door"]
# Small and quick: 64 px images, batch 2, wandb offline.
FAST = ["RISKMAP.DATASET", DATASET, "INPUT.MIN_SIZE_TRAIN", "(64,)", "INPUT.MAX_SIZE_TRAIN",
        "96", "INPUT.MIN_SIZE_TEST", "64", "INPUT.MAX_SIZE_TEST", "96", "SOLVER.IMS_PER_BATCH",
        "2", "DATALOADER.NUM_WORKERS", "0", "RISKMAP.WANDB.MODE", "offline"]


def scratch_batch(h=64, w=96) -> list[dict]:
    """A training batch of one random h x w image with one 30x40-px box and its mask."""
    # Imported here: conftest imports this module, and most test runs need no detectron2.
    import torch
    from detectron2.structures import BitMasks, Boxes, Instances

    inst = Instances((h, w))
    inst.gt_boxes = Boxes(torch.tensor([[10.0, 10.0, 40.0, 50.0]]))
    inst.gt_classes = torch.tensor([1])
    m = torch.zeros(1, h, w, dtype=torch.bool)
    m[0, 10:50, 10:40] = True
    inst.gt_masks = BitMasks(m)
    g = torch.Generator().manual_seed(0)
    return [{"image": torch.randint(0, 255, (3, h, w), generator=g).float(), "instances": inst,
             "height": h, "width": w}]


# ---------------------------------------------------------------------------- wandb's files

def read_wandb_records(run_file: Path) -> list:
    """Every protobuf Record of an offline ``run-<id>.wandb`` file (wandb's log format).

    The file: a 7-byte header, then 32 KiB blocks of records, each with a 7-byte header
    (crc32, length, type: 1 full, 2 first, 3 middle, 4 last).
    """
    from wandb.proto import wandb_internal_pb2 as pb

    data = run_file.read_bytes()
    assert data[:4] == b":W&B", f"{run_file} is not a wandb log"
    block, pos, buf, records = 32768, 7, b"", []
    while pos + 7 <= len(data):
        left = block - pos % block
        if left < 7:
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
        pos += 7
        if length == 0 and kind == 0:
            pos += left - 7
            continue
        buf += data[pos:pos + length]
        pos += length
        if kind in (1, 4):
            r = pb.Record()
            r.ParseFromString(buf)
            records.append(r)
            buf = b""
    return records


def offline_run(run_file: Path) -> dict:
    """What an offline ``run-<id>.wandb`` file says: ``config`` (key -> value), ``summary``
    (the final one: every summary record replayed, removals included), ``history`` (keys
    logged), ``group`` and ``job_type``."""
    out = {"config": {}, "summary": {}, "history": set(), "group": None, "job_type": None}
    for r in read_wandb_records(run_file):
        kind = r.WhichOneof("record_type")
        if kind == "run":
            out["group"], out["job_type"] = r.run.run_group, r.run.job_type
            out["config"].update({i.key: json.loads(i.value_json) for i in r.run.config.update})
        elif kind == "config":
            out["config"].update({i.key: json.loads(i.value_json) for i in r.config.update})
        elif kind == "history":
            out["history"] |= {i.key or "/".join(i.nested_key) for i in r.history.item}
        elif kind == "summary":
            for i in r.summary.update:
                out["summary"]["/".join(i.nested_key) or i.key] = json.loads(i.value_json)
            for i in r.summary.remove:
                out["summary"].pop("/".join(i.nested_key) or i.key, None)
    return out


def offline_runs(wandb_root: Path) -> dict[str, dict]:
    """job type -> :func:`offline_run` of every offline run under ``<wandb_root>/wandb/``
    (one per job type expected), after wandb's service has closed the files."""
    import wandb

    wandb.teardown()
    runs = {}
    for f in sorted(wandb_root.glob("wandb/offline-run-*/run-*.wandb")):
        doc = offline_run(f)
        doc["file"] = f
        runs.setdefault(doc["job_type"], []).append(doc)
    return runs


# ---------------------------------------------------------------------------- COCO ground truth

def square_rle(h, w, x0, y0, x1, y1) -> dict:
    """The COCO RLE (counts as text) of the box [x0, x1) x [y0, y1) in an h x w image."""
    m = np.zeros((h, w), np.uint8, order="F")
    m[y0:y1, x0:x1] = 1
    rle = mask_util.encode(np.asfortranarray(m))
    rle["counts"] = rle["counts"].decode()
    return rle


def coco_doc(grouping, objects, h=40, w=60, n_images=2) -> dict:
    """A COCO document of ``n_images`` h x w images in ``grouping``'s classes, one annotation
    (its mask: the box) per object of ``objects``: (image_id, class name, (x0, y0, x1, y1))."""
    classes = load_class_table().grouping(grouping).classes
    images = [{"id": i + 1, "file_name": f"images/{i:06d}.png", "height": h, "width": w}
              for i in range(n_images)]
    anns = []
    for k, (img, cls, (x0, y0, x1, y1)) in enumerate(objects):
        anns.append({"id": k + 1, "image_id": img, "category_id": classes.index(cls) + 1,
                     "bbox": [x0, y0, x1 - x0, y1 - y0], "area": (x1 - x0) * (y1 - y0),
                     "iscrowd": 0, "segmentation": square_rle(h, w, x0, y0, x1, y1)})
    cats = [{"id": i + 1, "name": c} for i, c in enumerate(classes)]
    return {"images": images, "annotations": anns, "categories": cats}


def write_coco(doc: dict, tmp_path: Path, name: str):
    """``doc`` written to ``<tmp_path>/<name>.json`` and loaded (quietly): (COCO, its path)."""
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(doc))
    with contextlib.redirect_stdout(io.StringIO()):
        return COCO(str(path)), path
