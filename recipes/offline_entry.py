"""Hydra entry point shared by the ``*_offline.py`` recipes (one schema, one config file each)."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import hydra
from config_schema import register_schema
from data_parallel_launch import run_data_parallel
from offline_recipe import run
from omegaconf import DictConfig


def hydra_main(config_name: str) -> Callable[[], None]:
    """The ``main`` of a recipe whose config is ``recipes/configs/<config_name>.yaml``."""
    register_schema()

    # Absolute: Hydra resolves a relative path against this module only when it is __main__,
    # and looks for a ``configs`` package otherwise.
    config_dir = str(Path(__file__).resolve().parent / "configs")

    @hydra.main(version_base="1.3", config_path=config_dir, config_name=config_name)
    def main(cfg: DictConfig) -> None:
        if cfg.processes > 1 and "WORLD_SIZE" not in os.environ:  # not already under torchrun
            run_data_parallel(run, cfg, cfg.processes)
        else:
            run(cfg)

    return main
