"""The environment as a user meets it: imports and one Mask R-CNN step on the CPU."""


def test_imports():
    import bpy
    import detectron2
    import imgaug
    import OpenEXR
    import pycocotools  # noqa: F401

    assert bpy.app.version >= (5, 0, 0)
    assert detectron2.__version__
    assert imgaug.__version__
    assert OpenEXR


def test_mask_rcnn_forward_backward_cpu():
    import torch
    from detectron2 import model_zoo
    from detectron2.config import get_cfg
    from detectron2.modeling import build_model
    from detectron2.structures import BitMasks, Boxes, Instances
    from detectron2.utils.events import EventStorage

    cfg = get_cfg()
    cfg.merge_from_file(model_zoo.get_config_file(
        "COCO-InstanceSegmentation/mask_rcnn_R_50_FPN_3x.yaml"))
    cfg.MODEL.DEVICE = "cpu"
    cfg.MODEL.WEIGHTS = ""
    cfg.MODEL.RESNETS.DEPTH = 18
    cfg.MODEL.RESNETS.RES2_OUT_CHANNELS = 64
    cfg.MODEL.ROI_HEADS.NUM_CLASSES = 3
    cfg.MODEL.ROI_HEADS.BATCH_SIZE_PER_IMAGE = 32
    model = build_model(cfg)
    model.train()
    h, w = 64, 96
    inst = Instances((h, w))
    inst.gt_boxes = Boxes(torch.tensor([[10.0, 10.0, 40.0, 50.0]]))
    inst.gt_classes = torch.tensor([1])
    m = torch.zeros(1, h, w, dtype=torch.bool)
    m[0, 10:50, 10:40] = True
    inst.gt_masks = BitMasks(m)
    batch = [{"image": torch.randint(0, 255, (3, h, w), dtype=torch.uint8).float(),
              "instances": inst, "height": h, "width": w}]
    with EventStorage(0):
        losses = model(batch)
    assert {"loss_cls", "loss_box_reg", "loss_mask", "loss_rpn_cls"} <= set(losses)
    total = sum(losses.values())
    total.backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad and p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
