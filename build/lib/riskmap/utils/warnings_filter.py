"""Filters for the known warnings of third-party code, installed by every entry point.

Each filter matches one message from one module, so any other warning still shows, the
project's own included. ``filter_third_party_warnings()`` must run before torch or
detectron2 is imported: fvcore warns while it is being imported. Importing this module
imports neither.
"""

from __future__ import annotations

import logging
import warnings

# (category, message regex, module regex) as in warnings.filterwarnings; the module is the
# one that issues the warning.
WARNINGS = (
    # fvcore.nn.focal_loss (imported by detectron2.engine) calls torch.jit.script at import
    # time, which torch deprecates; nothing here scripts a model.
    (FutureWarning, r"`torch\.jit\.script` is deprecated", r"torch\.jit\._script$"),
    # detectron2's anchor generator calls torch.meshgrid without indexing=; the default it
    # warns about ("ij") is the one detectron2 relies on.
    (UserWarning, r"torch\.meshgrid: in an upcoming release, it will be required to pass the "
     r"indexing argument", r"torch\.functional$"),
)

# (logger name, message start): warnings that torch writes through logging, not warnings.
LOG_RECORDS = (
    # torch.utils.cpp_extension, imported by detectron2's environment report: a CPU-only
    # machine that has a CUDA_HOME folder.
    ("torch.utils.cpp_extension", "No CUDA runtime is found"),
    # torch.fx: detectron2's ROI pooler asks is_fx_tracing() in every forward pass.
    ("torch.fx._symbolic_trace", "is_fx_tracing will return true"),
)


class _DropMessage(logging.Filter):
    def __init__(self, start: str):
        super().__init__()
        self.start = start

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith(self.start)


def filter_third_party_warnings() -> None:
    """Hide the warnings in ``WARNINGS`` and ``LOG_RECORDS``; idempotent."""
    for category, message, module in WARNINGS:
        warnings.filterwarnings("ignore", message=message, category=category, module=module)
    for name, start in LOG_RECORDS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, _DropMessage) and f.start == start for f in logger.filters):
            logger.addFilter(_DropMessage(start))
