"""ROIAlign on CPU as two sparse matrix products: the same values and gradients as
torchvision's kernel, about 3.5x faster in the backward pass.

ROIAlign is linear in the feature map: every output bin is a fixed weighted sum of at most
``4 * S * S`` feature cells (S = the sampling ratio, bilinear taps per sample). So one
ROIAlign is ``out = A @ X`` with ``X`` the features as rows of ``N * H * W`` cells by ``C``
channels and ``A`` a sparse matrix of ``R * PH * PW`` rows, and its gradient is ``A.T @ G``.
torchvision's CPU backward instead scatters one channel at a time (4 * S * S adds per bin and
channel); with the C channels contiguous, each of the matrix entries here becomes one
vectorised row update. In the CPU preset's training step the two ROI heads' ROIAlign cost
about a fifth of the step (``tools/bench_train_step.py`` compares both).

The sampling follows torchvision's CPU kernel exactly (``aligned`` half-pixel offset, samples
outside ``[-1, size]`` count zero, others clamp to the border, each bin averages its S x S
samples); only a fixed ``sampling_ratio > 0`` is supported: the adaptive one (0) and other
devices fall back to torchvision.
"""

from __future__ import annotations

import warnings

import torch
from detectron2.layers import ROIAlign
from torch import nn


def _taps(start: torch.Tensor, bin_size: torch.Tensor, pooled: int, ratio: int, size: int):
    """Bilinear taps along one axis. ``start``, ``bin_size``: (R,) in feature cells.

    Returns cell indices and weights, each (R, pooled, 2 * ratio): the low and high cell of
    every sample of every bin; a weight is 0 for a sample outside [-1, size] and includes
    the 1 / ratio of the bin's average along this axis.
    """
    dtype = start.dtype
    bins = torch.arange(pooled, dtype=dtype)[:, None]
    offsets = (torch.arange(ratio, dtype=dtype) + 0.5)[None]
    # torchvision: start + ph * bin + (iy + 0.5) * bin / ratio, in that order of operations.
    s = (start[:, None, None] + bins * bin_size[:, None, None]
         + offsets * bin_size[:, None, None] / ratio)  # (R, pooled, ratio)
    inside = (s >= -1.0) & (s <= size)
    s = s.clamp(min=0.0)
    low = s.long()  # s >= 0: truncation is the floor
    top = low >= size - 1
    low = torch.where(top, size - 1, low)
    high = torch.where(top, size - 1, low + 1)
    frac = torch.where(top, 0.0, s - low.to(dtype))
    cells = torch.stack([low, high], -1).flatten(2)
    weights = (torch.stack([1.0 - frac, frac], -1) * (inside.to(dtype) / ratio)[..., None])
    return cells, weights.flatten(2)


def _csr(crow: torch.Tensor, col: torch.Tensor, val: torch.Tensor, shape) -> torch.Tensor:
    with warnings.catch_warnings():  # torch flags its CSR layout as beta once per process
        warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
        return torch.sparse_csr_tensor(crow, col, val, shape, check_invariants=False)


class _SparseROIAlignFunction(torch.autograd.Function):
    @staticmethod
    def forward(ctx, features, col, val, bins, taps):
        n_cells = features.shape[0]
        crow = torch.arange(0, col.numel() + 1, taps, dtype=torch.int64)
        out = _csr(crow, col, val, (bins, n_cells)) @ features
        ctx.save_for_backward(col, val)
        ctx.taps, ctx.n_cells = taps, n_cells
        return out

    @staticmethod
    def backward(ctx, grad):
        col, val = ctx.saved_tensors
        # The transpose in CSR form: entries sorted by feature cell, each pointing at its bin.
        order = torch.argsort(col, stable=True)
        crow = torch.zeros(ctx.n_cells + 1, dtype=torch.int64)
        crow[1:] = torch.bincount(col, minlength=ctx.n_cells).cumsum(0)
        rows = torch.div(order, ctx.taps, rounding_mode="floor")
        # CPU backward runs on the caller's thread, inside the trainer's bf16 autocast, which
        # would cast this product to bf16: MKL's sparse kernel has no bf16 (and float32 is
        # what torchvision's autocast ROIAlign computes in).
        with torch.autocast("cpu", enabled=False):
            matrix = _csr(crow, rows, val[order], (ctx.n_cells, grad.shape[0]))
            grad_features = matrix @ grad.float()
        return grad_features, None, None, None, None


