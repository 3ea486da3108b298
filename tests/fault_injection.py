"""train_net.py with a fault that only the tests install: SIGKILL after an iteration of a
stage, or in the middle of writing a checkpoint.

    python tests/fault_injection.py --kill-after-iter 7 --kill-stage all -- <train_net.py args>
    python tests/fault_injection.py --kill-in-save 3 -- <train_net.py args>

The process kills itself right after iteration ``--kill-after-iter`` (1-based) of
``--kill-stage``, or half-way through the bytes of its ``--kill-in-save``-th checkpoint
(1-based), as a job killed by its scheduler would be, so ``--resume`` can be tested on the
real checkpoints. Single-process trainings only (``--num-gpus 1``).
"""

from __future__ import annotations

import argparse
import io
import logging
import os
import runpy
import signal
import sys

from detectron2.engine import HookBase
from inprocess import REPO

from riskmap.engine import training, weights

TRAIN_NET = REPO / "train_net.py"


class KillHook(HookBase):
    """SIGKILL this process after iteration ``after`` (1-based) of the trainer's stage."""

    def __init__(self, after: int):
        self.after = after

    def after_step(self):
        if self.trainer.iter + 1 == self.after:
            logging.getLogger(__name__).warning("fault injection: SIGKILL after iteration %d",
                                                self.after)
            logging.shutdown()
            os.kill(os.getpid(), signal.SIGKILL)


def install(after: int, stage: str) -> None:
    """Adds a :class:`KillHook` to every trainer of ``stage`` built from now on."""
    build_hooks = training.Trainer.build_hooks

    def with_kill(self):
        hooks = build_hooks(self)
        return [*hooks, KillHook(after)] if self.stage == stage else hooks

    training.Trainer.build_hooks = with_kill


def install_kill_in_save(n: int) -> None:
    """SIGKILL this process half-way through writing its ``n``-th checkpoint (1-based)."""
    save = weights.torch.save
    calls = [0]

    def half_then_kill(obj, f, *args, **kwargs):
        calls[0] += 1
        if calls[0] < n:
            return save(obj, f, *args, **kwargs)
        buf = io.BytesIO()
        save(obj, buf, *args, **kwargs)
        f.write(buf.getvalue()[: len(buf.getvalue()) // 2])
        f.flush()
        logging.getLogger(__name__).warning("fault injection: SIGKILL while saving checkpoint %d",
                                            n)
        logging.shutdown()
        os.kill(os.getpid(), signal.SIGKILL)

    weights.torch.save = half_then_kill


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kill-after-iter", type=int, default=None)
    p.add_argument("--kill-stage", choices=training.STAGES, default=training.STAGES[-1])
    p.add_argument("--kill-in-save", type=int, default=None)
    p.add_argument("train_net_args", nargs=argparse.REMAINDER)
    args = p.parse_args()
    if args.kill_after_iter is not None:
        install(args.kill_after_iter, args.kill_stage)
    if args.kill_in_save is not None:
        install_kill_in_save(args.kill_in_save)
    rest = args.train_net_args[1:] if args.train_net_args[:1] == ["--"] else args.train_net_args
    sys.argv = [str(TRAIN_NET), *rest]
    runpy.run_path(str(TRAIN_NET), run_name="__main__")


if __name__ == "__main__":
    main()
