"""BET and IBC through the project's protocol: optimizer groups, rollouts, snapshots, the CLI."""

from __future__ import annotations

import json
import re
import sys

import pytest
import torch
from test_bet import tiny_bet
from test_ibc import tiny_ibc
from test_recipes import ENV_ID, _run, _write_synthetic_pusht_dataset
from tiny_training import synthetic_demonstrations

from kan_policy.agents.chunked_policy import ChunkedPolicy
from kan_policy.agents.evaluation.rollout import evaluate_policy
from kan_policy.agents.offline_training import make_optimizer
from kan_policy.agents.policy_checkpoint import load_policy_snapshot, save_policy_snapshot
from kan_policy.agents.training.hydra_entry import compose_config, train
from kan_policy.agents.training.run_setup import make_eval_env_factory, run_identity
from kan_policy.agents.window_sampler import make_window_buffer
from kan_policy.envs.task_registry import get_task
from kan_policy.modules.group_rational import GroupRational

pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")

TINY_POLICIES = {"bet": tiny_bet, "ibc": tiny_ibc}
VARIANTS = [("bet", "bet"), ("bet", "bet_groupkan"), ("ibc", "ibc"), ("ibc", "ibc_groupkan")]


def _train_steps(policy, steps: int) -> None:
    cfg = policy.config
    buffer = make_window_buffer(
        synthetic_demonstrations(),
        horizon=cfg.horizon,
        n_obs_steps=cfg.n_obs_steps,
        n_action_steps=cfg.n_action_steps,
        batch_size=16,
        generator=torch.Generator().manual_seed(0),
    )
    loss = policy.make_loss(generator=torch.Generator().manual_seed(1), mask_padding=True)
    optimizer = make_optimizer(policy, lr=1e-2, betas=(0.9, 0.95), weight_decay=0.1)
    for _ in range(steps):
        total = sum(v for k, v in loss(buffer.sample()).items() if k.startswith("loss_"))
        optimizer.zero_grad()
        total.backward()
        optimizer.step()


@pytest.mark.parametrize("family", ["bet", "ibc"])
def test_group_kan_rationals_are_optimised_without_decay_and_change(family):
    policy = TINY_POLICIES[family](f"{family}_groupkan")
    rationals = [m for m in policy.modules() if isinstance(m, GroupRational)]
    assert len(rationals) == 2  # K1 and K2 of the head
    rational_ids = {id(p) for m in rationals for p in m.parameters()}
    groups = policy.optim_groups(0.1)
    no_decay = {id(p) for g in groups if g["weight_decay"] == 0.0 for p in g["params"]}
    assert rational_ids <= no_decay
    before = [p.detach().clone() for m in rationals for p in m.parameters()]
    _train_steps(policy, 3)
    after = [p.detach() for m in rationals for p in m.parameters()]
    assert all(not torch.equal(b, a) for b, a in zip(before, after))


@pytest.mark.parametrize("family", ["bet", "ibc"])
def test_a_plain_head_has_no_rationals(family):
    policy = TINY_POLICIES[family](family)
    assert not any(isinstance(m, GroupRational) for m in policy.modules())


@pytest.mark.parametrize(("family", "variant"), VARIANTS)
def test_snapshots_round_trip_through_the_registry(family, variant, tmp_path):
    policy = TINY_POLICIES[family](variant).eval()
    assert isinstance(policy, ChunkedPolicy)
    path = save_policy_snapshot(policy, tmp_path / "policy.ckpt", info={"step": 1})
    loaded, metadata = load_policy_snapshot(path, expected_variant=variant)
    assert type(loaded) is type(policy) and loaded.config == policy.config
    assert metadata["policy_type"] == family
    obs = synthetic_demonstrations()["observation"][:2].expand(2, 2, -1)
    policy.set_sampling_seed(0)
    loaded.set_sampling_seed(0)
    _, chunk = policy(obs)
    assert torch.equal(loaded(obs)[1], chunk)


