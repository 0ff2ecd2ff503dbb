"""One policy protocol, one policy-type registry, one variant table.

A second policy family (a linear chunk regressor) is defined and registered from inside this
test; it trains with the offline Trainer, saves and reloads as a snapshot, and runs through the
evaluation runner without library changes: the proof that BET and IBC plug in.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from tiny_training import ACTION_DIM, OBS_DIM, synthetic_demonstrations, tiny_policy_config
from torch import Tensor, nn
from torchrl.objectives import LossModule

from kan_policy.agents import cli
from kan_policy.agents.chunked_policy import ChunkedPolicy, ChunkedPolicyConfig
from kan_policy.agents.diffusion_policy import DiffusionPolicy
from kan_policy.agents.ema import EMAModel
from kan_policy.agents.evaluation import comparison
from kan_policy.agents.evaluation.rollout import evaluate_policy
from kan_policy.agents.offline_training import make_offline_trainer, make_optimizer
from kan_policy.agents.policy_checkpoint import (
    load_policy_snapshot,
    read_snapshot_metadata,
    save_policy_snapshot,
)
from kan_policy.agents.policy_types import (
    get_policy_type,
    register_policy_type,
    registered_policy_types,
    unregister_policy_type,
)
from kan_policy.agents.training.hydra_entry import CONFIG_DIR, compose_config
from kan_policy.agents.training.run_setup import make_eval_env_factory
from kan_policy.agents.variants import VARIANTS, comparison_pairs, get_variant
from kan_policy.agents.window_sampler import make_window_buffer
from kan_policy.envs.task_registry import get_task
from kan_policy.modules.denoiser_factory import DENOISERS

POLICY_TYPE = "test_linear_chunk"


@dataclasses.dataclass(frozen=True)
class LinearChunkConfig:
    """The toy family's config: the protocol's fields and nothing else."""

    obs_dim: int
    action_dim: int
    horizon: int = 8
    n_obs_steps: int = 2
    n_action_steps: int = 4
    env_id: str | None = None

    @property
    def variant(self) -> str:
        return "linear_chunk"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LinearChunkConfig:
        return cls(**data)


class LinearChunkLoss(LossModule):
    """Mean squared error of the predicted horizon against the window's actions."""

    def __init__(self, policy: LinearChunkPolicy) -> None:
        super().__init__()
        self.policy = policy

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        obs = tensordict["observation"][:, : self.policy.config.n_obs_steps]
        prediction = self.policy.predict(obs)
        return TensorDict(
            {"loss_chunk": (prediction - tensordict["action"]).square().mean()}, batch_size=[]
        )


class LinearChunkPolicy(nn.Module):
    """``a[0:H] = W · o[0:To] + b``: a deterministic chunked policy (no normalizer)."""

    POLICY_TYPE: ClassVar[str] = POLICY_TYPE

    def __init__(self, config: LinearChunkConfig) -> None:
        super().__init__()
        self.config = config
        self.linear = nn.Linear(
            config.n_obs_steps * config.obs_dim, config.horizon * config.action_dim
        )

    def predict(self, obs_history: Tensor) -> Tensor:
        cfg = self.config
        flat = self.linear(obs_history.flatten(-2).to(self.linear.weight.dtype))
        return flat.unflatten(-1, (cfg.horizon, cfg.action_dim))

    def forward(self, obs_history: Tensor) -> tuple[Tensor, Tensor]:
        prediction = self.predict(obs_history)
        start = self.config.n_obs_steps - 1
        return prediction, prediction[..., start : start + self.config.n_action_steps, :]

    def fit_normalizer(self, observation: Tensor, action: Tensor) -> None:
        pass

    def set_sampling_seed(self, seed: int | None) -> None:
        pass

    def make_loss(self, *, generator: torch.Generator | None, mask_padding: bool) -> LossModule:
        return LinearChunkLoss(self)

    def optim_groups(self, weight_decay: float) -> list[dict[str, Any]]:
        return [{"params": list(self.parameters())}]

    def sampling_settings(self) -> Mapping[str, Any]:
        return {}

    def with_sampling_overrides(self, **overrides: Any) -> None:
        if overrides:
            raise ValueError(f"linear chunk policies have no sampling settings {list(overrides)}")


@pytest.fixture
def linear_chunk_type():
    register_policy_type(
        POLICY_TYPE, f"{__name__}.LinearChunkConfig", f"{__name__}.LinearChunkPolicy"
    )
    yield get_policy_type(POLICY_TYPE)
    unregister_policy_type(POLICY_TYPE)


def test_the_diffusion_policy_implements_the_protocol():
    policy = DiffusionPolicy(tiny_policy_config("dp_c"))
    assert isinstance(policy, ChunkedPolicy) and isinstance(policy.config, ChunkedPolicyConfig)
    assert policy.config.variant == "dp_c"
    assert "diffusion" in registered_policy_types()


