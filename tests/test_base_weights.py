"""The base-weights command at tiny scale (real renders, real training) and the committed file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from inprocess import REPO, run_python

from riskmap.config import load_config
from riskmap.experiments.base_weights import BASE_SEED, DEFAULT_WEIGHTS, BaseSettings

SMALL = ["INPUT.MIN_SIZE_TRAIN", "(72,)", "INPUT.MAX_SIZE_TRAIN", "96", "INPUT.MIN_SIZE_TEST",
         "72", "INPUT.MAX_SIZE_TEST", "96", "DATALOADER.NUM_WORKERS", "0"]
GROUPINGS = ("individual", "type", "safety")


def _class_specific(key: str) -> bool:
    return key.startswith(("roi_heads.box_predictor.", "roi_heads.mask_head.predictor."))


def _loaded_model(weights: str, grouping: str):
    from detectron2.modeling import build_model

    from riskmap.engine.weights import RiskmapCheckpointer

    cfg = load_config(str(REPO / "configs" / "cpu" / f"{grouping}_plain.yaml"),
                      ["MODEL.WEIGHTS", weights])
    model = build_model(cfg)
    RiskmapCheckpointer(model).load(cfg.MODEL.WEIGHTS)
    return cfg, model


def _assert_loads(weights: Path, grouping: str) -> None:
    """Every tensor but the class-specific heads comes from ``weights`` (half -> float)."""
    saved = torch.load(weights, map_location="cpu", weights_only=False)["model"]
    _, model = _loaded_model(str(weights), grouping)
    state = model.state_dict()
    shared = [k for k in state if not _class_specific(k)]
    assert shared and set(shared) <= set(saved)
    for k in shared:
        assert torch.equal(state[k], saved[k].to(state[k].dtype)), k
    # The one-class heads do not fit the grouping's class count: left at their init.
    pred = "roi_heads.box_predictor.cls_score.weight"
    assert saved[pred].shape[0] == 2 and state[pred].shape[0] > 2


def test_settings_take_their_sources_defaults():
    d = BaseSettings(objects="distractors")
    assert d.seed == 2000 != BASE_SEED and d.out.name == "base_distractor_r18.pth"
    assert BaseSettings().out == DEFAULT_WEIGHTS and BaseSettings(seed=5).seed == 5
    with pytest.raises(ValueError, match="--objects"):
        BaseSettings(objects="cats")


@pytest.fixture(scope="module", params=["classes", "distractors"])
def tiny_base(request, tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("base")
    out = work / "weights" / "base.pth"
    # A process of its own: it renders with Blender and trains (detectron2's registries).
    p = run_python("tools/pretrain_base.py", "--work", work / "w", "--objects", request.param,
                   "--out", out, "--images", "6", "--resolution", "96x72", "--samples", "2",
                   "--images-per-layout", "3", "--test-images", "2", "--min-area", "4",
                   "--iterations", "6", "--ims-per-batch", "2", "--warmup", "2", "--threads", "1",
                   *SMALL, check=True)
    assert "held-out box AP50" in p.stdout
    return out


def test_tiny_pretraining_writes_weights_and_card(tiny_base):
    record = json.loads(tiny_base.with_suffix(".json").read_text())
    objects = record["settings"]["objects"]
    assert record["settings"]["seed"] == BaseSettings(objects=objects).seed
    assert record["settings"]["iterations"] == 6 and record["test_images"] == 2
    assert record["train_images"] >= 1
    assert set(record["metrics"]) == {"bbox_AP", "bbox_AP50", "segm_AP", "segm_AP50"}
    assert record["bytes"] == tiny_base.stat().st_size < 25e6
    card = tiny_base.with_suffix(".md").read_text()
    assert "tools/pretrain_base.py" in card and "--iterations 6" in card
    assert f"render seed {record['settings']['seed']}" in " ".join(card.split())
    raw = tiny_base.parent.parent / "w" / "raw"
    scenes = [json.loads(p.read_text()) for p in raw.glob("layout_*/scene.json")]
    categories = {i["category"] for s in scenes for i in s["instances"].values()}
    if objects == "distractors":  # none of Table 1's classes was rendered
        assert categories == {"distractor"} and "distractor hall" in card
    else:
        assert "distractor" not in categories and len(categories) > 3


@pytest.mark.parametrize("grouping", GROUPINGS)
def test_cpu_configs_load_tiny_base(tiny_base, grouping):
    _assert_loads(tiny_base, grouping)


def test_committed_base_weights(tmp_path, monkeypatch):
    """The CPU configs point at the committed file (from any folder); it fits every grouping
    and has its card."""
    weights = REPO / DEFAULT_WEIGHTS
    assert weights.is_file() and weights.stat().st_size <= 25e6
    monkeypatch.chdir(tmp_path)  # the relative path resolves against the repository
    for grouping in GROUPINGS:
        cfg = load_config(str(REPO / "configs" / "cpu" / f"{grouping}_aug.yaml"))
        assert Path(cfg.MODEL.WEIGHTS) == weights
    _assert_loads(weights, "safety")
    card = weights.with_suffix(".md").read_text()
    record = json.loads(weights.with_suffix(".json").read_text())
    assert record["settings"]["seed"] == BASE_SEED != 0
    assert f"box AP50 {record['metrics']['bbox_AP50']:.1f}" in " ".join(card.split())


def test_scratch_still_possible():
    cfg = load_config(str(REPO / "configs" / "cpu" / "safety_plain.yaml"), ["MODEL.WEIGHTS", ""])
    assert cfg.MODEL.WEIGHTS == ""


@pytest.mark.parametrize("grouping", ["individual", "safety"])
def test_agnostic_init_copies_the_one_class_heads_into_every_class(grouping):
    """RISKMAP.CLASS_HEAD_INIT agnostic: each class starts as the base weights' one class."""
    from detectron2.modeling import build_model

    from riskmap.engine.weights import RiskmapCheckpointer

    weights = REPO / DEFAULT_WEIGHTS
    saved = torch.load(weights, map_location="cpu", weights_only=False)["model"]
    cfg = load_config(str(REPO / "configs" / "cpu" / f"{grouping}_plain.yaml"),
                      ["RISKMAP.CLASS_HEAD_INIT", "agnostic"])
    model = build_model(cfg)
    RiskmapCheckpointer(model, class_head_init=cfg.RISKMAP.CLASS_HEAD_INIT).load(str(weights))
    state, k = model.state_dict(), cfg.MODEL.ROI_HEADS.NUM_CLASSES
    base = {n: t.float() for n, t in saved.items()}
    cls, box = "roi_heads.box_predictor.cls_score.", "roi_heads.box_predictor.bbox_pred."
    mask = "roi_heads.mask_head.predictor."
    assert state[cls + "weight"].shape == (k + 1, saved[cls + "weight"].shape[1])
    for c in range(k):
        assert torch.equal(state[cls + "weight"][c], base[cls + "weight"][0])
        assert state[cls + "bias"][c] == base[cls + "bias"][0]
        assert torch.equal(state[box + "weight"][4 * c:4 * c + 4], base[box + "weight"])
        assert torch.equal(state[box + "bias"][4 * c:4 * c + 4], base[box + "bias"])
        assert torch.equal(state[mask + "weight"][c], base[mask + "weight"][0])
    assert torch.equal(state[cls + "weight"][k], base[cls + "weight"][1])
    # Background keeps the one-class head's probability; "object" is shared by the K classes.
    x = torch.randn(5, state[cls + "weight"].shape[1])
    ours = torch.softmax(x @ state[cls + "weight"].T + state[cls + "bias"], 1)
    one = torch.softmax(x @ base[cls + "weight"].T + base[cls + "bias"], 1)
    assert torch.allclose(ours[:, k], one[:, 1], atol=1e-5)
    assert torch.allclose(ours[:, :k].sum(1), one[:, 0], atol=1e-5)
    # The default leaves them at detectron2's fresh initialization.
    fresh = build_model(load_config(str(REPO / "configs" / "cpu" / f"{grouping}_plain.yaml")))
    RiskmapCheckpointer(fresh).load(str(weights))
    assert not torch.equal(fresh.state_dict()[box + "weight"][:4], base[box + "weight"])
