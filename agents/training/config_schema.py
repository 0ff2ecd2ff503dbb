"""The one structured config schema shared by every offline recipe (Hydra, validated).

Hydra type-checks values against these dataclasses and rejects unknown keys (struct mode), so a
misspelled override such as ``train.stpes=10`` fails before any work starts. Semantic checks
(sizes that must agree, positive counts) happen in :func:`validate`.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

import torch
from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from kan_policy.agents.action_codec import AXIS_ANGLE
from kan_policy.agents.bet_config import BETPolicyConfig
from kan_policy.agents.ibc_config import IBCPolicyConfig
from kan_policy.agents.offline_training import COSINE, LR_SCHEDULES
from kan_policy.agents.policy_config import DiffusionPolicyConfig
from kan_policy.agents.variants import get_variant
from kan_policy.envs.dataset_catalog import EXPERT_SOURCE, dataset_sources
from kan_policy.envs.demo_collection import check_collection_seed
from kan_policy.envs.demo_dataset import METADATA_FILE
from kan_policy.envs.seeding import check_seed_range
from kan_policy.envs.task_registry import TaskSpec, default_task_id, get_task


@dataclass
class ModelConfig:
    """The variant (``name``: a row of ``kan_policy.agents.variants.VARIANTS``) and its size."""

    name: str = "kp_c"
    preset: str = "cpu"
    # Architecture fields replacing the preset's, e.g. ``+model.overrides.down_dims=[32,64,128]``.
    overrides: dict[str, Any] = field(default_factory=dict)


# Diffusion Policy's Push-T values, as the policy config defines them.
_DP_DEFAULTS = {f.name: f.default for f in fields(DiffusionPolicyConfig) if f.default != MISSING}


@dataclass
class PolicyConfig:
    """Chunking and sampling (Diffusion Policy's Push-T values but where the cpu budget differs)."""

    horizon: int = _DP_DEFAULTS["horizon"]
    n_obs_steps: int = _DP_DEFAULTS["n_obs_steps"]
    # 4, not Diffusion Policy's 8: re-planning twice as often scored higher at the cpu budget
    # (README, "Learning efficiency"); pass policy.n_action_steps=8 for DP's value.
    n_action_steps: int = 4
    num_train_timesteps: int = _DP_DEFAULTS["num_train_timesteps"]
    num_inference_steps: int = _DP_DEFAULTS["num_inference_steps"]
    sampler: str = _DP_DEFAULTS["sampler"]
    # "sample" (x0) learns faster than DP's "epsilon" at the cpu budget; also "v_prediction".
    prediction_type: str = "sample"
    # How the model represents the task's axis-angle action blocks (action_codec.
    # ACTION_ROTATIONS): as the env takes them, or Diffusion Policy's 6-D for absolute poses.
    action_rotation: str = AXIS_ANGLE


@dataclass
class BETSection:
    """BET's objective and sampling (``bet`` variants only; defaults: Diffusion Policy's BET)."""

    num_bins: int = BETPolicyConfig.num_bins  # k-means action bins, fitted on the dataset
    kmeans_iters: int = BETPolicyConfig.kmeans_iters
    offset_loss_scale: float = BETPolicyConfig.offset_loss_scale
    focal_loss_gamma: float = BETPolicyConfig.focal_loss_gamma
    temperature: float = BETPolicyConfig.temperature  # softmax temperature of bin sampling


@dataclass
class IBCSection:
    """IBC's objective and DFO (``ibc`` variants only): Diffusion Policy's IBC-DFO."""

    # Uniform counter-examples per window and DFO candidates per chunk; None: model.preset's
    # (IBC_SAMPLE_COUNTS: cpu 64 / 256, paper Diffusion Policy's 1024 / 1024).
    train_negatives: int | None = IBCPolicyConfig.train_negatives
    dfo_samples: int | None = IBCPolicyConfig.dfo_samples
    dfo_iters: int = IBCPolicyConfig.dfo_iters
    dfo_noise_scale: float = IBCPolicyConfig.dfo_noise_scale  # normalized action units
    dfo_noise_shrink: float = IBCPolicyConfig.dfo_noise_shrink


#: Policy family -> its own section of the schema (families not listed have none).
FAMILY_SECTIONS = {"bet": "bet", "ibc": "ibc"}
#: Family -> the ``policy.*`` keys only it reads (the chunk sizes are every family's).
FAMILY_POLICY_KEYS = {
    "diffusion": ("num_train_timesteps", "num_inference_steps", "sampler", "prediction_type")
}


@dataclass
class DataConfig:
    """Demonstrations: the ``kp:`` TorchRL dataset ``<task>_<source>`` (or the one at ``path``)."""

    # "expert" (the task's scripted expert; robomimic's ph), another scripted source of the task
    # (robomimic: "mh"; generated when missing) or an importer's (imported beforehand).
    source: str = EXPERT_SOURCE
    # A kp: dataset folder (made for `env`) to train on instead; never generated.
    path: str = ""
    root: str = ""  # "" -> $KAN_POLICY_DATA_ROOT or ~/.cache/kan_policy/datasets
    episodes: int = 600  # demonstrations to generate when missing (DP has 206 human ones)
    generate: bool = True  # generate missing demonstrations instead of failing
    collect_seed: int = 0
    workers: int = 2
    max_train_episodes: int = 0  # 0: all episodes (DP's Push-T config uses 90 human ones)


@dataclass
class OptimConfig:
    """AdamW with a warm-up + cosine (or constant) schedule (defaults: DP-C's)."""

    lr: float = 1.0e-4
    betas: list[float] = field(default_factory=lambda: [0.95, 0.999])
    weight_decay: float = 1.0e-6
    warmup_steps: int = 500
    schedule: str = COSINE  # after the warm-up: offline_training.LR_SCHEDULES
    clip_norm: float = 1.0  # 0 disables gradient clipping


@dataclass
class TrainConfig:
    """Length and bookkeeping of the run (intervals in optimisation steps)."""

    steps: int = 4000
    batch_size: int = 256  # Diffusion Policy's
    log_interval: int = 100
    checkpoint_interval: int = 500
    eval_interval: int = 2000  # 0: evaluate only at the end
    progress_bar: bool = True
    mask_padding: bool = False  # DP trains on edge-padded steps too
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999


@dataclass
class EvalConfig:
    """Rollouts: the final test and the periodic checks during training.

    The test seeds only report; everything that selects (the evaluations during training, the
    choice of checkpoints or settings when tuning) runs on the held-out validation seeds.
    """

    # None: the task's (its test seeds start_seed .. start_seed + episodes - 1, its episode cap).
    episodes: int | None = None
    start_seed: int | None = None
    max_steps: int | None = None
    num_envs: int = 25  # envs stepped together (one batched forward per chunk)
    during_training_episodes: int = 10
    validation_start_seed: int = 200000  # held-out validation seeds 200000.. (never test seeds)


@dataclass
class LoggerConfig:
    """``backend``: ``csv``, ``tensorboard`` or ``""`` (no logging)."""

    backend: str = "csv"


@dataclass
class OfflineConfig:
    """Top level of every offline recipe."""

    env: str = ""  # a registered task id; "": the registry's default task
    seed: int = 0
    device: str = "cpu"
    threads: int = 0  # torch intra-op threads per process; 0: torch's default (cores / processes)
    # Data-parallel ranks the recipe starts itself (no torchrun needed; one GPU each on CUDA);
    # 1: this process only. Ignored under torchrun, whose ranks are used.
    processes: int = 1
    run_dir: str = ""  # "" -> outputs/<model.name>/<env>/seed<seed>
    resume: bool = True  # continue from run_dir's last checkpoint if there is one
    model: ModelConfig = field(default_factory=ModelConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    bet: BETSection = field(default_factory=BETSection)
    ibc: IBCSection = field(default_factory=IBCSection)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)


_MISSING_KEY = object()


def apply_task_defaults(cfg: Any, given: Iterable[str], pinned: Iterable[str] = ()) -> None:
    """Apply the task's :attr:`TaskSpec.training_defaults` to ``cfg`` in place.

    A task's value replaces a key's value only while that is still the schema's default, the
    variant's config file does not set it (``pinned``, e.g. BET's one executed action or IBC's
    batch of 256, even where that equals the schema's value) and the user did not give the key.
    An empty ``env`` becomes the default task first.

    Args:
        cfg: A composed recipe config.
        given: The user's Hydra overrides (``key=value``, also ``+key=`` / ``~key``).
        pinned: Dotted keys the variant's config file sets (:func:`config_file_keys`).

    Raises:
        ValueError: A task default names a key the schema does not have.
    """
    if not cfg.env:
        cfg.env = default_task_id()
    task = get_task(cfg.env)
    given_keys = {item.partition("=")[0].lstrip("+~") for item in given} | set(pinned)
    schema = OmegaConf.structured(OfflineConfig)
    for key, value in _task_defaults(task, cfg.data.source).items():
        if OmegaConf.select(schema, key, default=_MISSING_KEY) is _MISSING_KEY:
            raise ValueError(
                f"task {task.env_id!r}: training_defaults key {key!r} is not a recipe key"
            )
        if key not in given_keys and OmegaConf.select(cfg, key) == OmegaConf.select(schema, key):
            OmegaConf.update(cfg, key, value, merge=False)


def config_file_keys(path: str | Path) -> set[str]:
    """The dotted schema keys a recipe's YAML file sets (its ``defaults`` and ``hydra`` aside)."""
    node = OmegaConf.to_container(OmegaConf.load(path))
    keys: set[str] = set()

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict) and value:
            for name, child in value.items():
                walk(f"{prefix}.{name}" if prefix else str(name), child)
        else:
            keys.add(prefix)

    walk("", {k: v for k, v in node.items() if k not in ("defaults", "hydra")})
    return keys


