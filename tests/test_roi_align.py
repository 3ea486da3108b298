"""The sparse CPU ROIAlign gives torchvision's values and gradients, and the CPU preset uses it."""

import itertools

import pytest
import torch
from detectron2.layers import ROIAlign
from detectron2.utils.events import EventStorage
from inprocess import REPO
from torchvision.ops import roi_align

from riskmap.config import ConfigError, load_config
from riskmap.modeling import build_model
from riskmap.modeling.roi_align import SparseROIAlign, sparse_roi_align


def _rois(n_images: int, img_w: float, img_h: float, count: int, seed: int) -> torch.Tensor:
    """Boxes (batch index, x1, y1, x2, y2) in input pixels: some reach past every border of
    the image, some lie wholly outside it, and a tenth are under a pixel wide."""
    g = torch.Generator().manual_seed(seed)
    size = torch.tensor([img_w, img_h])
    xy = torch.rand(count, 2, generator=g) * size * 1.6 - 0.3 * size
    wh = torch.rand(count, 2, generator=g) * size * 0.6
    wh[: count // 10] *= 0.01
    batch = torch.randint(0, n_images, (count, 1), generator=g).float()
    return torch.cat([batch, xy, xy + wh], 1)


@pytest.mark.parametrize("aligned", [True, False])
def test_values_and_gradients_equal_torchvisions(aligned):
    worst = 0.0
    for ratio, out_size, scale in itertools.product([1, 2, 3], [(7, 7), (14, 14), (5, 3)],
                                                   [1.0, 0.25, 1 / 16]):
        n, c, h, w = 3, 6, 13, 17
        x = torch.randn(n, c, h, w, generator=torch.Generator().manual_seed(ratio),
                        requires_grad=True)
        rois = _rois(n, w / scale, h / scale, 60, seed=ratio + 10 * out_size[1])
        expected = roi_align(x, rois, out_size, scale, ratio, aligned)
        grad_out = torch.randn_like(expected)
        (expected_grad,) = torch.autograd.grad(expected, x, grad_out)
        got = sparse_roi_align(x, rois, out_size, scale, ratio, aligned)
        (got_grad,) = torch.autograd.grad(got, x, grad_out)
        assert got.shape == expected.shape and got.dtype == expected.dtype
        assert expected.abs().sum() > 0 and expected_grad.abs().sum() > 0
        worst = max(worst, (got - expected).abs().max().item(),
                    (got_grad - expected_grad).abs().max().item())
    assert worst < 1e-4, worst


def test_no_rois_and_the_module_falls_back_where_it_cannot_apply():
    x = torch.randn(2, 4, 8, 8, requires_grad=True)
    empty = sparse_roi_align(x, torch.zeros(0, 5), (7, 7), 0.5, 2, True)
    assert empty.shape == (0, 4, 7, 7)
    rois = _rois(2, 16, 16, 12, seed=3)
    adaptive = SparseROIAlign((7, 7), 0.5, 0, True)  # sampling ratio 0: torchvision's own
    assert torch.equal(adaptive(x, rois), roi_align(x, rois, (7, 7), 0.5, 0, True))
    fixed = SparseROIAlign((7, 7), 0.5, 2, True)
    assert torch.allclose(fixed(x, rois), roi_align(x, rois, (7, 7), 0.5, 2, True), atol=1e-5)


def _cpu_model(kernel: str):
    cfg = load_config(str(REPO / "configs" / "cpu" / "safety_plain.yaml"),
                      ["MODEL.WEIGHTS", "", "RISKMAP.CPU_ROI_ALIGN", kernel])
    cfg.MODEL.BACKBONE.FREEZE_AT = 0
    torch.manual_seed(0)
    return build_model(cfg)


def _batch():
    from detectron2.structures import BitMasks, Boxes, Instances

    g = torch.Generator().manual_seed(1)
    data = []
    for _ in range(2):
        boxes = torch.tensor([[10.0, 12.0, 60.0, 70.0], [80.0, 20.0, 150.0, 110.0]])
        masks = torch.zeros(2, 128, 171, dtype=torch.bool)
        for i, (x0, y0, x1, y1) in enumerate(boxes.int().tolist()):
            masks[i, y0:y1, x0:x1] = True
        inst = Instances((128, 171), gt_boxes=Boxes(boxes), gt_masks=BitMasks(masks),
                         gt_classes=torch.tensor([0, 2]))
        data.append({"image": torch.randint(0, 256, (3, 128, 171), generator=g,
                                            dtype=torch.uint8), "instances": inst})
    return data


def test_cpu_model_uses_it_with_the_same_losses_and_gradients():
    sparse, plain = _cpu_model("sparse"), _cpu_model("torchvision")
    kinds = [type(m) for m in sparse.modules() if isinstance(m, ROIAlign)]
    assert kinds == [SparseROIAlign] * 6, kinds  # box and mask poolers, three levels each
    assert not any(isinstance(m, SparseROIAlign) for m in plain.modules())
    plain.load_state_dict(sparse.state_dict())
    losses = {}
    for name, model in (("sparse", sparse), ("torchvision", plain)):
        model.train()
        torch.manual_seed(5)  # the same proposal and ROI sampling in both
        with EventStorage():
            loss = model(_batch())
        sum(loss.values()).backward()
        losses[name] = (loss, {k: p.grad.clone() for k, p in model.named_parameters()
                               if p.grad is not None})
    (loss_s, grad_s), (loss_t, grad_t) = losses["sparse"], losses["torchvision"]
    for key in loss_t:
        assert torch.allclose(loss_s[key], loss_t[key], rtol=1e-4, atol=1e-5), key
    assert grad_s.keys() == grad_t.keys()
    for key, g in grad_t.items():  # the backbone's too: the poolers' gradients reach it
        assert (grad_s[key] - g).abs().max() <= 1e-3 * g.abs().max() + 1e-6, key


def test_unknown_kernel_is_a_config_error():
    with pytest.raises(ConfigError, match="RISKMAP.CPU_ROI_ALIGN"):
        load_config(str(REPO / "configs" / "cpu" / "safety_plain.yaml"),
                    ["RISKMAP.CPU_ROI_ALIGN", "fast"])


def test_bf16_autocast_forward_and_backward_match_torchvisions():
    """The CPU bf16 trainer runs forward and backward inside autocast: the sparse products
    stay in float32 there (MKL has no bf16 sparse kernel) and give torchvision's results."""
    x = torch.randn(2, 8, 12, 16, generator=torch.Generator().manual_seed(5), requires_grad=True)
    rois = _rois(2, 64, 48, 40, seed=7)
    results = []
    for fn in (roi_align, sparse_roi_align):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            features = torch.nn.functional.conv2d(x, torch.ones(8, 8, 1, 1) / 8)  # bf16 here
            out = fn(features, rois, (7, 7), 0.25, 2, True)
            loss = (out.float() * torch.arange(out[0].numel()).view(out[0].shape)).sum()
            (grad,) = torch.autograd.grad(loss, x)
        results.append((out, grad))
    (expected, expected_grad), (got, got_grad) = results
    assert features.dtype == torch.bfloat16 and got.dtype == expected.dtype
    assert torch.allclose(got.float(), expected.float(), atol=1e-2, rtol=1e-2)
    assert torch.allclose(got_grad, expected_grad, atol=1e-2, rtol=1e-2)
    assert expected_grad.abs().sum() > 0


def test_a_bf16_training_step_of_the_cpu_model_runs_with_it():
    """One step of the CPU trainer under bf16 autocast (SOLVER.AMP.ENABLED on CPU), as a sweep
    runs it where the CPU has native bf16: finite losses, and the step moves the weights."""
    from riskmap.engine.training import CPUAutocastTrainer

    model = _cpu_model("sparse")
    model.train()
    before = {k: p.detach().clone() for k, p in model.named_parameters()}
    trainer = CPUAutocastTrainer(model, [_batch()], torch.optim.SGD(model.parameters(), lr=0.01))
    with EventStorage(0) as trainer.storage:
        trainer.iter = 0
        trainer.run_step()
        losses = trainer.storage.latest()
    assert "loss_mask" in losses and all(torch.isfinite(torch.tensor(v[0]))
                                         for k, v in losses.items() if k.startswith("loss"))
    moved = [k for k, p in model.named_parameters() if not torch.equal(p, before[k])]
    assert any(k.startswith("roi_heads.mask_head") for k in moved)
    assert any(k.startswith("backbone") for k in moved)  # through the poolers' backward
