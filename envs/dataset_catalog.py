"""Where demonstration datasets live, what they are called, and how TorchRL finds them.

This module is deliberately light (no torch): ``kan_policy.envs`` imports it at package
import time to register the ``"kp"`` prefix with :func:`torchrl.data.datasets.load_dataset`, and
importing torchrl there would cost ~5 s. Registration therefore waits until torchrl's dataset
registry module is imported by someone else (see :func:`register_kp_datasets`).
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

from kan_policy.envs.task_registry import EXPERT_SOURCE, get_task, registered_tasks

DATA_ROOT_ENV_VAR = "KAN_POLICY_DATA_ROOT"
DATASET_PREFIX = "kp"
_FACTORY_SPEC = "kan_policy.envs.demo_replay_buffer:KPDemoExperienceReplay"
_TORCHRL_REGISTRY_MODULE = "torchrl.data.datasets.utils"


def default_dataset_root() -> Path:
    """Directory that holds one sub-folder per dataset.

    Returns:
        ``$KAN_POLICY_DATA_ROOT`` if set, else ``~/.cache/kan_policy/datasets``.
    """
    env_root = os.environ.get(DATA_ROOT_ENV_VAR)
    if env_root:
        return Path(env_root).expanduser()
    return Path("~/.cache/kan_policy/datasets").expanduser()


def scripted_sources(env_id: str) -> tuple[str, ...]:
    """The sources ``collect_demos`` writes: ``"expert"`` and the task's other scripted ones.

    ``"expert"`` is listed for every task (``collect_demos`` takes any policy); the rest are
    :attr:`DemoSource.scripted`'s names (e.g. robomimic's ``"mh"``).
    """
    return (EXPERT_SOURCE, *get_task(env_id).demos.scripted)


def dataset_sources(env_id: str) -> tuple[str, ...]:
    """The data sources of a task: its scripted sources, then the names of its importers."""
    return (*scripted_sources(env_id), *get_task(env_id).demos.importers)


def dataset_name(env_id: str, source: str = EXPERT_SOURCE) -> str:
    """Dataset name for a registered task and a data source.

    Args:
        env_id: A registered task id.
        source: ``"expert"`` (the default scripted expert's demos), another of the task's
            scripted sources (e.g. ``"mh"``) or one of its importers (e.g. ``"human"``).

    Returns:
        ``"<task dataset_name>_<source>"``; ``load_dataset("kp:<name>")`` loads it.

    Raises:
        ValueError: Unknown ``env_id`` or ``source``.
    """
    sources = dataset_sources(env_id)
    if source not in sources:
        raise ValueError(f"source of {env_id} must be one of {sources}, got {source!r}")
    return f"{get_task(env_id).dataset_name}_{source}"


def parse_dataset_name(name: str) -> tuple[str, str]:
    """Inverse of :func:`dataset_name`.

    Args:
        name: A dataset name such as ``"<task dataset_name>_expert"``.

    Returns:
        ``(env_id, source)``.

    Raises:
        ValueError: ``name`` is not a name :func:`dataset_name` produces.
    """
    known = {dataset_name(e, s): (e, s) for e in registered_tasks() for s in dataset_sources(e)}
    if name in known:
        return known[name]
    raise ValueError(f"dataset name must be one of {sorted(known)}, got {name!r}")


def register_kp_datasets() -> None:
    """Register the ``"kp"`` prefix with TorchRL's ``load_dataset`` without importing torchrl.

    If torchrl's dataset registry is already imported, this registers at once; otherwise it
    installs a one-shot import hook that registers right after that module first executes. The
    factory is the lazy string ``"kan_policy.envs.demo_replay_buffer:KPDemoExperienceReplay"``.
    Safe to call repeatedly.
    """
    registry = sys.modules.get(_TORCHRL_REGISTRY_MODULE)
    if registry is not None:
        _register_into(registry)
    elif not any(isinstance(finder, _RegisterAfterImport) for finder in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterImport())


def _register_into(registry: ModuleType) -> None:
    registry.register_dataset(DATASET_PREFIX, _FACTORY_SPEC, replace=True)


class _RegisterAfterImport(importlib.abc.MetaPathFinder):
    """Finds torchrl's registry module through the normal finders, then registers after exec."""

    def find_spec(self, fullname, path, target=None):
        if fullname != _TORCHRL_REGISTRY_MODULE:
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is not None and spec.loader is not None:
            spec.loader = _RegisteringLoader(spec.loader)
        return spec


class _RegisteringLoader(importlib.abc.Loader):
    def __init__(self, inner: importlib.abc.Loader):
        self._inner = inner

    def __getattr__(self, name: str):
        # get_source/get_code etc. keep working for inspect and tracebacks.
        return getattr(self._inner, name)

    def create_module(self, spec):
        return self._inner.create_module(spec)

    def exec_module(self, module):
        self._inner.exec_module(module)
        _register_into(module)