def task_demo_count(env_id: str, source: str = EXPERT_SOURCE) -> int:
    """The recipes' ``data.episodes`` for ``env_id`` and a data source.

    The source's size (:attr:`DemoSource.episodes`), else the task's default, else the schema's.
    """
    defaults = _task_defaults(get_task(env_id), source)
    return defaults.get("data.episodes", DataConfig.episodes)


def _task_defaults(task: TaskSpec, source: str) -> dict[str, Any]:
    """The task's training defaults, with the dataset size of ``source`` if it has its own."""
    defaults = dict(task.training_defaults)
    if source in task.demos.episodes:
        defaults["data.episodes"] = task.demos.episodes[source]
    return defaults


def register_schema() -> None:
    """Register the schema as ``offline_schema`` for the recipes' ``defaults`` lists."""
    ConfigStore.instance().store(name="offline_schema", node=OfflineConfig)


def check_batch_split(batch_size: int, ranks: int, ranks_name: str) -> None:
    """Raises ValueError unless ``train.batch_size`` splits evenly over the data-parallel ranks."""
    if batch_size % ranks:
        raise ValueError(f"train.batch_size={batch_size} must be divisible by {ranks_name}")


def validate(cfg: Any) -> None:
    """Semantic checks Hydra's type checks cannot express; an empty ``env`` becomes the default.

    Raises:
        ValueError: Naming the offending key and the expected value (for ``env``: the registered
            tasks).
    """
    if not cfg.env:
        cfg.env = default_task_id()
    get_task(cfg.env)
    try:
        family = get_variant(cfg.model.name).policy_type
    except ValueError as error:
        raise ValueError(f"model.name: {error}") from None
    check_data_source(cfg.data.source, cfg.data.path, cfg.env)
    optional_positive = {"eval.episodes": cfg.eval.episodes, "eval.max_steps": cfg.eval.max_steps}
    for key, value in optional_positive.items():
        if value is not None and value < 1:
            raise ValueError(f"{key} must be >= 1 or null (the task's), got {value}")
    positive = {
        "train.steps": cfg.train.steps,
        "train.batch_size": cfg.train.batch_size,
        "train.log_interval": cfg.train.log_interval,
        "train.checkpoint_interval": cfg.train.checkpoint_interval,
        "eval.num_envs": cfg.eval.num_envs,
        "data.episodes": cfg.data.episodes,
        "data.workers": cfg.data.workers,
        "processes": cfg.processes,
    }
    for key, value in positive.items():
        if value < 1:
            raise ValueError(f"{key} must be >= 1, got {value}")
    non_negative = {
        "train.eval_interval": cfg.train.eval_interval,
        "optim.warmup_steps": cfg.optim.warmup_steps,
        "optim.clip_norm": cfg.optim.clip_norm,
        "optim.weight_decay": cfg.optim.weight_decay,
        "eval.during_training_episodes": cfg.eval.during_training_episodes,
        "data.max_train_episodes": cfg.data.max_train_episodes,
        "threads": cfg.threads,
    }
    for key, value in non_negative.items():
        if value < 0:
            raise ValueError(f"{key} must be >= 0, got {value}")
    if cfg.optim.schedule not in LR_SCHEDULES:
        raise ValueError(
            f"optim.schedule must be one of {list(LR_SCHEDULES)}, got {cfg.optim.schedule!r}"
        )
    if not cfg.optim.lr > 0:
        raise ValueError(f"optim.lr must be > 0, got {cfg.optim.lr}")
    if len(cfg.optim.betas) != 2 or not all(0 <= b < 1 for b in cfg.optim.betas):
        raise ValueError(f"optim.betas must be two numbers in [0, 1), got {list(cfg.optim.betas)}")
    if cfg.logger.backend not in ("csv", "tensorboard", ""):
        raise ValueError(
            f"logger.backend must be 'csv', 'tensorboard' or '', got {cfg.logger.backend!r}"
        )
    task = get_task(cfg.env)
    test_start = task.test_start_seed if cfg.eval.start_seed is None else cfg.eval.start_seed
    test_episodes = cfg.eval.episodes or task.test_episodes
    check_seed_range(test_start, test_episodes, name="eval.start_seed")
    check_seed_range(
        cfg.eval.validation_start_seed,
        cfg.eval.during_training_episodes,
        name="eval.validation_start_seed",
    )
    test = range(test_start, test_start + test_episodes)
    validation_start = cfg.eval.validation_start_seed
    validation = range(validation_start, validation_start + cfg.eval.during_training_episodes)
    if validation and test and validation.start < test.stop and test.start < validation.stop:
        raise ValueError(
            f"eval.validation_start_seed={validation_start} makes the validation seeds "
            f"{validation.start}..{validation.stop - 1} overlap the test seeds "
            f"{test.start}..{test.stop - 1}: selection must not see the test seeds"
        )
    try:
        check_collection_seed(cfg.data.collect_seed, cfg.data.episodes)
    except ValueError as error:
        raise ValueError(f"data.collect_seed: {error}") from None
    check_device(cfg.device, "device")
    check_no_other_family_settings(cfg, family)
    check_policy_settings(cfg, family)


