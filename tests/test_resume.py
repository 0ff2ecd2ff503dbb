"""Resuming an interrupted run reaches exactly the state of the uninterrupted run."""

import pytest
import torch
from tiny_training import make_tiny_run, synthetic_demonstrations

pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")

ROWS = synthetic_demonstrations()
STEPS = 8


def _assert_same(ours, theirs, where=""):
    """Exact equality of nested state (tensors bitwise, generator states included)."""
    if isinstance(ours, torch.Tensor):
        assert isinstance(theirs, torch.Tensor) and ours.dtype == theirs.dtype, where
        assert torch.equal(ours, theirs), where
    elif isinstance(ours, dict):
        assert ours.keys() == theirs.keys(), where
        for key in ours:
            _assert_same(ours[key], theirs[key], f"{where}.{key}")
    elif isinstance(ours, (list, tuple)):
        assert len(ours) == len(theirs), where
        for i, (a, b) in enumerate(zip(ours, theirs)):
            _assert_same(a, b, f"{where}[{i}]")
    else:
        assert ours == theirs, where


def _final_state(run):
    trainer = run.trainer
    return {
        "steps": (trainer.collected_frames, trainer._optim_count),
        "policy": run.policy.state_dict(),
        "ema": run.ema.state_dict(),
        "optimizer": run.optimizer.state_dict(),
        "lr_scheduler": trainer._modules["lr_scheduler"].state_dict(),
        "window_sampler": trainer._modules["window_sampler"].state_dict(),
        "loss_generator": trainer._modules["loss_generator"].state_dict(),
        "global_rng": torch.get_rng_state(),
    }


def _stop_at(trainer, step):
    def request_stop():
        if trainer.collected_frames == step:
            trainer.request_stop("test interruption")

    trainer.register_op("post_steps", request_stop)


# dp_t has attention dropout (global RNG); kp_c and kp_t carry the KAN parameters.
@pytest.mark.parametrize("variant", ["kp_c", "dp_t", "kp_t"])
def test_stopped_and_resumed_run_equals_uninterrupted_run(tmp_path, variant):
    straight = make_tiny_run(variant, ROWS, steps=STEPS, run_dir=tmp_path / "straight")
    straight.trainer.train()
    expected = _final_state(straight)

    first = make_tiny_run(variant, ROWS, steps=STEPS, run_dir=tmp_path / "split")
    _stop_at(first.trainer, STEPS // 2)
    first.trainer.train()
    assert first.trainer.collected_frames == STEPS // 2
    # Nothing in the process carries over except the checkpoint: scramble the global RNG.
    torch.manual_seed(12345)
    second = make_tiny_run(variant, ROWS, steps=STEPS, run_dir=tmp_path / "split")
    second.trainer.load_from_file(tmp_path / "split" / "checkpoints")
    assert second.trainer.collected_frames == STEPS // 2
    second.trainer.train()
    _assert_same(_final_state(second), expected)


def test_resume_from_a_periodic_checkpoint_after_a_crash(tmp_path):
    # The run keeps its step-4 and step-8 checkpoints; a crash right after step 4 would have
    # left only the first, which must lead to the same end.
    straight = make_tiny_run(
        "dp_c", ROWS, steps=STEPS, run_dir=tmp_path, checkpoint_interval=STEPS // 2
    )
    straight.trainer.train()
    expected = _final_state(straight)
    checkpoints = sorted((tmp_path / "checkpoints").iterdir())
    assert [p.name for p in checkpoints] == ["checkpoint-000000000004", "checkpoint-000000000008"]

    torch.manual_seed(12345)
    resumed = make_tiny_run("dp_c", ROWS, steps=STEPS)
    resumed.trainer.load_from_file(checkpoints[0])
    assert resumed.trainer.collected_frames == STEPS // 2
    resumed.trainer.train()
    _assert_same(_final_state(resumed), expected)


def test_a_run_with_a_different_seed_ends_elsewhere(tmp_path):
    # Guards the equality tests above against comparing states that cannot differ.
    runs = [make_tiny_run("dp_t", ROWS, steps=STEPS, seed=seed) for seed in (0, 1)]
    for run in runs:
        run.trainer.train()
    a, b = (run.policy.state_dict() for run in runs)
    assert any(not torch.equal(a[key], b[key]) for key in a)
