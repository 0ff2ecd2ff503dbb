"""Entry points of offline training: a variant's config (Hydra, validated) and the run itself.

Every variant of the variant table (:mod:`~kan_policy.agents.variants`) names a YAML file in
``configs/`` (shipped with the package; variants that train alike share one); all share the
schema of :mod:`~kan_policy.agents.training.config_schema`. ``recipes/<variant>_offline.py``
use :func:`hydra_main`; ``kan-policy train`` and the comparison use :func:`compose_config`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import hydra
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from kan_policy.agents.training.config_schema import (
    apply_task_defaults,
    config_file_keys,
    register_schema,
)
from kan_policy.agents.training.data_parallel import run_data_parallel
from kan_policy.agents.training.offline_run import run
from kan_policy.agents.variants import get_variant

#: The training config files named by the variant table (``Variant.config``).
CONFIG_DIR = Path(__file__).resolve().parent / "configs"


def compose_config(variant: str, overrides: Sequence[str] = ()) -> DictConfig:
    """The config of ``variant`` with Hydra ``key=value`` overrides (unknown keys are errors).

    The variant's config file (:attr:`Variant.config`) with ``model.name`` set to ``variant``,
    then the task's own training defaults (:func:`apply_task_defaults`) for the keys that file
    does not set.

    Raises:
        ValueError: ``variant`` is not in the variant table (the message lists the variants).
    """
    entry = get_variant(variant)
    register_schema()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name=entry.config, overrides=[f"model.name={entry.name}", *overrides])
    apply_task_defaults(cfg, overrides, config_file_keys(CONFIG_DIR / f"{entry.config}.yaml"))
    return cfg


def train(cfg: DictConfig) -> dict | None:
    """Run a config: in this process, or on ``cfg.processes`` data-parallel ranks it starts.

    Returns:
        The final summary (rank 0 of a run in this process), else None.
    """
    if cfg.processes > 1 and "WORLD_SIZE" not in os.environ:  # not already under torchrun
        run_data_parallel(run, cfg, cfg.processes)
        return None
    return run(cfg)


def hydra_main(config_name: str) -> Callable[[], None]:
    """The ``main`` of a recipe whose config is ``configs/<config_name>.yaml``."""
    register_schema()

    @hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name=config_name)
    def main(cfg: DictConfig) -> None:
        pinned = config_file_keys(CONFIG_DIR / f"{config_name}.yaml")
        apply_task_defaults(cfg, HydraConfig.get().overrides.task, pinned)
        train(cfg)

    return main
