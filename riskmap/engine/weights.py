"""Initial weights: model-zoo URLs that fail fast offline, and class heads of another class count.

detectron2 downloads ``MODEL.WEIGHTS`` URLs into the iopath cache (``$FVCORE_CACHE`` or
``~/.torch/iopath_cache``) and, without network, can hang for minutes. ``check_weights``
returns at once when the file is local or cached and otherwise probes the host with a
short timeout, failing with a message that names the file to fetch and the override.
"""

from __future__ import annotations

import logging
import math
import os
import socket
from pathlib import Path
from urllib.parse import urlparse

import torch
from detectron2.checkpoint import DetectionCheckpointer
from iopath.common.file_io import get_cache_dir

from riskmap.engine.run_files import FINAL_MODEL, LAST_CHECKPOINT
from riskmap.utils.atomic import atomic_path, write_text

logger = logging.getLogger(__name__)

# detectron2's own prefix for files of its model zoo.
_D2_PREFIX = "detectron2://"
_D2_BASE = "https://dl.fbaipublicfiles.com/detectron2/"
PROBE_TIMEOUT_S = 3.0
# What training from scratch does to a frozen-BatchNorm config (riskmap.config.scratch_norms).
SCRATCH_HINT = (
    'MODEL.WEIGHTS "" to train from scratch (a config with frozen BatchNorm then trains with '
    'GroupNorm: MODEL.RESNETS.NORM and MODEL.FPN.NORM become "GN")'
)


class WeightsUnavailableError(RuntimeError):
    """MODEL.WEIGHTS names a file that is neither local, cached nor downloadable now."""


def is_url(weights: str) -> bool:
    return weights.startswith((_D2_PREFIX, "http://", "https://"))


def _as_http(url: str) -> str:
    return _D2_BASE + url[len(_D2_PREFIX):] if url.startswith(_D2_PREFIX) else url


def cached_path(url: str) -> Path:
    """Where iopath's HTTP handler keeps (or would keep) the download of ``url``."""
    url = _as_http(url)
    parsed = urlparse(url)
    return Path(get_cache_dir()) / os.path.dirname(parsed.path.lstrip("/")) / url.split("/")[-1]


def _reachable(url: str, timeout: float) -> bool:
    parsed = urlparse(_as_http(url))
    port = parsed.port or (443 if parsed.scheme == "https" else 80)
    try:
        with socket.create_connection((parsed.hostname, port), timeout=timeout):
            return True
    except OSError:
        return False


def check_weights(weights: str, timeout: float = PROBE_TIMEOUT_S) -> None:
    """Raise a clear error now if ``weights`` (MODEL.WEIGHTS) cannot be loaded.

    "" (train from scratch) always passes; a local path must exist; a URL must be cached
    or its host must answer within ``timeout`` seconds.
    """
    if not weights:
        return
    if not is_url(weights):
        if not Path(weights).is_file():
            raise WeightsUnavailableError(
                f"MODEL.WEIGHTS file {weights} does not exist; pass MODEL.WEIGHTS /path/to/file "
                f"or {SCRATCH_HINT}"
            )
        return
    cached = cached_path(weights)
    if cached.is_file():
        return
    if not _reachable(weights, timeout):
        name = _as_http(weights).split("/")[-1]
        raise WeightsUnavailableError(
            f"cannot download MODEL.WEIGHTS {weights} (host unreachable within {timeout:g} s) "
            f"and it is not cached at {cached}. Fetch {_as_http(weights)} ({name}) on a "
            f"machine with network, then either put it at {cached} or pass "
            f"MODEL.WEIGHTS /path/to/{name} on the command line, or {SCRATCH_HINT}"
        )


# The class-specific tensors of detectron2's standard ROI heads, and the size of their first
# dimension per class: (K + 1) classifier rows (the last is background), 4 K box deltas (class
# after class), K mask channels.
_CLS_SCORE = "roi_heads.box_predictor.cls_score."
_CLASS_HEADS = {_CLS_SCORE: 1, "roi_heads.box_predictor.bbox_pred.": 4,
                "roi_heads.mask_head.predictor.": 1}