def sparse_roi_align(features: torch.Tensor, rois: torch.Tensor, output_size: int | tuple[int, int],
                     spatial_scale: float, sampling_ratio: int, aligned: bool) -> torch.Tensor:
    """torchvision's ``roi_align`` for CPU tensors and a fixed ``sampling_ratio`` >= 1.

    ``features``: (N, C, H, W); ``rois``: (R, 5) rows of (batch index, x1, y1, x2, y2) in input
    pixels, scaled to feature cells by ``spatial_scale``. Returns (R, C, PH, PW) in the
    features' dtype (computed in float32, as torchvision does under autocast).
    """
    n, c, h, w = features.shape
    ph, pw = (output_size, output_size) if isinstance(output_size, int) else output_size
    r = rois.shape[0]
    if r == 0:
        return features.new_zeros((0, c, ph, pw))
    with torch.autocast("cpu", enabled=False):
        rois = rois.detach().float()
        offset = 0.5 if aligned else 0.0
        x1 = rois[:, 1] * spatial_scale - offset
        y1 = rois[:, 2] * spatial_scale - offset
        roi_w = rois[:, 3] * spatial_scale - offset - x1
        roi_h = rois[:, 4] * spatial_scale - offset - y1
        if not aligned:
            roi_w, roi_h = roi_w.clamp(min=1.0), roi_h.clamp(min=1.0)
        ys, wy = _taps(y1, roi_h / ph, ph, sampling_ratio, h)
        xs, wx = _taps(x1, roi_w / pw, pw, sampling_ratio, w)
        image = rois[:, 0].long() * (h * w)
        # Entries of bin (roi, py, px): every y tap with every x tap, in row-major order.
        col = (image[:, None, None, None, None] + ys[:, :, None, :, None] * w
               + xs[:, None, :, None, :]).reshape(-1)
        val = (wy[:, :, None, :, None] * wx[:, None, :, None, :]).reshape(-1)
        cells = features.float().permute(0, 2, 3, 1).reshape(n * h * w, c)
        taps = (2 * sampling_ratio) ** 2
        out = _SparseROIAlignFunction.apply(cells, col, val, r * ph * pw, taps)
    return out.reshape(r, ph, pw, c).permute(0, 3, 1, 2).contiguous().to(features.dtype)


class SparseROIAlign(ROIAlign):
    """detectron2's ``ROIAlign`` computed by :func:`sparse_roi_align` on CPU."""

    def forward(self, input: torch.Tensor, rois: torch.Tensor) -> torch.Tensor:
        if input.device.type != "cpu" or self.sampling_ratio <= 0:
            return super().forward(input, rois)
        return sparse_roi_align(input, rois, self.output_size, self.spatial_scale,
                                self.sampling_ratio, self.aligned)


def use_sparse_roi_align(model: nn.Module) -> int:
    """Replaces every ``ROIAlign`` of ``model`` (its ROI poolers) by :class:`SparseROIAlign`
    in place: same parameters (none), same outputs. Returns how many were replaced."""
    replaced = 0
    for module in model.modules():
        for name, child in module.named_children():
            if type(child) is ROIAlign:
                sparse = SparseROIAlign(child.output_size, child.spatial_scale,
                                        child.sampling_ratio, child.aligned)
                setattr(module, name, sparse)
                replaced += 1
    return replaced