def test_a_policy_family_registered_in_a_test_trains_saves_loads_and_evaluates(
    linear_chunk_type, tmp_path
):
    task = get_task("KP/PushT-v0")  # 5-D state observation, 2-D action: the synthetic dims
    assert (task.obs_dim, task.action_dim) == (OBS_DIM, ACTION_DIM)
    config = LinearChunkConfig(OBS_DIM, ACTION_DIM, env_id=task.env_id)
    policy = linear_chunk_type.instantiate(config)
    assert isinstance(policy, ChunkedPolicy)
    rows = synthetic_demonstrations()
    generator = torch.Generator().manual_seed(0)
    buffer = make_window_buffer(
        rows, horizon=8, n_obs_steps=2, n_action_steps=4, batch_size=16, generator=generator
    )
    loss_module = policy.make_loss(generator=None, mask_padding=True)
    batch = buffer.sample()
    loss_before = loss_module(batch)["loss_chunk"].item()
    trainer = make_offline_trainer(
        loss_module=loss_module,
        policy=policy,
        optimizer=make_optimizer(policy, lr=1e-2, betas=(0.9, 0.999), weight_decay=0.0),
        buffer=buffer,
        sample_generator=generator,
        loss_generator=torch.Generator().manual_seed(1),
        total_steps=60,
        warmup_steps=0,
        ema=EMAModel(policy),
        checkpoint_dir=None,
        checkpoint_interval=1000,
        snapshot_dir=tmp_path / "snapshots",
        eval_interval=0,
        progress_bar=False,
        batch_size=16,
        checkpoint_metadata={"train_seed": 0},
    )
    trainer.train()
    assert loss_module(batch)["loss_chunk"].item() < 0.5 * loss_before

    snapshot = tmp_path / "snapshots" / "last.ckpt"
    assert read_snapshot_metadata(snapshot)["policy_type"] == POLICY_TYPE
    loaded, _ = load_policy_snapshot(snapshot, expected_env_id=task.env_id)
    assert isinstance(loaded, LinearChunkPolicy) and loaded.config == config

    make_env = make_eval_env_factory(task.env_id, config.n_obs_steps, max_steps=12)
    records, _ = evaluate_policy(
        loaded,
        make_env,
        task=task,
        start_seed=task.test_start_seed,
        episodes=2,
        num_envs=2,
        max_steps=12,
        progress=False,
    )
    assert [r.seed for r in records] == [task.test_start_seed, task.test_start_seed + 1]
    assert all(r.steps == 12 for r in records)


def test_a_snapshot_of_an_unregistered_policy_type_is_refused_naming_the_registered_ones(
    linear_chunk_type, tmp_path
):
    path = save_policy_snapshot(
        linear_chunk_type.instantiate(LinearChunkConfig(OBS_DIM, ACTION_DIM)), tmp_path / "s.ckpt"
    )
    unregister_policy_type(POLICY_TYPE)
    try:
        with pytest.raises(ValueError, match=r"s\.ckpt.*test_linear_chunk.*'diffusion'"):
            load_policy_snapshot(path)
    finally:
        register_policy_type(
            POLICY_TYPE, f"{__name__}.LinearChunkConfig", f"{__name__}.LinearChunkPolicy"
        )


def test_snapshots_without_a_policy_type_load_as_diffusion_policies(tmp_path, monkeypatch):
    import kan_policy.agents.policy_checkpoint as checkpoint

    policy = DiffusionPolicy(tiny_policy_config("dp_c"))
    policy.fit_normalizer(torch.rand(10, OBS_DIM), torch.rand(10, ACTION_DIM))
    path = save_policy_snapshot(policy, tmp_path / "old.ckpt")
    metadata = read_snapshot_metadata(path)
    del metadata["policy_type"]  # what a snapshot written before the type was recorded holds
    monkeypatch.setattr(checkpoint, "read_snapshot_metadata", lambda _path: metadata)
    loaded, _ = checkpoint.load_policy_snapshot(path)
    assert isinstance(loaded, DiffusionPolicy)


def test_registering_another_family_under_a_taken_name_is_refused():
    with pytest.raises(ValueError, match="already registered"):
        register_policy_type("diffusion", f"{__name__}.LinearChunkConfig", "x.Y")


# ----------------------------------------------------------------------------- variant table


def test_every_variant_has_its_config_file_family_and_baseline():
    for variant in VARIANTS.values():
        assert (CONFIG_DIR / f"{variant.config}.yaml").is_file(), variant
        assert variant.policy_type in registered_policy_types(), variant
        if variant.policy_type == "diffusion":
            assert variant.name in DENOISERS, variant
        assert variant.baseline is None or variant.baseline in VARIANTS, variant


def test_ablation_variants_compose_with_their_own_model_name():
    cfg = compose_config("dp_c_groupkan", ["train.steps=3"])
    assert cfg.model.name == "dp_c_groupkan" and cfg.train.steps == 3
    with pytest.raises(ValueError, match="variant must be one of"):
        compose_config("dp_x")


def test_the_cli_and_the_comparison_offer_exactly_the_variant_table():
    train = cli.build_parser().parse_args(["train", "dp_t_kanlinear"])
    assert train.variant == "dp_t_kanlinear"
    choices = {action.dest: action.choices for action in comparison.build_parser()._actions}[
        "variants"
    ]
    assert list(choices) == list(VARIANTS)


def test_comparison_pairs_follow_the_baselines():
    assert comparison_pairs(["dp_c", "kp_c", "dp_t"]) == [("KP-C", "DP-C")]
    assert comparison_pairs(["dp_t", "dp_t_kanlinear"]) == [("DP-T+KANLinear", "DP-T")]
    assert get_variant("kp_t").baseline == "dp_t"


def test_an_unknown_model_name_is_a_config_error_naming_the_variants():
    from omegaconf import OmegaConf

    from kan_policy.agents.training.config_schema import OfflineConfig, validate

    cfg = OmegaConf.structured(OfflineConfig)
    cfg.model.name = "bet_x"
    with pytest.raises(ValueError, match=r"model\.name: variant must be one of \['dp_c'"):
        validate(cfg)
