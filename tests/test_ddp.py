"""Data-parallel training: 2 CPU processes (gloo) end with identical weights."""

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from tiny_training import make_tiny_run, synthetic_demonstrations

from kan_policy.modules.lazy_compile import set_compile_enabled

WORLD_SIZE = 2
STEPS = 4
VARIANTS = ("kp_c", "kp_t")


def _train_rank(rank, init_file, out_dir):
    """One rank: train each variant with DDP and save its weights and first windows."""
    torch.set_num_threads(1)
    set_compile_enabled(False)
    dist.init_process_group(
        "gloo", init_method=f"file://{init_file}", rank=rank, world_size=WORLD_SIZE
    )
    try:
        rows = synthetic_demonstrations()
        result = {}
        for variant in VARIANTS:
            run = make_tiny_run(variant, rows, steps=STEPS, rank=rank, ddp=True)
            windows = []

            def record_windows(batch, windows=windows):
                windows.append(batch["observation"].clone())
                return batch

            run.trainer.register_op("process_optim_batch", record_windows)
            run.trainer.train()
            result[variant] = {
                "policy": run.policy.state_dict(),
                "ema": run.ema.state_dict(),
                "windows": torch.stack(windows),
            }
        torch.save(result, out_dir / f"rank{rank}.pt")
    finally:
        dist.destroy_process_group()


@pytest.fixture(scope="module")
def rank_results(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("ddp")
    mp.spawn(_train_rank, args=(out_dir / "init", out_dir), nprocs=WORLD_SIZE, join=True)
    return [torch.load(out_dir / f"rank{r}.pt", weights_only=True) for r in range(WORLD_SIZE)]


@pytest.mark.parametrize("variant", VARIANTS)
def test_ranks_hold_identical_weights_after_training(rank_results, variant):
    rank0, rank1 = (result[variant] for result in rank_results)
    # Each rank drew its own windows: without gradient averaging the weights would diverge.
    assert rank0["windows"].shape[0] == STEPS
    assert not torch.equal(rank0["windows"], rank1["windows"])
    for part in ("policy", "ema"):
        assert rank0[part].keys() == rank1[part].keys()
        for key in rank0[part]:
            assert torch.equal(rank0[part][key], rank1[part][key]), (part, key)
    # ... and they did train away from the shared initial weights.
    torch.manual_seed(0)
    initial = make_tiny_run(variant, synthetic_demonstrations(), steps=STEPS).policy.state_dict()
    assert any(not torch.equal(initial[k], rank0["policy"][k]) for k in initial)
