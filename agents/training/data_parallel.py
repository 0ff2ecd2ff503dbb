"""Data-parallel training started by the recipe itself: ``processes=N`` without ``torchrun``.

Demonstrations are generated once, in this process, before the ranks start; then
``torch.multiprocessing`` spawns N local DDP ranks (gloo on CPU, NCCL with one GPU each on
CUDA), each running the same recipe body with the same config and ``cores / N`` torch threads.
A Ctrl-C reaches every rank once; they agree to stop after the same step
(``CollectiveStopHook``) and rank 0 writes the final checkpoint.

Measured on the 2-core development machine (KP-C ``cpu`` preset): two single-threaded ranks
train at 360 samples/s for a global batch of 64 and 575 for 128, one process with two threads
at 410 and 530-665, so ``processes=1`` stays the default there; the ranks pay off with more
cores or GPUs.
"""

from __future__ import annotations

import os
import signal
import socket
from collections.abc import Callable

import torch
import torch.multiprocessing as mp
from omegaconf import DictConfig

from kan_policy.agents.training.config_schema import check_batch_split, validate
from kan_policy.agents.training.run_setup import make_demonstrations

RecipeBody = Callable[[DictConfig], object]


def available_cores() -> int:
    """CPU cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def run_data_parallel(body: RecipeBody, cfg: DictConfig, processes: int) -> None:
    """Run ``body(cfg)`` on ``processes`` local DDP ranks and wait for them.

    Args:
        body: The recipe body (``offline_recipe.run``); it joins the process group itself.
        cfg: The validated recipe config.
        processes: Number of ranks (>= 2).

    Raises:
        ValueError: ``train.batch_size`` is not divisible by ``processes``.
        torch.multiprocessing.ProcessRaisedException: A rank failed (its traceback included).
    """
    validate(cfg)
    check_batch_split(cfg.train.batch_size, processes, f"processes={processes}")
    make_demonstrations(cfg)  # generate once, with the progress bar, before the ranks start
    threads = cfg.threads or max(1, available_cores() // processes)
    port = _free_port()
    # The ranks catch Ctrl-C themselves and stop cleanly; this process just waits for them.
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        mp.spawn(
            _rank_main,
            args=(body, cfg, processes, port, threads),
            nprocs=processes,
            join=True,
        )
    finally:
        signal.signal(signal.SIGINT, previous)


def _rank_main(
    rank: int, body: RecipeBody, cfg: DictConfig, world_size: int, port: int, threads: int
) -> None:
    signal.signal(signal.SIGINT, signal.default_int_handler)  # undo the parent's SIG_IGN
    os.environ.update(
        RANK=str(rank),
        LOCAL_RANK=str(rank),
        WORLD_SIZE=str(world_size),
        LOCAL_WORLD_SIZE=str(world_size),
        MASTER_ADDR="127.0.0.1",
        MASTER_PORT=str(port),
    )
    torch.set_num_threads(threads)
    try:
        body(cfg)
    finally:
        if torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])
