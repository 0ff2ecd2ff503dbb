"""The offline Trainer and its hooks on tiny synthetic demonstrations (every variant)."""

import json
import math
import os
import shutil
import signal

import pytest
import torch
from tiny_training import (
    fixed_batch_loss,
    make_tiny_run,
    synthetic_demonstrations,
)
from torchrl.checkpoint import Checkpoint, resolve_checkpoint_path
from torchrl.record.loggers import CSVLogger

from kan_policy.agents import offline_training
from kan_policy.agents.policy_checkpoint import load_policy_snapshot
from kan_policy.agents.training.config_schema import validate
from kan_policy.agents.training.hydra_entry import compose_config
from kan_policy.modules.denoiser_factory import DENOISERS

pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")

ROWS = synthetic_demonstrations()


def _flat_params(module):
    return torch.cat([p.detach().flatten() for p in module.parameters()]).clone()


@pytest.mark.parametrize("variant", DENOISERS)
def test_loss_decreases_within_a_few_dozen_steps(variant):
    # 60 steps: the DP-C + Group-KAN ablation (a width-2 GELU-rational head) learns slowest.
    run = make_tiny_run(variant, ROWS, steps=60, lr=3e-3, batch_size=32)
    before = fixed_batch_loss(run.policy, ROWS)
    run.trainer.train()
    after = fixed_batch_loss(run.policy, ROWS)
    assert run.trainer.collected_frames == 60
    assert after < 0.85 * before, (before, after)
    # The EMA copy, which evaluation uses, has learned too.
    assert fixed_batch_loss(run.ema.module, ROWS) < 0.9 * before


def test_optimizer_is_fused_adamw_with_the_plain_update():
    run = make_tiny_run("dp_c", ROWS, steps=1)
    fused = run.optimizer
    assert isinstance(fused, torch.optim.AdamW) and fused.param_groups[0]["fused"]
    for group in fused.param_groups:
        group["lr"] = 1e-3  # the warm-up schedule starts at 0
    params = [p for group in fused.param_groups for p in group["params"]]
    plain_params = [p.detach().clone().requires_grad_() for p in params]
    settings = {k: fused.param_groups[0][k] for k in ("lr", "betas", "weight_decay", "eps")}
    plain = torch.optim.AdamW(plain_params, **settings)
    torch.manual_seed(0)
    for _ in range(3):
        for p, q in zip(params, plain_params):
            p.grad = torch.randn_like(p)
            q.grad = p.grad.clone()
        fused.step()
        plain.step()
    for p, q in zip(params, plain_params):
        torch.testing.assert_close(p.detach(), q.detach(), rtol=1e-5, atol=1e-7)


def test_learning_rate_warms_up_then_follows_a_cosine():
    steps, warmup, lr = 10, 3, 1e-3
    run = make_tiny_run("dp_t", ROWS, steps=steps, lr=lr, warmup_steps=warmup)
    used = []

    def record_lr(batch):
        used.append(run.optimizer.param_groups[0]["lr"])  # the lr of the step about to run
        return batch

    run.trainer.register_op("process_optim_batch", record_lr)
    run.trainer.train()
    expected = [lr * k / warmup for k in range(warmup)] + [
        lr * 0.5 * (1 + math.cos(math.pi * (k - warmup) / (steps - warmup)))
        for k in range(warmup, steps)
    ]
    assert used == pytest.approx(expected, abs=1e-12)
    assert run.optimizer.param_groups[0]["lr"] == pytest.approx(0.0, abs=1e-12)


def test_constant_schedule_holds_the_peak_after_the_warm_up():
    optimizer = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=1e-3)
    schedule = offline_training.make_lr_schedule(
        optimizer, kind=offline_training.CONSTANT, warmup_steps=2, total_steps=5
    )
    used = []
    for _ in range(6):
        used.append(optimizer.param_groups[0]["lr"])
        optimizer.step()
        schedule.step()
    assert used == pytest.approx([0.0, 5e-4, 1e-3, 1e-3, 1e-3, 1e-3], abs=1e-12)


def test_unknown_schedule_is_refused_by_the_trainer_and_the_config():
    optimizer = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=1e-3)
    with pytest.raises(ValueError, match="lr schedule must be one of"):
        offline_training.make_lr_schedule(optimizer, kind="linear", warmup_steps=0, total_steps=5)
    with pytest.raises(ValueError, match=r"optim\.schedule must be one of"):
        validate(compose_config("kp_c", ["optim.schedule=linear"]))


def test_ema_hook_averages_with_diffusion_policy_decay():
    run = make_tiny_run("kp_t", ROWS, steps=8)
    history = []
    run.trainer.register_op("post_optim", lambda: history.append(_flat_params(run.policy)))
    run.trainer.train()
    assert len(history) == 8
    # DP's EMAModel: update n (0-based) uses decay 0 for n < 2, else min(1 - n ** -0.75, 0.9999).
    average = None
    for n, weights in enumerate(history):
        decay = 0.0 if n < 2 else min(1 - n**-0.75, 0.9999)
        average = weights.clone() if average is None else decay * average + (1 - decay) * weights
    ema_weights = _flat_params(run.ema.module)
    torch.testing.assert_close(ema_weights, average, rtol=1e-5, atol=1e-6)
    assert not torch.allclose(ema_weights, history[-1])
    assert run.ema.num_updates == 8


