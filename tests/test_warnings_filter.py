"""The filter hides the known third-party warnings (torch, fvcore, detectron2), not ours.

That every entry point installs it: tests/test_docs.py, test_every_cli_help_is_free_of_warnings.
"""

from __future__ import annotations

import pytest
from inprocess import run_python

THIRD_PARTY = ("`torch.jit.script` is deprecated", "torch.meshgrid: in an upcoming release",
               "No CUDA runtime is found", "is_fx_tracing will return true")

# Triggers each known warning through the real third-party code path where the machine
# allows it (the CUDA_HOME notice depends on the machine, so it is logged as torch does).
SCRIPT = """
import logging, warnings
if {install}:
    from riskmap.utils.warnings_filter import filter_third_party_warnings
    filter_third_party_warnings()
import torch
import detectron2.engine  # fvcore.nn.focal_loss scripts a function at import
from detectron2.modeling.anchor_generator import DefaultAnchorGenerator
from detectron2.utils.tracing import is_fx_tracing
gen = DefaultAnchorGenerator(sizes=[[32]], aspect_ratios=[[1.0]], strides=[8])
gen([torch.zeros(1, 1, 4, 4)])  # torch.meshgrid without indexing=
is_fx_tracing()
logging.getLogger("torch.utils.cpp_extension").warning(
    "No CUDA runtime is found, using CUDA_HOME='%s'", "/usr/local/cuda")
logging.getLogger("torch.fx._symbolic_trace").warning("another torch.fx notice")
warnings.warn("a warning of our own", UserWarning)
warnings.warn("a future warning of our own", FutureWarning)
"""


@pytest.mark.parametrize("install", [False, True])
def test_filter_hides_third_party_warnings_only(install):
    r = run_python("-c", SCRIPT.format(install=install), timeout=300)  # a fresh interpreter
    assert r.returncode == 0, r.stderr
    for msg in THIRD_PARTY:
        assert (msg in r.stderr) is not install, (msg, r.stderr)
    for msg in ("a warning of our own", "a future warning of our own",
                "another torch.fx notice"):
        assert msg in r.stderr, (msg, r.stderr)