def tile_agnostic_heads(state: dict, model_state: dict) -> list[str]:
    """Expand one-class heads of ``state`` to the model's class count, in place; their keys.

    A one-class head (the class-agnostic base weights: classifier "object" + background,
    one box regressor, one mask channel) is copied into every class, so each class starts as
    the trained object detector instead of at random. The background logit gains log K, so
    the initial background probability is the one-class head's and each class gets 1/K of
    its object probability. Heads of more than one class (COCO's 80) are left alone.
    """
    tiled = []
    for key in list(state):
        head = next((h for h in _CLASS_HEADS if key.startswith(h)), None)
        if head is None or key not in model_state or not isinstance(state[key], torch.Tensor):
            continue
        # In the model's dtype: the committed weights are stored in half precision.
        src, per_class = state[key].to(model_state[key].dtype), _CLASS_HEADS[head]
        rows = model_state[key].shape[0]
        one_class = src.shape[0] == per_class + (head == _CLS_SCORE)
        if not one_class or src.shape[1:] != model_state[key].shape[1:] or rows == src.shape[0]:
            continue
        if head == _CLS_SCORE:
            k = rows - 1
            # torch.cat and repeat return new tensors: the loaded state stays untouched.
            out = torch.cat([src[:1].expand(k, *src.shape[1:]), src[1:]])
            if key.endswith("bias"):
                out[-1] += math.log(k)
        else:
            out = src.repeat(rows // per_class, *([1] * (src.dim() - 1)))
        state[key] = out
        tiled.append(f"{key} {tuple(src.shape)} -> {tuple(out.shape)}")
    return tiled


class RiskmapCheckpointer(DetectionCheckpointer):
    """DetectionCheckpointer that fits initial class heads to the model's class count.

    COCO weights have 80-class heads (``cls_score``, ``bbox_pred``, ``mask_predictor``);
    ours have the grouping's class count, so those tensors are left at their fresh
    initialization. This is logged by name instead of relying on a generic warning.
    ``class_head_init="agnostic"`` (RISKMAP.CLASS_HEAD_INIT) copies one-class heads into
    every class instead (``tile_agnostic_heads``); other mismatching heads are still dropped.

    Checkpoints and the ``last_checkpoint`` tag are written atomically (temp file, then
    rename): a job killed while saving resumes from the previous complete checkpoint, and
    ``resume_or_load`` skips a checkpoint that does not load for the next older one.
    """

    def __init__(self, model, save_dir: str = "", *, class_head_init: str = "random",
                 **checkpointables):
        super().__init__(model, save_dir, **checkpointables)
        self.class_head_init = class_head_init
        self.resumed_from: Path | None = None

    def save(self, name: str, **kwargs) -> None:
        if not self.save_dir or not self.save_to_disk:
            return
        data = {"model": self.model.state_dict()}
        data.update({key: obj.state_dict() for key, obj in self.checkpointables.items()})
        data.update(kwargs)
        basename = f"{name}.pth"
        save_file = Path(self.save_dir) / basename
        self.logger.info("Saving checkpoint to %s", save_file)
        # Through a Python file: torch.save to a path turns a full disk into a RuntimeError
        # without errno; a file object's write raises the OSError (ENOSPC) itself.
        with atomic_path(save_file) as tmp, open(tmp, "wb") as f:
            torch.save(data, f)
        self.tag_last_checkpoint(basename)

    def get_checkpoint_file(self) -> str:
        """detectron2's, with a ``last_checkpoint`` that does not read as text (damaged,
        written by other means) taken as none: the newest checkpoint that loads is used."""
        try:
            return super().get_checkpoint_file()
        except ValueError as e:  # UnicodeDecodeError
            self.logger.warning("Ignored %s: it does not read as a file name (%s)",
                                Path(self.save_dir) / LAST_CHECKPOINT, e)
            return ""

    def resume_candidates(self) -> list[Path]:
        """The checkpoints to resume from, newest first: the one ``last_checkpoint`` names,
        then ``model_final.pth`` and every ``model_<iteration>.pth`` by iteration."""
        tagged = self.get_checkpoint_file()
        files = sorted(Path(self.save_dir).glob("model_*.pth"),
                       key=lambda f: (f.name == FINAL_MODEL, f.name), reverse=True)
        out = [Path(tagged)] if tagged and Path(tagged).is_file() else []
        return out + [f for f in files if f not in out]

    def resume_or_load(self, path: str, *, resume: bool = True) -> dict:
        """detectron2's resume, falling back to the newest checkpoint that loads.

        A checkpoint that does not load (truncated or corrupt) is skipped with a warning
        naming it and the reason; when none loads, the stage starts from ``path`` (its
        initial weights) at iteration 0. ``self.resumed_from``: the checkpoint loaded, or None.
        """
        self.resumed_from = None
        if not (resume and self.has_checkpoint()):
            return self.load(path, checkpointables=[])
        for stale in Path(self.save_dir).glob(".model_*.pth.tmp*"):
            # Left by a job killed while it saved (the run lock rules out a live writer).
            self.logger.info("Removing the partial checkpoint %s of an interrupted save", stale)
            stale.unlink(missing_ok=True)
        for ckpt in self.resume_candidates():
            try:
                loaded = self.load(str(ckpt))
            except Exception as e:  # torch and pickle raise many types for a damaged file
                self._parsed_url_during_load = None  # DetectionCheckpointer.load's, left set
                self.logger.warning("Skipped checkpoint %s: it does not load (%s: %s); trying "
                                    "the next older one", ckpt, type(e).__name__,
                                    " ".join(str(e).split())[:200])
                continue
            self.resumed_from = ckpt
            return loaded
        self.logger.warning("No checkpoint in %s loads: the stage starts again from its "
                            "initial weights %s", self.save_dir, path or "(random)")
        return self.load(path, checkpointables=[])

    def tag_last_checkpoint(self, last_filename_basename: str) -> None:
        write_text(Path(self.save_dir) / LAST_CHECKPOINT, last_filename_basename)

    def _load_model(self, checkpoint):
        model_state = self.model.state_dict()
        state = checkpoint["model"]
        if not checkpoint.get("matching_heuristics", False):
            # Convert Caffe2/model-zoo names first so shapes can be compared by our names.
            self._convert_ndarray_to_tensor(state)
        if self.class_head_init == "agnostic":
            tiled = tile_agnostic_heads(state, model_state)
            if tiled:
                logger.info("Copied the one-class heads of the initial weights into every "
                            "class:\n  %s", "\n  ".join(tiled))
        dropped = []
        for key in list(state):
            if key in model_state:
                value = state[key]
                shape = tuple(value.shape) if isinstance(value, torch.Tensor) else None
                if shape is not None and shape != tuple(model_state[key].shape):
                    dropped.append(f"{key} {shape} -> {tuple(model_state[key].shape)}")
                    del state[key]
        if dropped:
            logger.info(
                "Re-initialized %d class-specific tensors for this class count "
                "(shape differs from the initial weights):\n  %s", len(dropped),
                "\n  ".join(dropped),
            )
        return super()._load_model(checkpoint)
