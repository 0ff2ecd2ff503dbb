"""kan_policy.envs: the suite's Gymnasium environments, their task registry and TorchRL factory.

Importing this package registers the built-in tasks (one sub-package per env family, e.g.
``envs/pusht/``) in the task registry and their ids with Gymnasium. Registration is lazy (entry
points are strings), so no simulator is imported here; ``gym.make("kan_policy.envs:<id>")``
works in a fresh interpreter. `make_env` (TorchRL) is imported on first access.
"""

from __future__ import annotations

from typing import Any

from kan_policy.envs import kitchen, pusht, rm65, robomimic  # noqa: F401  (register their tasks)
from kan_policy.envs.dataset_catalog import register_kp_datasets
from kan_policy.envs.task_registry import (
    TaskSpec,
    default_task_id,
    get_task,
    register_task,
    registered_tasks,
)

# `load_dataset("kp:<name>")`; deferred until torchrl's dataset registry is imported.
register_kp_datasets()

__all__ = [
    "TaskSpec",
    "default_task_id",
    "get_task",
    "make_env",
    "register_task",
    "registered_tasks",
]


def __getattr__(name: str) -> Any:
    # torchrl is heavy; import the factory only when it is asked for.
    if name == "make_env":
        from kan_policy.envs.torchrl_env import make_env

        return make_env
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
