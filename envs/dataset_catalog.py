"""Where demonstration datasets live, what they are called, and how TorchRL finds them.

This module is deliberately light (standard library only): ``kan_policy.envs`` imports it at package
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

DATA_ROOT_ENV_VAR = "KAN_POLICY_DATA_ROOT"
DATASET_PREFIX = "kp"
DATASET_SOURCES = ("expert", "human")

# env id -> dataset base name; a dataset is "<base>_<source>", e.g. "pusht_expert".
_ENV_BASE_NAMES = {"KP/PushT-v0": "pusht", "KP/PushTKeypoints-v0": "pusht_keypoints"}
_FACTORY_SPEC = "kan_policy.envs.demo_dataset:KPDemoExperienceReplay"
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


def dataset_name(env_id: str, source: str = "expert") -> str:
    """Dataset name for an environment id and a data source.

    Args:
        env_id: A registered project env id, e.g. ``"KP/PushT-v0"``.
        source: ``"expert"`` (scripted demos from ``collect_demos``) or ``"human"`` (imported
            Diffusion Policy demos).

    Returns:
        The name, e.g. ``"pusht_expert"``; ``load_dataset("kp:<name>")`` loads it.

    Raises:
        ValueError: Unknown ``env_id`` or ``source``.
    """
    if env_id not in _ENV_BASE_NAMES:
        raise ValueError(f"env_id must be one of {sorted(_ENV_BASE_NAMES)}, got {env_id!r}")
    if source not in DATASET_SOURCES:
        raise ValueError(f"source must be one of {DATASET_SOURCES}, got {source!r}")
    return f"{_ENV_BASE_NAMES[env_id]}_{source}"


def parse_dataset_name(name: str) -> tuple[str, str]:
    """Inverse of :func:`dataset_name`.

    Args:
        name: A dataset name such as ``"pusht_keypoints_expert"``.

    Returns:
        ``(env_id, source)``.

    Raises:
        ValueError: ``name`` is not a name :func:`dataset_name` produces.
    """
    for env_id in _ENV_BASE_NAMES:
        for source in DATASET_SOURCES:
            if dataset_name(env_id, source) == name:
                return env_id, source
    known = [dataset_name(e, s) for e in _ENV_BASE_NAMES for s in DATASET_SOURCES]
    raise ValueError(f"dataset name must be one of {known}, got {name!r}")


def register_kp_datasets() -> None:
    """Register the ``"kp"`` prefix with TorchRL's ``load_dataset`` without importing torchrl.

    If torchrl's dataset registry is already imported, this registers at once; otherwise it
    installs a one-shot import hook that registers right after that module first executes. The
    factory is the lazy string ``"kan_policy.envs.demo_dataset:KPDemoExperienceReplay"``. Safe to
    call repeatedly.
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
