"""Property tests of the config schemas (riskmap.config_schema.ConfigKeys, RunConfigKeys): a valid
config with one key broken, generated from the schema of the RISKMAP keys (a wrong type, NaN
or inf, out of range, a list for a mapping or the reverse, an unknown key) and from a table
of the detectron2 keys the project relies on, given to ``train_net.py`` as a config file and
as KEY VALUE overrides, and as a run's ``config.yaml`` to ``tools/export_model.py``. The
contract: exit 2, one ``error:`` line naming the key, no traceback, nothing written."""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
import tempfile
from pathlib import Path

import pytest
import yaml
from annotated_types import Ge, Gt, Le, Lt, MaxLen
from detectron2.config import get_cfg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from inprocess import REPO, load_tool, run_tool
from pydantic import BaseModel

from riskmap.config import ConfigError, add_riskmap_config, load_config
from riskmap.config_schema import RiskmapKeys
from riskmap.utils.cli import run_guarded

PRESET = REPO / "configs" / "cpu" / "safety_plain.yaml"
EXPORT = "tools/export_model.py"
# Reproducible and quiet: a fixed derandomized search, no example database written.
FAST = dict(derandomize=True, database=None, deadline=None, print_blob=False,
            suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
LIBRARY_EXAMPLES = 300
CLI_EXAMPLES = 100

NONFINITE = (math.nan, math.inf, -math.inf)
EXTRA_KEYS = ("bogus", "Enabled", "SOMEOF")
# The RISKMAP keys' defaults as plain YAML values (lists for tuples, dicts for CfgNodes).
DEFAULTS = json.loads(json.dumps(add_riskmap_config(get_cfg()).RISKMAP))
# detectron2 keys the project relies on, each with values that must be refused.
DETECTRON2_CASES = [
    (("SOLVER", "BASE_LR"), [math.nan, math.inf, 0.0, -0.01, 1e6]),
    (("SOLVER", "IMS_PER_BATCH"), [0, -2, 10**6]),
    (("SOLVER", "CHECKPOINT_PERIOD"), [0, -1]),
    (("SOLVER", "WEIGHT_DECAY"), [math.nan, -1.0]),
    (("INPUT", "MIN_SIZE_TRAIN"), [[0], [10**6], [], [192.5]]),
    (("INPUT", "MAX_SIZE_TEST"), [0, 10**6]),
    (("MODEL", "ROI_HEADS", "SCORE_THRESH_TEST"), [1.5, -0.1, math.nan]),
    (("TEST", "EVAL_PERIOD"), [-1, 10**12]),
    (("TEST", "DETECTIONS_PER_IMAGE"), [0, 10**9]),
    (("DATALOADER", "NUM_WORKERS"), [-1, 10**6]),
]
# A run's keys that training derived, broken (the grouping is safety).
DERIVED_CASES = [
    (("MODEL", "ROI_HEADS", "NUM_CLASSES"), [80, 0, -3, 1.5]),
    (("DATASETS", "TEST"), [[], ["cpu_demo_type_test"], "text", [""]]),
    (("DATASETS", "TRAIN"), [["cpu_demo_individual_train"], {"a": 1}]),
]


# ---------------------------------------------------------------------------- documents

def _keys(model: type[BaseModel], at: tuple = ()):
    """(path, field) of every key of ``model``, its sections and theirs included."""
    for name, info in model.model_fields.items():
        path = (*at, name)
        yield path, info
        if isinstance(info.annotation, type) and issubclass(info.annotation, BaseModel):
            yield from _keys(info.annotation, path)


def _get(doc, path):
    for p in path:
        doc = doc[p]
    return doc


def _wrong_types(value) -> list:
    """Values of another kind: a list for a mapping and the reverse, text for a number, a
    number for a name, True for a number."""
    if isinstance(value, dict):
        return [list(value.values()), "text", 3.5]
    if isinstance(value, list):
        return [{"min": value[0], "max": value[1]}, "text", 3]
    if isinstance(value, bool):
        return [1, "yes", [value]]
    if isinstance(value, str):
        return [7, [value], {"name": value}, True]
    if isinstance(value, float):
        return ["text", True, [value], {"value": value}]
    return ["text", True, 1.5, [value]]


def _out_of_range(path: tuple, info, default) -> list:
    """Values of the right kind that the field's schema refuses: past a bound, a pair out of
    order or of one entry, a name that is no choice, too long or no folder name."""
    extra = info.json_schema_extra or {}
    if "enum" in extra:
        return ["bogus", extra["enum"][-1].upper() + "x"]
    if path[-1] == "GROUPING":
        return ["nope", "Safety"]
    if "pair" in extra:
        lo, hi = extra["pair"]
        kind = type(default[0])
        out = [[kind(hi + 1)] * 2, [kind(lo - 1), kind(lo)], default[:1], [*default, default[1]]]
        if default[0] < default[1]:
            out.append(default[::-1])
        return out
    out = []
    for m in info.metadata:
        if isinstance(m, Ge):
            out.append(type(default)(m.ge - 1))
        elif isinstance(m, Gt):
            out.append(type(default)(m.gt))
        elif isinstance(m, Le):
            out.append(type(default)(m.le * 10 + 1))
        elif isinstance(m, Lt):
            out.append(type(default)(m.lt))
        elif isinstance(m, MaxLen) and isinstance(default, str):
            out.append("x" * (m.max_length + 1))
    if path[-1] == "DATASET":
        out += ["", "../elsewhere", "a/b"]
    return out


def _nonfinite(default) -> list:
    if isinstance(default, float):
        return list(NONFINITE)
    if isinstance(default, list) and isinstance(default[0], float):
        return [[x, default[1]] for x in NONFINITE] + [[default[0], math.inf]]
    return []


RISKMAP_KEYS = [(("RISKMAP",), None), *_keys(RiskmapKeys, ("RISKMAP",))]


@st.composite
def broken_riskmap(draw):
    """``(path, value, key)``: the RISKMAP key at ``path`` set to ``value``, which the
    schema refuses, and the key the error must name."""
    path, info = draw(st.sampled_from(RISKMAP_KEYS))
    default = _get({"RISKMAP": DEFAULTS}, path)
    kinds = {"type": _wrong_types(default),
             "nonfinite": _nonfinite(default),
             "range": _out_of_range(path, info, default) if info is not None else [],
             "extra": list(EXTRA_KEYS) if isinstance(default, dict) else []}
    kind = draw(st.sampled_from(sorted(k for k, v in kinds.items() if v)))
    value = draw(st.sampled_from(kinds[kind]))
    if kind == "extra":
        path = (*path, value)
        value = draw(st.sampled_from([1, "x", [1.0], True]))
    return path, value, ".".join(path)


def _table(cases):
    return st.sampled_from([(path, value, ".".join(path)) for path, values in cases
                            for value in values])


def _nested(path: tuple, value) -> dict:
    doc = value
    for p in reversed(path):
        doc = {p: doc}
    return doc


def _opt(value) -> str:
    """``value`` as a command-line VALUE (a Python literal, as yacs reads it; inf as 1e999,
    NaN as text: no literal is NaN)."""
    text = repr(value)
    return text.replace("inf", "1e999") if "inf" in text and not isinstance(value, str) else text


# ---------------------------------------------------------------------------- command line

TRAIN_CLI = load_tool("train_net.py").cli


def _train(*args) -> tuple[int, str]:
    """``train_net.py <args>`` in this process, as its script runs it: (exit status, stderr)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = run_guarded(TRAIN_CLI, [str(a) for a in args])
    return code, err.getvalue()


def _files(folder: Path) -> list[Path]:
    return sorted(folder.rglob("*"))


def _one_error_line(code: int, stderr: str, key: str) -> str:
    assert code == 2, (code, stderr[-2000:])
    assert "Traceback" not in stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    assert key in lines[0], (key, lines[0])
    return lines[0]


@settings(max_examples=CLI_EXAMPLES, **FAST)
@given(case=st.one_of(broken_riskmap(), _table(DETECTRON2_CASES)))
def test_broken_config_file_is_one_error_line(case):
    path, value, key = case
    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "broken.yaml"
        config.write_text(yaml.safe_dump({"_BASE_": str(PRESET), **_nested(path, value)}))
        before = _files(Path(tmp))
        code, err = _train("--config-file", config, "OUTPUT_DIR", Path(tmp) / "run")
        line = _one_error_line(code, err, key)
        assert _files(Path(tmp)) == before
    assert "broken.yaml" in line, line  # the source: the file


@settings(max_examples=CLI_EXAMPLES, **FAST)
@given(case=st.one_of(broken_riskmap(), _table(DETECTRON2_CASES)))
def test_broken_override_is_one_error_line(case):
    path, value, key = case
    with tempfile.TemporaryDirectory() as tmp:
        code, err = _train("--config-file", PRESET, "OUTPUT_DIR", Path(tmp) / "run",
                           ".".join(path), _opt(value))
        line = _one_error_line(code, err, key)
        assert not _files(Path(tmp))
    assert "command-line overrides" in line, line


@settings(max_examples=LIBRARY_EXAMPLES, **FAST)
@given(case=st.one_of(broken_riskmap(), _table(DETECTRON2_CASES)))
def test_broken_key_is_a_config_error_naming_it(case):
    """The library's error, over more examples than the command lines: one line naming the
    key and what it must be."""
    path, value, key = case
    with pytest.raises(ConfigError) as e:
        load_config(str(PRESET), [".".join(path), _opt(value)])
    msg = str(e.value)
    assert key in msg and "\n" not in msg, msg
    assert "must be" in msg or "unknown" in msg or "is a mapping" in msg, msg


def test_the_unbroken_documents_load(tmp_path):
    """The generators' starting points are valid: every failure above is the broken key's.
    The defaults, written out in full as a file and as overrides, load."""
    config = tmp_path / "full.yaml"
    config.write_text(yaml.safe_dump({"_BASE_": str(PRESET), "RISKMAP": DEFAULTS}))
    assert load_config(str(config)).RISKMAP.AUGMENT.SOME_OF == (1, 3)
    opts = [v for path, _ in _keys(RiskmapKeys, ("RISKMAP",))
            if not isinstance(_get({"RISKMAP": DEFAULTS}, path), dict)
            for v in (".".join(path), _opt(_get({"RISKMAP": DEFAULTS}, path)))]
    assert load_config(str(PRESET), opts).RISKMAP.GROUPING == "safety"


def test_a_mistyped_float_in_a_file_says_how_to_write_it(tmp_path):
    config = tmp_path / "c.yaml"
    config.write_text(yaml.safe_dump({"_BASE_": str(PRESET), "RISKMAP": {"ALL_EPOCHS": 5}}))
    with pytest.raises(ConfigError, match=r"RISKMAP\.ALL_EPOCHS .*given 5 in config file "
                                          r".*c\.yaml.*write 5\.0"):
        load_config(str(config))


# ---------------------------------------------------------------------------- a run's config.yaml

@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    """A run folder as training leaves it, but for its weights: the preset's resolved
    config.yaml and a stand-in heads/model_final.pth (the config is read first)."""
    run = tmp_path_factory.mktemp("run") / "safety_plain"
    (run / "heads").mkdir(parents=True)
    (run / "config.yaml").write_text(load_config(str(PRESET), ["OUTPUT_DIR", str(run)]).dump())
    (run / "heads" / "model_final.pth").write_bytes(b"stand-in weights")
    return run


def test_the_unbroken_run_config_passes(run_folder, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(run_folder, run)
    r = run_tool(EXPORT, run)
    line = _one_error_line(r.returncode, r.stderr, "model_final.pth")
    assert "unreadable as weights" in line and "config.yaml" not in line, line


@settings(max_examples=CLI_EXAMPLES, **FAST)
@given(case=st.one_of(broken_riskmap(), _table(DETECTRON2_CASES), _table(DERIVED_CASES)))
def test_broken_run_config_is_one_error_line(run_folder, case):
    path, value, key = case
    doc = yaml.safe_load((run_folder / "config.yaml").read_text())
    _get(doc, path[:-1])[path[-1]] = value
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "safety_plain"
        shutil.copytree(run_folder, run)
        (run / "config.yaml").write_text(yaml.safe_dump(doc))
        before = _files(Path(tmp))
        r = run_tool(EXPORT, run)
        line = _one_error_line(r.returncode, r.stderr, key)
        assert _files(Path(tmp)) == before
    assert f"{run.name}/config.yaml" in line or str(run) in line, line