def check_data_source(source: str, path: str, env_id: str) -> None:
    """``data.source`` must be a source of the task; ``data.path`` a dataset folder of it.

    Raises:
        ValueError: Listing the task's sources, or saying what the folder lacks or holds.
    """
    sources = dataset_sources(env_id)
    if source not in sources:
        raise ValueError(f"data.source={source!r} is not a source of {env_id}: one of {sources}")
    if not path:
        return
    if source != DataConfig.source:
        raise ValueError(
            f"data.path names the dataset itself: leave data.source at {DataConfig.source!r} "
            f"(got {source!r})"
        )
    metadata_file = Path(path).expanduser() / METADATA_FILE
    if not metadata_file.is_file():
        how = " ".join(get_task(env_id).demos.importers.values())
        raise ValueError(
            f"data.path={path!r} is not a kp: dataset folder (no {METADATA_FILE}). {how}".strip()
        )
    stored = json.loads(metadata_file.read_text()).get("env_id")
    if stored != env_id:
        raise ValueError(f"data.path={path!r} holds a dataset of {stored!r}, not of env={env_id}")


def check_no_other_family_settings(cfg: Any, family: str) -> None:
    """Refuse settings of another policy family, which the run would silently ignore.

    A BET run with ``policy.num_inference_steps=100`` or a DP-C run with ``bet.num_bins=32``
    means the user expected a change that would not happen. A setting counts as given when it
    differs from the schema's default.

    Raises:
        ValueError: Naming the settings, the variant and its family.
    """
    schema = OmegaConf.structured(OfflineConfig)
    given = [
        f"policy.{k}"
        for other, keys in FAMILY_POLICY_KEYS.items()
        if other != family
        for k in keys
        if cfg.policy[k] != schema.policy[k]
    ]
    given += [
        f"{section}.{k}"
        for other, section in FAMILY_SECTIONS.items()
        if other != family
        for k, v in cfg[section].items()
        if v != schema[section][k]
    ]
    if given:
        raise ValueError(
            f"{', '.join(given)}: not used by model.name={cfg.model.name} ({family} policy); "
            "remove them (in `kan-policy compare`, prefix an override with its variant, e.g. "
            "'dp_c:policy.num_inference_steps=100')"
        )


