"""torch.distributed for `train`: the rendezvous (bounded, interruptible), the process's device,
the barrier, and the module DistributedDataParallel wraps.

Under torchrun every process runs `train`; WORLD_SIZE > 1 makes `setup` join the process group.
A process started alone waits at most ADAPGRASP_DIST_TIMEOUT_S (default 60 s) for the others, and
SIGTERM / SIGINT end that wait at once (issue 27: a rank alone waited 765 s, deaf to SIGTERM).
"""
from __future__ import annotations

import time

import torch

from adapgrasp_lite.util import errors


# How long a process waits for the others of WORLD_SIZE to join (seconds; torch's own default is
# 30 min, and a rank started alone waited 765 s deaf to SIGTERM before it was killed).
DIST_TIMEOUT_ENV, DIST_TIMEOUT_S = "ADAPGRASP_DIST_TIMEOUT_S", 60


class RendezvousError(RuntimeError):
    """The processes of a distributed run did not all join within the timeout."""


def _init_process_group(backend: str, world: int) -> None:
    """torch.distributed.init_process_group, bounded by ADAPGRASP_DIST_TIMEOUT_S (default 60 s).
    The wait runs in a helper thread while the main thread polls it, so SIGTERM and SIGINT end it
    at once (torch's C++ wait never returns to Python, where signal handlers run)."""
    import datetime
    import threading

    timeout_s = errors.env_int(DIST_TIMEOUT_ENV, DIST_TIMEOUT_S)
    if timeout_s < 1:
        raise errors.UsageError(f"the environment variable {DIST_TIMEOUT_ENV} must be >= 1 (seconds), got {timeout_s}")
    box = {}

    def rendezvous():
        try:
            torch.distributed.init_process_group(backend=backend, timeout=datetime.timedelta(seconds=timeout_s))
        except BaseException as e:   # reported by the main thread
            box["error"] = e

    t = threading.Thread(target=rendezvous, name="rendezvous", daemon=True)
    t.start()
    deadline = time.monotonic() + timeout_s + 10
    while t.is_alive() and time.monotonic() < deadline:
        t.join(0.2)
    if t.is_alive() or "error" in box:
        import os

        where = f"{os.environ.get('MASTER_ADDR', '?')}:{os.environ.get('MASTER_PORT', '?')}"
        why = errors.one_line(box["error"])[:160] if "error" in box else "no answer"
        raise RendezvousError(f"the {world} processes of WORLD_SIZE={world} did not all join at {where} within "
                              f"{timeout_s} s ({why}); start every rank (torchrun --nproc-per-node {world} ...), or "
                              f"unset WORLD_SIZE for one process; {DIST_TIMEOUT_ENV} sets the wait")


def setup():
    """(rank, world, device); initialises torch.distributed under torchrun (WORLD_SIZE > 1)."""
    world = errors.env_int("WORLD_SIZE", 1)
    if world > 1 and not torch.distributed.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        _init_process_group(backend, world)
    rank = torch.distributed.get_rank() if world > 1 else 0
    if torch.cuda.is_available():
        local = errors.env_int("LOCAL_RANK", 0)
        torch.cuda.set_device(local)
        device = torch.device("cuda", local)
    else:
        device = torch.device("cpu")
    return rank, world, device


def barrier(world):
    if world > 1:
        torch.distributed.barrier()


class LossModule(torch.nn.Module):
    """DistributedDataParallel synchronises gradients through `forward`; the contract's entry
    point is `loss`, so this wrapper's forward is the detector's loss."""

    def __init__(self, detector):
        super().__init__()
        self.detector = detector

    def forward(self, images, targets):
        return self.detector.loss(images, targets)
