"""Parallel, resumable, deterministic collection of successful demonstration episodes.

Seeding rule: attempt ``k`` (k = 0, 1, 2, ...) of a collection with seed ``s`` resets the env with
``s * 1_000_000 + k`` and builds its policy with the same number, so every attempt is a pure
function of ``(s, k)``. The dataset is the first ``N`` successful attempts in attempt order, which
makes it identical for any worker count and across interruptions.

Resumability: each finished attempt (success or failure) is written atomically (temporary file +
``os.replace``) to ``ROOT/<name>.staging/attempt_<k>.npz``. A rerun reuses those files and the
episodes of an existing dataset collected with the same settings (so "collect 2, then ask for 4"
runs only the missing attempts). Consolidation writes the dataset atomically
(:func:`~kan_policy.envs.demo_dataset.write_dataset`) and then deletes the staging folder.
An interruption can therefore leave only complete attempt files, never a half-written dataset.

This module imports neither torch nor tensordict at import time, so spawned workers start fast.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing
import os
import shlex
import shutil
import signal
import sys
import threading
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from kan_policy.envs.dataset_catalog import (
    EXPERT_SOURCE,
    dataset_name,
    default_dataset_root,
    scripted_sources,
)
from kan_policy.envs.seeding import SEED_LIMIT, check_seed_range
from kan_policy.envs.task_registry import TaskSpec, flatten_observation, get_task, resolve

EPISODE_SEED_STRIDE = 1_000_000
STAGING_SUFFIX = ".staging"
_CONFIG_FILE = "config.json"


class DemoPolicy(Protocol):
    """A policy that records demonstrations: reset once per episode, then act every step."""

    def reset(self, env: gym.Env) -> None:
        """Prepare for a new episode; ``env`` has just been reset."""

    def act(self, obs: np.ndarray, env: gym.Env) -> np.ndarray:
        """Return the action ``(action_dim,)`` for ``obs``; may read ``env.unwrapped``."""


@dataclass(frozen=True)
class PolicySpec:
    """How to build the demonstrating policy, and what to call it in the metadata.

    Attributes:
        factory: Picklable callable ``factory(seed) -> DemoPolicy`` (a class works).
        name: Name stored in ``metadata.json`` (e.g. the expert's class name).
        version: Version string stored in ``metadata.json``; part of the resume identity.
    """

    factory: Callable[[int], DemoPolicy]
    name: str
    version: str


@dataclass(frozen=True)
class _CollectionConfig:
    env_id: str
    task: TaskSpec
    seed: int
    policy: PolicySpec
    max_steps: int | None
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    source: str = EXPERT_SOURCE

    def identity(self) -> dict[str, Any]:
        """JSON-able settings that must match for existing attempts to be reused.

        The source is not part of it: the policy's name and version tell the sources' experts
        apart, and datasets collected before sources existed keep their identity.
        """
        return {
            "env_id": self.env_id,
            "seed": self.seed,
            "policy": self.policy.name,
            "policy_version": self.policy.version,
            "max_steps": self.max_steps,
            "env_kwargs": dict(self.env_kwargs),
        }


@dataclass(frozen=True)
class _Attempt:
    index: int
    success: bool
    columns: dict[str, np.ndarray] | None  # None for failures and for not-yet-loaded files


def attempt_seed(seed: int, attempt: int) -> int:
    """Reset seed of attempt ``attempt`` in a collection with seed ``seed`` (see module doc)."""
    return seed * EPISODE_SEED_STRIDE + attempt


def default_max_attempts(n_episodes: int) -> int:
    """Attempts a collection of ``n_episodes`` successes makes before giving up."""
    return 10 * n_episodes + 100


def check_collection_seed(seed: int, n_episodes: int, max_attempts: int | None = None) -> None:
    """Raises ValueError unless every reset seed the collection may use is a valid env seed.

    Args:
        seed: Collection seed.
        n_episodes: Successful episodes wanted.
        max_attempts: Attempt limit; default :func:`default_max_attempts`.
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    attempts = max_attempts if max_attempts is not None else default_max_attempts(n_episodes)
    largest = (SEED_LIMIT - attempts) // EPISODE_SEED_STRIDE
    name = (
        f"collection seed {seed} (attempt k resets with seed * {EPISODE_SEED_STRIDE} + k, "
        f"up to {attempts} attempts; the largest valid collection seed is {largest})"
    )
    check_seed_range(attempt_seed(seed, 0), attempts, name=name)


def check_scripted_source(env_id: str, source: str) -> None:
    """Raises ValueError unless ``source`` is one of the task's scripted sources.

    The message lists them (and says how to import an importer's source).
    """
    sources = scripted_sources(env_id)
    if source in sources:
        return
    importers = get_task(env_id).demos.importers
    how = f" ({source!r} is imported: {importers[source]})" if source in importers else ""
    raise ValueError(f"a collection's source for {env_id} is one of {sources}, not {source!r}{how}")


def expert_policy_spec(env_id: str, source: str = EXPERT_SOURCE) -> PolicySpec:
    """The scripted expert the task of ``env_id`` declares for ``source``.

    Args:
        env_id: A registered task id.
        source: ``"expert"`` (``DemoSource.expert``) or a name of ``DemoSource.scripted``.

    Returns:
        A :class:`PolicySpec` of the expert (named after it, with its ``VERSION``).

    Raises:
        ValueError: An unregistered ``env_id``, a source that is not scripted, or a task without
            a default scripted expert.
    """
    check_scripted_source(env_id, source)
    task = get_task(env_id)
    if source != EXPERT_SOURCE:
        target = task.demos.scripted[source]
    elif task.demos.expert is None:
        raise ValueError(f"task {task.env_id!r} has no scripted expert; pass policy=")
    else:
        target = task.demos.expert
    expert = resolve(target)
    return PolicySpec(expert, getattr(expert, "__name__", type(expert).__name__), expert.VERSION)


def default_collection_identity(
    env_id: str, seed: int, source: str = EXPERT_SOURCE
) -> dict[str, Any]:
    """The ``collection`` settings `collect_demos` records when only its seed is given.

    A dataset whose recorded settings differ was made by another expert version or in another
    collection env (e.g. before the task's ``demos.env_kwargs`` changed).
    """
    task = get_task(env_id)
    policy = expert_policy_spec(env_id, source)
    env_kwargs = dict(task.demos.env_kwargs)
    return _CollectionConfig(env_id, task, seed, policy, None, env_kwargs, source).identity()


def collect_demos_command(
    env_id: str,
    episodes: int | None,
    seed: int | None,
    root: str | os.PathLike | None = None,
    source: str = EXPERT_SOURCE,
) -> str:
    """The shell command that collects a dataset (``kan-policy collect``; None: its default)."""
    command = f"kan-policy collect --env {env_id}"
    for option, value in (("episodes", episodes), ("seed", seed)):
        command += f" --{option} {value}" if value is not None else ""
    if source != EXPERT_SOURCE:
        command += f" --source {source}"
    if root is not None:
        command += f" --out {shlex.quote(str(root))}"
    return command


def run_episode(
    env: gym.Env, policy: DemoPolicy, reset_seed: int, task: TaskSpec | None = None
) -> tuple[bool, dict[str, np.ndarray]]:
    """Roll out one episode and record it in the dataset's per-episode columns.

    The env's ``info`` must carry the task's ``state_keys`` after reset and its
    ``demo_info_keys`` after every step.

    Args:
        env: A Gymnasium env with a time limit (the episode must end).
        policy: The acting policy (it sees the env's own observation, e.g. a dict).
        reset_seed: Seed for ``env.reset``.
        task: The task; default: the registered task of ``env.spec.id``.

    Returns:
        ``(success, columns)``: success is termination with the task's outcome a success;
        columns maps every episode column of the task's
        :class:`~kan_policy.envs.demo_dataset.DatasetLayout` to a ``(T, ...)`` array.
    """
    task = task if task is not None else get_task(env.spec.id)
    obs, info = env.reset(seed=reset_seed)
    policy.reset(env)
    rows: dict[str, list] = {}
    infos: dict[str, list] = {f.key: [] for f in task.info_fields}
    terminated = truncated = False
    while not (terminated or truncated):
        action = np.asarray(policy.act(obs, env), dtype=np.float32)
        state = [np.ravel(info[k]) for k in task.state_keys]
        next_obs, reward, terminated, truncated, info = env.step(action)
        step = {
            "observation": flatten_observation(task, obs),
            "action": action,
            "state": np.concatenate(state or [np.empty(0)]).astype(np.float64),
            "next.observation": flatten_observation(task, next_obs),
            "next.reward": [reward],
            "next.terminated": [terminated],
            "next.truncated": [truncated],
            **{f"next.{k}": info[k] for k in task.demo_info_keys},
        }
        for key, value in step.items():
            rows.setdefault(key, []).append(np.asarray(value))
        for key, values in infos.items():
            values.append(np.asarray(info[key]))
        obs = next_obs
    outcome = task.episode_outcome({k: np.stack(v) for k, v in infos.items()})
    return bool(terminated and outcome.success), {k: np.stack(v) for k, v in rows.items()}


def collect_demos(
    env_id: str,
    n_episodes: int,
    *,
    seed: int = 0,
    source: str = EXPERT_SOURCE,
    root: str | os.PathLike | None = None,
    name: str | None = None,
    workers: int = 2,
    policy: PolicySpec | None = None,
    max_steps: int | None = None,
    max_attempts: int | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Collect ``n_episodes`` successful episodes into ``ROOT/<name>`` (resumable; see module doc).

    Args:
        env_id: A registered task id (``"module:id"`` imports ``module`` first).
        n_episodes: Successful episodes wanted (>= 1).
        seed: Collection seed (>= 0); attempt ``k`` uses reset seed ``seed * 1_000_000 + k``,
            which must stay below 2**32 (see :func:`check_collection_seed`).
        source: A scripted source of the task (``"expert"``, or e.g. robomimic's ``"mh"``): the
            dataset's ``source`` and, without ``policy``, whose expert collects.
        root: Dataset root; default :func:`~kan_policy.envs.dataset_catalog.default_dataset_root`.
        name: Dataset name; default ``dataset_name(env_id, source)``.
        workers: Worker processes (>= 1); 1 runs in this process.
        policy: The demonstrating policy; default :func:`expert_policy_spec` of ``env_id`` and
            ``source``.
        max_steps: Episode step limit; None keeps the task's ``max_episode_steps``.
        max_attempts: Give up after this many attempts; default :func:`default_max_attempts`.
        env_kwargs: Extra ``gym.make`` keyword arguments (over the task's
            ``demos.env_kwargs``).
        overwrite: Discard an existing dataset or staging folder made with other settings
            instead of raising.
        progress: Show a tqdm progress bar of successful episodes.

    Returns:
        The dataset directory.

    Raises:
        ValueError: Bad arguments, or existing data collected with other settings and
            ``overwrite`` is False.
        RuntimeError: ``max_attempts`` attempts yielded fewer than ``n_episodes`` successes.
    """
    checks = (("n_episodes", n_episodes, 1), ("workers", workers, 1))
    for arg, value, low in checks:
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{arg} must be an int >= {low}, got {value!r}")
    if max_steps is not None and (not isinstance(max_steps, int) or max_steps < 1):
        raise ValueError(f"max_steps must be None or an int >= 1, got {max_steps!r}")
    check_collection_seed(seed, n_episodes, max_attempts)
    task = get_task(env_id)
    check_scripted_source(env_id, source)
    config = _CollectionConfig(
        env_id=env_id,
        task=task,
        seed=seed,
        policy=policy if policy is not None else expert_policy_spec(env_id, source),
        max_steps=max_steps,
        env_kwargs={**task.demos.env_kwargs, **(env_kwargs or {})},
        source=source,
    )
    root = Path(root) if root is not None else default_dataset_root()
    name = name if name is not None else dataset_name(env_id, source)
    dest, staging = root / name, root / f"{name}{STAGING_SUFFIX}"
    max_attempts = max_attempts if max_attempts is not None else default_max_attempts(n_episodes)

    attempts = {} if overwrite else _attempts_from_dataset(dest, config)
    attempts.update(_open_staging(staging, config, overwrite))
    prefix = _determined_prefix(attempts, n_episodes)
    if prefix is None:
        _run_attempts(config, attempts, n_episodes, staging, workers, max_attempts, progress, name)
        prefix = _determined_prefix(attempts, n_episodes)
        assert prefix is not None
    chosen = [attempts[k] for k in range(prefix + 1)]
    dataset_is_answer = (
        all(a.columns is not None for a in chosen if a.success)
        and len([a for a in attempts.values() if a.columns is not None]) == n_episodes
    )
    if dataset_is_answer:
        shutil.rmtree(staging, ignore_errors=True)
    else:
        _consolidate(config, chosen, staging, dest)
    return dest


def _determined_prefix(attempts: Mapping[int, _Attempt], n_episodes: int) -> int | None:
    """Index of the n-th success if all attempts before it are known, else None."""
    successes, k = 0, 0
    while k in attempts:
        successes += attempts[k].success
        if successes == n_episodes:
            return k
        k += 1
    return None


def _run_attempts(
    config: _CollectionConfig,
    attempts: dict[int, _Attempt],
    n_episodes: int,
    staging: Path,
    workers: int,
    max_attempts: int,
    progress: bool,
    name: str,
) -> None:
    executor: cf.Executor
    if workers == 1:
        executor = _InlineExecutor()
    else:
        executor = cf.ProcessPoolExecutor(
            workers, mp_context=multiprocessing.get_context("spawn"), initializer=_ignore_sigint
        )
    done_successes = sum(a.success for a in attempts.values())
    bar = tqdm(
        total=n_episodes, initial=min(done_successes, n_episodes), desc=name, disable=not progress
    )
    pending: dict[cf.Future, int] = {}
    next_index = 0
    try:
        while _determined_prefix(attempts, n_episodes) is None:
            while len(pending) < workers:
                while next_index in attempts:
                    next_index += 1
                known = sum(a.success for k, a in attempts.items() if k < next_index)
                if known + len(pending) >= n_episodes:
                    break
                if next_index >= max_attempts:
                    if not pending:
                        raise RuntimeError(
                            f"only {known} of {n_episodes} requested episodes succeeded in "
                            f"{max_attempts} attempts of {config.env_id}"
                        )
                    break
                future = executor.submit(_run_attempt, config, next_index, staging)
                pending[future] = next_index
                next_index += 1
            finished, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            for future in finished:
                index = pending.pop(future)
                success = future.result()
                attempts[index] = _Attempt(index, success, None)
                if success and bar.n < n_episodes:
                    bar.update(1)
    except BaseException:
        if isinstance(executor, cf.ProcessPoolExecutor):
            print(
                f"\ninterrupted: finishing {len(pending)} running episode(s); rerun the same "
                "command to resume",
                file=sys.stderr,
            )
        raise
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
        bar.close()
        _remove_temporary_files(staging)


def _run_attempt(config: _CollectionConfig, index: int, staging: Path) -> bool:
    """Worker: run attempt ``index`` and write its staging file; returns success."""
    reset_seed = attempt_seed(config.seed, index)
    # One env per attempt: Gymnasium's passive checker would warn on every attempt whose reset
    # draw puts a keypoint past a wall (documented env behaviour), drowning the progress bar.
    make_kwargs = {"disable_env_checker": True, **config.env_kwargs}
    if config.max_steps is not None:
        make_kwargs["max_episode_steps"] = config.max_steps
    env = gym.make(config.env_id, **make_kwargs)
    try:
        success, columns = run_episode(
            env, config.policy.factory(reset_seed), reset_seed, config.task
        )
    finally:
        env.close()
    arrays = columns if success else {}
    _atomic_savez(staging / _attempt_file_name(index), success=np.bool_(success), **arrays)
    return success


def _attempt_file_name(index: int) -> str:
    return f"attempt_{index:07d}.npz"


def _atomic_savez(file: Path, **arrays: np.ndarray) -> None:
    tmp = file.with_name(f"{file.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as handle:
        np.savez(handle, **arrays)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, file)


def _atomic_write_text(file: Path, text: str) -> None:
    tmp = file.with_name(f"{file.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, file)


def _remove_temporary_files(staging: Path) -> None:
    if staging.is_dir():
        for tmp in staging.glob("*.tmp-*"):
            tmp.unlink(missing_ok=True)


def _open_staging(staging: Path, config: _CollectionConfig, overwrite: bool) -> dict[int, _Attempt]:
    """Create or reopen the staging folder; returns the attempts it already holds."""
    config_file = staging / _CONFIG_FILE
    if staging.is_dir() and config_file.is_file():
        stored = json.loads(config_file.read_text())
        if stored != config.identity():
            if not overwrite:
                raise ValueError(
                    f"staging folder {staging} belongs to a collection with settings {stored}, "
                    f"not {config.identity()}; delete it or pass overwrite=True (--overwrite)"
                )
            shutil.rmtree(staging)
    elif staging.is_dir():
        shutil.rmtree(staging)  # created but never configured: holds nothing usable
    staging.mkdir(parents=True, exist_ok=True)
    _remove_temporary_files(staging)
    if not config_file.is_file():
        _atomic_write_text(config_file, json.dumps(config.identity()))
    attempts = {}
    for file in sorted(staging.glob("attempt_*.npz")):
        index = int(file.stem.removeprefix("attempt_"))
        try:
            with np.load(file) as data:
                attempts[index] = _Attempt(index, bool(data["success"]), None)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile):
            file.unlink()  # unreadable (e.g. disk error): the attempt simply runs again
    return attempts


def _attempts_from_dataset(dest: Path, config: _CollectionConfig) -> dict[int, _Attempt]:
    """Attempts recorded in an existing dataset collected with the same settings."""
    if not dest.is_dir():
        return {}
    from kan_policy.envs.demo_dataset import DatasetLayout, read_dataset  # torch: not in workers

    rows, metadata = read_dataset(dest)
    layout = DatasetLayout.from_metadata(metadata, dest)
    if metadata.get("collection") != config.identity():
        raise ValueError(
            f"dataset {dest} was made with settings {metadata.get('collection')}, not "
            f"{config.identity()}; pass overwrite=True (--overwrite) or another root (--out)"
        )
    base = config.seed * EPISODE_SEED_STRIDE
    attempts = {s - base: _Attempt(s - base, False, None) for s in metadata["seeds_attempted"]}
    starts = np.cumsum([0, *metadata["episode_lengths"]])
    flat = rows.flatten_keys(".")
    for episode, reset_seed in enumerate(metadata["episode_seeds"]):
        segment = slice(int(starts[episode]), int(starts[episode + 1]))
        columns = {k: flat[k][segment].numpy().copy() for k in layout.episode_columns()}
        attempts[reset_seed - base] = _Attempt(reset_seed - base, True, columns)
    return attempts


def _consolidate(
    config: _CollectionConfig, prefix: list[_Attempt], staging: Path, dest: Path
) -> None:
    from kan_policy.envs.demo_dataset import DatasetLayout, concat_episodes, write_dataset

    layout = DatasetLayout.of_task(config.task)

    episodes = []
    for attempt in prefix:
        if not attempt.success:
            continue
        if attempt.columns is not None:
            episodes.append(attempt.columns)
        else:
            with np.load(staging / _attempt_file_name(attempt.index)) as data:
                episodes.append({k: data[k] for k in layout.episode_columns()})
    seeds = [attempt_seed(config.seed, a.index) for a in prefix]
    metadata = {
        "env_id": config.env_id,
        "source": config.source,
        "expert": config.policy.name,
        "expert_version": config.policy.version,
        "seed": config.seed,
        "seed_rule": f"reset seed = seed * {EPISODE_SEED_STRIDE} + attempt index",
        "collection": config.identity(),
        "episodes_attempted": len(prefix),
        "episodes_succeeded": len(episodes),
        "seeds_attempted": seeds,
        "episode_seeds": [s for s, a in zip(seeds, prefix) if a.success],
    }
    write_dataset(concat_episodes(episodes, layout), metadata, dest)
    shutil.rmtree(staging, ignore_errors=True)


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group; workers finish their episode and the parent
    # shuts the pool down, so no attempt is lost mid-way.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _InlineExecutor(cf.Executor):
    """Runs submitted calls at once in this process (``workers=1``), Ctrl-C between calls.

    A ``KeyboardInterrupt`` raised inside pymunk's collision callback is printed and swallowed
    by cffi ("Exception ignored from cffi callback"), so the collection would run on. While a
    call runs (in the main thread), the first SIGINT is only recorded and raised after it; a
    second one interrupts at once.
    """

    def submit(self, fn, /, *args, **kwargs):
        future: cf.Future = cf.Future()
        requested = []
        in_main_thread = threading.current_thread() is threading.main_thread()
        previous = signal.getsignal(signal.SIGINT) if in_main_thread else None

        def defer(signum: int, frame: Any) -> None:
            requested.append(signum)
            signal.signal(signal.SIGINT, previous)

        if in_main_thread:
            signal.signal(signal.SIGINT, defer)
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as err:
            future.set_exception(err)
        finally:
            if in_main_thread:
                signal.signal(signal.SIGINT, previous)
        if requested:
            raise KeyboardInterrupt
        return future