def check_policy_settings(cfg: Any, family: str) -> None:
    """Build the run's action codec and policy config at the task's sizes before any work.

    Raises:
        ValueError: ``policy.action_rotation`` the task's actions do not allow (e.g.
            ``rotation_6d`` without axis-angle rotations), or the family config's message,
            prefixed with the variant and its family.
    """
    # (run_setup imports this module)
    from kan_policy.agents.training.run_setup import make_action_codec, make_policy_config

    try:
        codec = make_action_codec(cfg)
    except ValueError as error:
        raise ValueError(
            f"policy.action_rotation={cfg.policy.action_rotation} for {cfg.env}: {error}"
        ) from None
    try:
        make_policy_config(cfg, get_task(cfg.env).obs_dim, codec.model_dim)
    except ValueError as error:
        raise ValueError(f"model.name={cfg.model.name} ({family} policy): {error}") from None


def check_device(device: str, name: str) -> None:
    """Raises ValueError unless ``device`` names a torch device this machine has.

    Args:
        device: E.g. ``"cpu"``, ``"cuda"``, ``"cuda:1"``, ``"mps"``.
        name: The option or config key, for the message.
    """
    try:
        parsed = torch.device(device)
    except (RuntimeError, TypeError) as error:
        raise ValueError(f"{name}={device!r} is not a torch device ({error})") from None
    if parsed.type == "cpu":
        return
    backend = getattr(torch, parsed.type, None)
    available = backend is not None and backend.is_available()
    count = backend.device_count() if available and hasattr(backend, "device_count") else 0
    if not available or (parsed.index is not None and parsed.index >= max(count, 1)):
        raise ValueError(
            f"{name}={device!r}, but this machine has no such device "
            f"({parsed.type} devices available: {count}); use {name}=cpu"
        )
