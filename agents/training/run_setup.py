"""``make_*`` helpers of the offline recipes: they turn the validated config into library objects.

Only this module and the recipe bodies read the Hydra config; everything they build takes typed
arguments (TorchRL's sota-implementations split).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.data.datasets import load_dataset
from torchrl.envs import EnvBase
from torchrl.record.loggers import CSVLogger, Logger, TensorboardLogger

import kan_policy.envs
from kan_policy.agents.action_codec import ActionCodec, codec_for_layout
from kan_policy.agents.action_codec_policy import with_action_codec
from kan_policy.agents.bet_config import BETPolicyConfig
from kan_policy.agents.chunked_policy import ChunkedPolicy, ChunkedPolicyConfig
from kan_policy.agents.evaluation.rollout import EnvFactory
from kan_policy.agents.ibc_config import IBCPolicyConfig
from kan_policy.agents.policy_config import DiffusionPolicyConfig
from kan_policy.agents.policy_types import get_policy_type
from kan_policy.agents.training.assembly import TrainingSettings
from kan_policy.agents.training.config_schema import FAMILY_SECTIONS, DataConfig, PolicyConfig
from kan_policy.agents.variants import get_variant
from kan_policy.envs.dataset_catalog import dataset_name, register_kp_datasets, scripted_sources
from kan_policy.envs.demo_collection import collect_demos_command, default_collection_identity
from kan_policy.envs.task_registry import get_task

# ----------------------------------------------------------------------------- processes


def init_distributed() -> tuple[int, int]:
    """Join the ``torchrun`` process group if there is one (gloo on CPU, NCCL on GPU).

    Returns:
        ``(rank, world_size)``; ``(0, 1)`` outside ``torchrun``.
    """
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size == 1:
        return 0, 1
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    if backend == "nccl":
        # One GPU per rank: "cuda" (the config's device) then means this rank's GPU.
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    dist.init_process_group(backend)
    return dist.get_rank(), dist.get_world_size()


def resolve_run_dir(cfg: DictConfig) -> Path:
    """``cfg.run_dir`` or ``outputs/<model>/<env>/seed<seed>``."""
    if cfg.run_dir:
        return Path(cfg.run_dir)
    env_slug = cfg.env.replace("/", "_")
    return Path("outputs") / cfg.model.name / env_slug / f"seed{cfg.seed}"


# ----------------------------------------------------------------------------- data


def make_demonstrations(cfg: DictConfig) -> tuple[TensorDict, dict[str, Any]]:
    """Load the demonstrations of ``cfg.env``: ``data.path``'s, or ``<task>_<data.source>``.

    The latter is generated if allowed, missing and of a scripted source.

    Returns:
        ``(rows [N] with observation/action/episode, dataset metadata)``.
    """
    register_kp_datasets()  # the "kp:" prefix of load_dataset (kan_policy.envs does not do it)
    if cfg.data.path:  # a folder the user names: loaded as it is
        folder = Path(cfg.data.path).expanduser()
        dataset = load_dataset(f"kp:{folder.name}", root=folder.parent)
    else:
        dataset = load_dataset(
            f"kp:{dataset_name(cfg.env, cfg.data.source)}",
            root=cfg.data.root or None,
            generate=cfg.data.generate,
            generate_episodes=cfg.data.episodes,
            generate_seed=cfg.data.collect_seed,
            generate_workers=cfg.data.workers,
        )
        check_demonstrations_match(dataset.metadata, cfg, dataset.data_path)
    rows = dataset[:].select("observation", "action", "episode")
    return rows, dataset.metadata


def check_demonstrations_match(metadata: dict[str, Any], cfg: DictConfig, path: Path) -> None:
    """A collected dataset found on disk must be the one ``data.episodes``/``collect_seed`` name.

    Otherwise a run would silently train on, and report, other data than its config says (e.g.
    100 demos left from an earlier collection when the config asks for 200).

    Raises:
        ValueError: With the two ways out: the matching overrides, or the regeneration command.
    """
    source = metadata.get("source")
    if source not in scripted_sources(cfg.env) or "seed" not in metadata:
        return  # imported or hand-made data: the collection settings do not describe it
    found = (int(metadata["n_episodes"]), int(metadata["seed"]))
    command = collect_demos_command(
        cfg.env, cfg.data.episodes, cfg.data.collect_seed, path.parent, source
    )
    if found == (cfg.data.episodes, cfg.data.collect_seed):
        recorded = metadata.get("collection")
        expected = default_collection_identity(cfg.env, cfg.data.collect_seed, source)
        if recorded is None or recorded == expected:
            return
        raise ValueError(
            f"{path} was collected with settings {recorded}, but today's {source} collection "
            f"of {cfg.env} uses {expected} (the expert or its collection env changed since). "
            f"Regenerate it with:\n  {command} --overwrite\nor train on it as it is with "
            f"data.path={path}"
        )
    episodes, seed = found
    raise ValueError(
        f"{path} holds {episodes} {source} episodes collected with seed {seed}, but the config "
        f"asks for data.episodes={cfg.data.episodes} data.collect_seed={cfg.data.collect_seed}. "
        f"Train on it with data.episodes={episodes} data.collect_seed={seed} "
        "(data.max_train_episodes=K uses its first K episodes), or regenerate it with:\n"
        f"  {command} --overwrite"
    )


def select_train_episodes(rows: TensorDict, max_episodes: int) -> TensorDict:
    """The first ``max_episodes`` episodes in storage order (``0``: all)."""
    if max_episodes == 0:
        return rows
    episode_ids = torch.unique_consecutive(rows["episode"])
    if max_episodes > len(episode_ids):
        raise ValueError(
            f"data.max_train_episodes={max_episodes} exceeds the {len(episode_ids)} episodes "
            "of the dataset"
        )
    keep = torch.isin(rows["episode"], episode_ids[:max_episodes])
    return rows[keep]


# ----------------------------------------------------------------------------- env


def make_eval_env_factory(env_id: str, n_obs_steps: int, max_steps: int) -> EnvFactory:
    """``make(first_seed, num_envs, render)`` of batched envs seeded ``first_seed + i``.

    Args:
        env_id: A registered task id.
        n_obs_steps: Observation history length To of the policy.
        max_steps: Step cap of an episode.

    Returns:
        The factory :func:`~kan_policy.agents.evaluation.rollout.evaluate_policy` expects.
    """

    def make(first_seed: int, num_envs: int, render: bool) -> EnvBase:
        return kan_policy.envs.make_env(
            env_id,
            num_envs=num_envs,
            seed=first_seed,
            n_obs_steps=n_obs_steps,
            max_steps=max_steps,
            render=render,
            **(get_task(env_id).video_kwargs if render else {}),
        )

    return make


# ----------------------------------------------------------------------------- policy


def make_action_codec(cfg: DictConfig) -> ActionCodec:
    """The action representation ``policy.action_rotation`` gives for the task's action layout.

    Raises:
        ValueError: An unknown setting, or ``rotation_6d`` for a task without axis-angle actions.
    """
    return codec_for_layout(cfg.policy.action_rotation, get_task(cfg.env).action)


def make_policy_config(cfg: DictConfig, obs_dim: int, action_dim: int) -> ChunkedPolicyConfig:
    """The typed policy config of the run, built for the policy family of ``cfg.model.name``.

    Args:
        cfg: The validated run config.
        obs_dim: Observation size.
        action_dim: The model's action size (:func:`make_action_codec`'s ``model_dim``).
    """
    builders = {
        "diffusion": _diffusion_policy_config,
        "bet": _bet_policy_config,
        "ibc": _ibc_policy_config,
    }
    return builders[get_variant(cfg.model.name).policy_type](cfg, obs_dim, action_dim)


def _chunk_fields(cfg: DictConfig, obs_dim: int, action_dim: int) -> dict[str, Any]:
    """The protocol's fields every family's config has, from ``env``, ``model`` and ``policy``."""
    return {
        "obs_dim": obs_dim,
        "action_dim": action_dim,
        "horizon": cfg.policy.horizon,
        "n_obs_steps": cfg.policy.n_obs_steps,
        "n_action_steps": cfg.policy.n_action_steps,
        "preset": cfg.model.preset,
        "env_id": cfg.env,
    }


def _bet_policy_config(cfg: DictConfig, obs_dim: int, action_dim: int) -> BETPolicyConfig:
    return BETPolicyConfig(
        variant=cfg.model.name,
        network_overrides=OmegaConf.to_container(cfg.model.overrides, resolve=True),
        **_chunk_fields(cfg, obs_dim, action_dim),
        **OmegaConf.to_container(cfg.bet, resolve=True),
    )


def _ibc_policy_config(cfg: DictConfig, obs_dim: int, action_dim: int) -> IBCPolicyConfig:
    return IBCPolicyConfig(
        variant=cfg.model.name,
        network_overrides=OmegaConf.to_container(cfg.model.overrides, resolve=True),
        **_chunk_fields(cfg, obs_dim, action_dim),
        **OmegaConf.to_container(cfg.ibc, resolve=True),
    )


def _diffusion_policy_config(
    cfg: DictConfig, obs_dim: int, action_dim: int
) -> DiffusionPolicyConfig:
    return DiffusionPolicyConfig(
        denoiser=cfg.model.name,
        denoiser_overrides=OmegaConf.to_container(cfg.model.overrides, resolve=True),
        **_chunk_fields(cfg, obs_dim, action_dim),
        num_train_timesteps=cfg.policy.num_train_timesteps,
        num_inference_steps=cfg.policy.num_inference_steps,
        sampler=cfg.policy.sampler,
        prediction_type=cfg.policy.prediction_type,
    )


def check_demonstrations(rows: TensorDict, metadata: dict[str, Any], env_id: str) -> None:
    """The dataset must have been made for ``env_id`` and match its dims."""
    task = get_task(env_id)
    obs_dim, action_dim = task.obs_dim, task.action_dim
    data_obs, data_act = rows["observation"].shape[-1], rows["action"].shape[-1]
    if metadata.get("env_id") not in (None, env_id):
        raise ValueError(f"dataset was made for {metadata.get('env_id')!r}, not {env_id!r}")
    if (data_obs, data_act) != (obs_dim, action_dim):
        raise ValueError(
            f"dataset dims (obs {data_obs}, action {data_act}) do not match {env_id} "
            f"(obs {obs_dim}, action {action_dim})"
        )


def make_policy(
    config: ChunkedPolicyConfig,
    rows: TensorDict,
    device: str,
    codec: ActionCodec | None = None,
) -> ChunkedPolicy:
    """Build the policy and fit its normalizer on all demonstration frames (as DP).

    Args:
        config: The model's config.
        rows: Demonstration rows in env units.
        device: Torch device of the policy.
        codec: The model's action representation (``None``: env actions); the policy is then
            an :class:`~kan_policy.agents.action_codec_policy.ActionCodecPolicy`.
    """
    model = get_policy_type(get_variant(config.variant).policy_type).instantiate(config)
    policy = model if codec is None else with_action_codec(model, codec)
    policy.fit_normalizer(rows["observation"].float(), rows["action"].float())
    return policy.to(device)


def make_training_settings(cfg: DictConfig, is_main: bool = True) -> TrainingSettings:
    """The typed optimisation settings of the run (progress bar on rank 0 only)."""
    return TrainingSettings(
        steps=cfg.train.steps,
        batch_size=cfg.train.batch_size,
        lr=cfg.optim.lr,
        betas=tuple(cfg.optim.betas),
        weight_decay=cfg.optim.weight_decay,
        warmup_steps=cfg.optim.warmup_steps,
        lr_schedule=cfg.optim.schedule,
        clip_norm=cfg.optim.clip_norm or None,
        ema_power=cfg.train.ema_power,
        ema_max_decay=cfg.train.ema_max_decay,
        mask_padding=cfg.train.mask_padding,
        log_interval=cfg.train.log_interval,
        checkpoint_interval=cfg.train.checkpoint_interval,
        eval_interval=cfg.train.eval_interval,
        progress_bar=cfg.train.progress_bar and is_main,
        device=cfg.device,
    )


# ----------------------------------------------------------------------------- logging


def make_logger(cfg: DictConfig, run_dir: Path) -> Logger | None:
    """CSV (default) or TensorBoard logger under ``run_dir/logs``; ``None`` when disabled."""
    if cfg.logger.backend == "":
        return None
    if cfg.logger.backend == "tensorboard":
        return TensorboardLogger(exp_name="train", log_dir=str(run_dir / "logs"))
    return CSVLogger(exp_name="train", log_dir=str(run_dir / "logs"))


def run_identity(cfg: DictConfig) -> dict[str, Any]:
    """The config keys that must not change when a run is resumed."""
    container = OmegaConf.to_container(cfg, resolve=True)
    for volatile in ("resume", "run_dir", "threads", "processes", "device"):
        container.pop(volatile, None)
    added_later = {
        "data": (DataConfig, ("source", "path")),
        "policy": (PolicyConfig, ("action_rotation",)),
    }
    for section, (schema, keys) in added_later.items():  # runs from before still resume
        for later in keys:
            if container[section][later] == getattr(schema, later):
                container[section].pop(later)
    container["train"].pop("progress_bar", None)
    family = get_variant(cfg.model.name).policy_type
    for other, section in FAMILY_SECTIONS.items():  # another family's settings do not matter
        if other != family:
            container.pop(section, None)
    container["eval"] = {"during_training_episodes": container["eval"]["during_training_episodes"]}
    return json.loads(json.dumps(container))
