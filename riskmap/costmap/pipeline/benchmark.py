"""What the costmap benchmarks (``tools/bench_costmap.py``, ``tools/bench_fusion.py``)
share: the grid options and running on one core.

BLAS and OpenMP read their thread counts when they load: the scripts set
``OMP_NUM_THREADS`` and the like to 1 before they import numpy.
"""

from __future__ import annotations

import argparse
import os

import cv2
import numba


def add_grid_options(parser: argparse.ArgumentParser) -> None:
    """``--cells`` (grid side, default 2000), ``--resolution`` (m, default 0.05), ``--cpu``."""
    parser.add_argument("--cells", type=int, default=2000,
                        help="grid side in cells (default 2000)")
    parser.add_argument("--resolution", type=float, default=0.05,
                        help="cell size m (default 0.05)")
    parser.add_argument("--cpu", type=int, default=None,
                        help="CPU to pin to (default: the first allowed one)")


def one_core(cpu: int | None = None) -> int | None:
    """Pin this process to one CPU (default: the first allowed) and run numba's and OpenCV's
    thread pools with one thread; the CPU, or None where pinning is not supported."""
    pinned = None
    if hasattr(os, "sched_setaffinity"):
        pinned = cpu if cpu is not None else min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {pinned})
    numba.set_num_threads(1)
    cv2.setNumThreads(1)
    return pinned