@pytest.mark.parametrize("family", ["bet", "ibc"])
def test_chunked_rollouts_run_through_the_evaluation_runner(family):
    policy = TINY_POLICIES[family](family)
    task = get_task("KP/PushT-v0")  # the synthetic demos' 5-D observation, 2-D action
    make_env = make_eval_env_factory(task.env_id, policy.config.n_obs_steps, max_steps=8)
    records, _ = evaluate_policy(
        policy,
        make_env,
        task=task,
        start_seed=task.test_start_seed,
        episodes=2,
        num_envs=2,
        max_steps=8,
        progress=False,
    )
    assert [r.seed for r in records] == [task.test_start_seed, task.test_start_seed + 1]
    assert all(r.steps == 8 for r in records)


def test_run_identity_ignores_the_sections_of_other_families():
    diffusion = run_identity(compose_config("dp_c"))
    assert "bet" not in diffusion and "ibc" not in diffusion
    bet = run_identity(compose_config("bet", ["bet.num_bins=12"]))
    assert bet["bet"]["num_bins"] == 12 and "ibc" not in bet


def test_bad_family_settings_fail_at_validation():
    from kan_policy.agents.training.config_schema import validate

    with pytest.raises(ValueError, match=r"model\.name=ibc \(ibc policy\): IBC predicts only"):
        validate(compose_config("ibc", ["policy.horizon=16"]))
    with pytest.raises(ValueError, match=r"bet\.temperature must be > 0"):
        validate(compose_config("bet_groupkan", ["bet.temperature=0"]))


@pytest.mark.parametrize(
    ("variant", "override"),
    [
        ("bet", "policy.num_inference_steps=100"),
        ("ibc", "policy.prediction_type=epsilon"),
        ("bet", "ibc.dfo_iters=7"),
        ("dp_c", "bet.num_bins=12"),
        ("kp_t", "ibc.train_negatives=65"),
    ],
)
def test_settings_of_another_family_are_refused_not_ignored(variant, override):
    from kan_policy.agents.training.config_schema import validate

    key = override.partition("=")[0]
    with pytest.raises(ValueError, match=rf"{re.escape(key)}: not used by model\.name={variant}"):
        validate(compose_config(variant, [override]))


#: Tiny sizes of the training smoke runs (Hydra overrides).
TINY_RUN_OVERRIDES = {
    "bet_groupkan": ["model.preset=tiny", "bet.num_bins=4"],
    "ibc": ["model.preset=tiny", "ibc.train_negatives=8", "ibc.dfo_samples=16"],
}


def _train_overrides(variant, tmp_path):
    _write_synthetic_pusht_dataset(tmp_path / "data")
    return [
        f"run_dir={tmp_path / 'run'}", f"data.root={tmp_path / 'data'}", "data.generate=false",
        "threads=1", "train.steps=3", "train.batch_size=8", "train.progress_bar=false",
        "optim.warmup_steps=1", "eval.episodes=2", "eval.num_envs=2", "eval.max_steps=6",
        "eval.during_training_episodes=0", "logger.backend=", *TINY_RUN_OVERRIDES[variant],
    ]  # fmt: skip


def _assert_trained(run_dir, variant):
    records = json.loads((run_dir / "eval" / "results.json").read_text())["records"]
    assert [r["seed"] for r in records] == [100000, 100001]
    policy, metadata = load_policy_snapshot(
        run_dir / "snapshots" / "last.ckpt", expected_env_id=ENV_ID
    )
    assert policy.config.variant == variant and metadata["info"]["step"] == 3


def test_a_tiny_bet_run_trains_snapshots_and_evaluates(tmp_path):
    summary = train(compose_config("bet_groupkan", _train_overrides("bet_groupkan", tmp_path)))
    assert summary is not None
    _assert_trained(tmp_path / "run", "bet_groupkan")


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["bet_groupkan", "ibc"])
def test_kan_policy_train_runs_a_tiny_variant_as_a_subprocess(variant, tmp_path):
    command = [sys.executable, "-m", "kan_policy.agents.cli", "train", variant]
    result = _run([*command, *_train_overrides(variant, tmp_path)], cwd=tmp_path)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    _assert_trained(tmp_path / "run", variant)
