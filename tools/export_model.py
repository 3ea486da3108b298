#!/usr/bin/env python
"""Export a finished run's Mask R-CNN as TorchScript or ONNX, for a robot to run.

Examples:
    python tools/export_model.py runs/<sweep>/safety_aug --format torchscript
    python tools/export_model.py runs/<sweep>/safety_aug --format onnx --out safety.onnx

Writes <RUN>/export/model.ts (or model.onnx; --out names another file) and its metadata
beside it (<file>.json: input, outputs, classes with their safety classes, thresholds).
The model takes one HxWx3 uint8 BGR image at the run's test size (INPUT.MIN_SIZE_TEST /
MAX_SIZE_TEST; the CPU preset's renders: 256x192) and returns boxes [x0, y0, x1, y1] px,
scores, class indices and HxW bool masks above --score-thresh, as the run's predictor does.
TorchScript: `import torchvision` before torch.jit.load (its roi_align and nms ops).
ONNX: onnxruntime runs it; opset 16.
"""

from __future__ import annotations

import argparse
import sys

from riskmap.utils.atomic import commit_together  # noqa: E402
from riskmap.utils.cli import check_folder, fail, run_guarded, watch_output  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.engine.export import (  # noqa: E402
    FORMATS,
    ExportError,
    check_request,
    default_output,
    export_run,
    sidecar_path,
)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__.split("\n", 2)[2])
    p.add_argument("run", metavar="RUN", help="finished run folder (config.yaml, heads/ or "
                   "all/ model_final.pth), e.g. runs/<sweep>/safety_aug")
    p.add_argument("--format", default="torchscript", metavar="FORMAT",
                   help=f"{' or '.join(FORMATS)} (default: torchscript)")
    p.add_argument("--out", default=None,
                   help="model file to write (default: <RUN>/export/model.ts or model.onnx)")
    p.add_argument("--score-thresh", type=float, default=0.5,
                   help="keep detections scoring above this (default: 0.5, as the predictor)")
    args = p.parse_args(argv)

    try:
        check_request(args.format, args.score_thresh)
        out = args.out or default_output(args.run, args.format)
        watch_output(check_folder(sidecar_path(out).parent))
        with commit_together():  # the model and its sidecar JSON renamed in together
            out = export_run(args.run, args.format, out, score_thresh=args.score_thresh)
    except ExportError as e:
        return fail(str(e))
    print(f"wrote {out} ({args.format}) and {sidecar_path(out).name}")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