def test_sigint_stops_at_a_step_boundary_and_leaves_a_resumable_checkpoint(tmp_path):
    run = make_tiny_run("kp_c", ROWS, steps=20, run_dir=tmp_path, checkpoint_interval=1000)

    def ctrl_c_at_step_3():
        if run.trainer.collected_frames == 3:
            os.kill(os.getpid(), signal.SIGINT)

    run.trainer.register_op("post_steps", ctrl_c_at_step_3)
    with run.trainer.stop_on_signal():
        run.trainer.train()
    assert run.trainer.collected_frames == 3
    path = resolve_checkpoint_path(tmp_path / "checkpoints")
    assert Checkpoint.manifest(path)["metadata"]["collected_frames"] == 3

    resumed = make_tiny_run("kp_c", ROWS, steps=20, run_dir=tmp_path, checkpoint_interval=1000)
    resumed.trainer.load_from_file(tmp_path / "checkpoints")
    assert resumed.trainer.collected_frames == 3
    for ours, theirs in zip(resumed.policy.state_dict().values(), run.policy.state_dict().values()):
        assert torch.equal(ours, theirs)
    resumed.trainer.train()
    assert resumed.trainer.collected_frames == 20


@pytest.mark.parametrize("variant", ["kp_c", "kp_t"])
def test_snapshots_hold_the_ema_policy(tmp_path, variant):
    run = make_tiny_run(variant, ROWS, steps=6, run_dir=tmp_path, eval_interval=3)
    run.trainer.train()
    snapshots = sorted(p.name for p in (tmp_path / "snapshots").iterdir())
    assert snapshots == ["last.ckpt", "step_0000003.ckpt", "step_0000006.ckpt"]

    policy, metadata = load_policy_snapshot(
        tmp_path / "snapshots" / "last.ckpt", expected_variant=variant
    )
    assert metadata["info"]["step"] == 6
    expected = run.ema.module.state_dict()
    assert policy.state_dict().keys() == expected.keys()
    for key, value in policy.state_dict().items():
        assert torch.equal(value, expected[key]), key
    # Same seed, same chunk: the snapshot samples exactly as the in-memory EMA policy.
    obs = ROWS["observation"][:2].unsqueeze(0)
    run.ema.module.eval()
    chunks = []
    for model in (policy, run.ema.module):
        model.set_sampling_seed(7)
        chunks.append(model(obs)[1])
    torch.testing.assert_close(chunks[0], chunks[1], rtol=0, atol=0)


def test_snapshots_hold_the_training_clock_without_evaluations_across_a_resume(
    tmp_path, monkeypatch
):
    # A fake clock: each optimisation step takes 1 s, each evaluation 100 s, and the second
    # session's clock starts elsewhere (as a new process's would).
    clock = [0.0]
    monkeypatch.setattr(offline_training, "_training_clock", lambda: clock[0])

    def evaluate(policy):
        clock[0] += 100.0
        return {"mean_score": 0.5}

    def make_run():
        run = make_tiny_run(
            "dp_c", ROWS, steps=6, run_dir=tmp_path, eval_interval=2, evaluate=evaluate
        )
        run.trainer.register_op("post_optim", lambda: clock.__setitem__(0, clock[0] + 1.0))
        return run

    first = make_run()

    def stop_after_step_3():
        if first.trainer.collected_frames == 3:
            first.trainer.request_stop("test interruption")

    first.trainer.register_op("post_steps", stop_after_step_3)
    first.trainer.train()
    assert first.trainer.collected_frames == 3
    clock[0] = 5000.0
    second = make_run()
    second.trainer.load_from_file(tmp_path / "checkpoints")
    second.trainer.train()

    def train_seconds(step):
        path = tmp_path / "snapshots" / f"step_{step:07d}.ckpt"
        return load_policy_snapshot(path)[1]["info"]["train_seconds"]

    assert [train_seconds(step) for step in (2, 4, 6)] == [2.0, 4.0, 6.0]


def test_resume_checkpoints_are_recognised_as_holding_the_training_clock(tmp_path):
    # The resume path of offline_run loads strictly only checkpoints that hold the clock;
    # a checkpoint of a run with snapshots must hold it, and one written without it must not.
    run = make_tiny_run("dp_c", ROWS, steps=2, run_dir=tmp_path / "run", checkpoint_interval=1)
    run.trainer.train()
    path = resolve_checkpoint_path(tmp_path / "run" / "checkpoints")
    assert offline_training.checkpoint_has_training_clock(path)
    old = tmp_path / "old"
    shutil.copytree(path, old)
    manifest = json.loads((old / "manifest.json").read_text())
    del manifest["components"][f"trainer_module.{offline_training.EVALUATION_HOOK_NAME}"]
    (old / "manifest.json").write_text(json.dumps(manifest))
    assert not offline_training.checkpoint_has_training_clock(old)


def test_logger_receives_loss_and_throughput(tmp_path):
    logger = CSVLogger(exp_name="train", log_dir=str(tmp_path))
    run = make_tiny_run("dp_t", ROWS, steps=6, logger=logger, log_interval=1)
    run.trainer.train()
    scalars = {p.stem: p for p in tmp_path.rglob("*.csv")}
    assert {"loss_diffusion", "samples_per_s"} <= set(scalars), sorted(scalars)
    losses = [float(line.split(",")[1]) for line in scalars["loss_diffusion"].read_text().split()]
    assert losses and all(math.isfinite(v) and v > 0 for v in losses)
