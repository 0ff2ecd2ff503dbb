"""Batched evaluation rollouts of a chunked policy in a task's TorchRL envs, one record per episode.

Episodes run in rounds of ``num_envs`` envs stepped together (one batched policy call per
chunk). Each env plays exactly one episode: TorchRL's ``rollout(break_when_all_done=True)``
stops stepping an env once it is done (success terminates, the step cap truncates) and the
first ``done`` marks the episode's end. The env factory owns seeding: env ``i`` of a round
starting at ``first_seed`` must start from ``reset(seed=first_seed + i)``. The task says how an
episode's outcome is read from the recorded ``info`` entries and which of them holds the
end-effector positions of the trajectory metrics: ``(2|3,)`` per step for one end effector, or
``(E, 2|3)`` for E of them (e.g. two arms), whose record holds each path's metrics and, as its
curvature and DSJ, their mean over the paths (``records``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torchrl.envs import EnvBase
from tqdm.auto import tqdm

from kan_policy.agents.chunked_actor import make_chunked_policy
from kan_policy.agents.chunked_policy import ChunkedPolicy
from kan_policy.agents.evaluation.records import EpisodeRecord, build_task_episode_record
from kan_policy.envs.task_registry import TaskSpec

#: ``make_env(first_seed, num_envs, render) -> batched TorchRL env`` with an ``obs_history`` key.
EnvFactory = Callable[[int, int, bool], EnvBase]


@dataclass(frozen=True)
class EpisodeLabels:
    """Provenance written into every record (which checkpoint, which run, which task).

    ``task`` empty: the evaluated task's env id.
    """

    checkpoint_id: str = "live"
    checkpoint_step: int = 0
    training_seed: int = 0
    variant: str = "policy"
    task: str = ""


class InferenceTimer:
    """Wall-clock time of every forward call of a module (forward pre/post hooks).

    Args:
        module: The module to time.
    """

    def __init__(self, module: nn.Module) -> None:
        self.durations_ms: list[float] = []
        self._start = 0.0
        self._handles = [
            module.register_forward_pre_hook(self._pre),
            module.register_forward_hook(self._post),
        ]

    def _pre(self, module: nn.Module, args: tuple) -> None:
        self._start = time.perf_counter()

    def _post(self, module: nn.Module, args: tuple, output: object) -> None:
        self.durations_ms.append((time.perf_counter() - self._start) * 1e3)

    def median_ms(self) -> float:
        """Median call duration so far, ms (NaN before the first call).

        The median, not the mean: the first calls include one-off ``torch.compile`` work.
        """
        return float(np.median(self.durations_ms)) if self.durations_ms else float("nan")

    def remove(self) -> None:
        """Detach the hooks."""
        for handle in self._handles:
            handle.remove()


def _close_keeping_threads(env: EnvBase) -> None:
    """``env.close()`` without its side effect on torch's intra-op thread count.

    Closing a TorchRL batched env sets the process's threads (up to their number when torchrl
    was imported: the ``ParallelEnv`` thread accounting of pytorch/rl#1848, applied to a
    ``SerialEnv`` too, which never lowered them). That undid ``threads=1``
    after the first evaluation round: with two such processes on 2 cores, later rounds ran ~4x
    slower and training after an in-training evaluation ran oversubscribed.
    """
    threads = torch.get_num_threads()
    try:
        env.close()
    finally:
        torch.set_num_threads(threads)


def _first_done_index(done: torch.Tensor) -> np.ndarray:
    """Index of the first ``True`` along time for each env ``(n, T) -> (n,)`` (T-1 if none)."""
    done = done.cpu().numpy()
    last = done.shape[1] - 1
    return np.where(done.any(axis=1), done.argmax(axis=1), last)


def evaluate_policy(
    policy: ChunkedPolicy,
    make_env: EnvFactory,
    *,
    task: TaskSpec,
    start_seed: int,
    episodes: int,
    num_envs: int,
    max_steps: int,
    labels: EpisodeLabels | None = None,
    sampling_seed: int | None = 0,
    skip_seeds: Sequence[int] = (),
    on_round: Callable[[list[EpisodeRecord]], None] | None = None,
    video_episodes: int = 0,
    progress: bool = True,
) -> tuple[list[EpisodeRecord], dict[int, np.ndarray]]:
    """Roll out ``episodes`` episodes with seeds ``start_seed, start_seed + 1, ...``.

    Args:
        policy: The policy (evaluated in ``eval`` mode, chunks executed open loop).
        make_env: Factory of batched envs of ``task`` (see :data:`EnvFactory`).
        task: The task: outcome rule, end-effector key, control period and metric settings.
        start_seed: Seed of the first episode (e.g. ``task.test_start_seed``).
        episodes: Number of episodes.
        num_envs: Envs per round (the policy's batch size).
        max_steps: Step cap of an episode (e.g. ``task.max_episode_steps``).
        labels: Provenance of the records.
        sampling_seed: Seed of the policy's sampling noise (``None``: global RNG); each round
            reseeds from it and its first episode seed, so a resumed evaluation draws the
            same noise as an uninterrupted one.
        skip_seeds: Seeds already evaluated (an interrupted evaluation resumes without them).
        on_round: Called with the records of each finished round (e.g. to save them at once).
        video_episodes: Render and return the frames of the first N episodes.
        progress: Show a progress bar with the running success rate.

    Returns:
        ``(records sorted by seed, {seed: frames (T, H, W, 3) uint8})``.
    """
    if episodes < 1 or num_envs < 1 or max_steps < 1:
        raise ValueError(
            f"episodes, num_envs and max_steps must be >= 1, got {episodes}, {num_envs}, "
            f"{max_steps}"
        )
    labels = labels or EpisodeLabels()
    skip = set(skip_seeds)
    seeds = [s for s in range(start_seed, start_seed + episodes) if s not in skip]
    records: list[EpisodeRecord] = []
    videos: dict[int, np.ndarray] = {}
    video_seeds = set(range(start_seed, start_seed + video_episodes))
    policy.eval()
    timer = InferenceTimer(policy)
    bar = tqdm(total=len(seeds), desc="eval", disable=not progress, leave=False)
    try:
        for round_seeds in _contiguous_rounds(seeds, num_envs):
            render = bool(video_seeds.intersection(round_seeds))
            policy.set_sampling_seed(
                None if sampling_seed is None else 1_000_003 * sampling_seed + round_seeds[0]
            )
            env = make_env(round_seeds[0], len(round_seeds), render)
            try:
                with torch.no_grad():
                    rollout = env.rollout(
                        max_steps,
                        make_chunked_policy(policy),
                        break_when_any_done=False,
                        break_when_all_done=True,
                    )
            finally:
                _close_keeping_threads(env)
            round_records = _round_records(
                rollout, round_seeds, task=task, labels=labels, timer=timer
            )
            if render:
                ends = _first_done_index(rollout["next", "done"].squeeze(-1))
                for i, seed in enumerate(round_seeds):
                    if seed in video_seeds:
                        videos[seed] = rollout["pixels"][i, : ends[i] + 1].cpu().numpy()
            records.extend(round_records)
            if on_round is not None:
                on_round(round_records)
            bar.update(len(round_records))
            bar.set_postfix(success=f"{np.mean([r.success for r in records]):.2f}")
    finally:
        bar.close()
        timer.remove()
    return sorted(records, key=lambda r: r.seed), videos


def _contiguous_rounds(seeds: Sequence[int], size: int) -> list[list[int]]:
    """Split sorted seeds into runs of consecutive seeds of at most ``size``."""
    rounds: list[list[int]] = []
    for seed in sorted(seeds):
        if rounds and len(rounds[-1]) < size and rounds[-1][-1] == seed - 1:
            rounds[-1].append(seed)
        else:
            rounds.append([seed])
    return rounds


def _round_records(
    rollout,
    seeds: Sequence[int],
    *,
    task: TaskSpec,
    labels: EpisodeLabels,
    timer: InferenceTimer,
) -> list[EpisodeRecord]:
    done = rollout["next", "done"].squeeze(-1)
    ends = _first_done_index(done)
    key = task.end_effector_key
    start_pos = rollout[key][:, 0].cpu().numpy()
    next_pos = rollout["next", key].cpu().numpy()
    info = {f.key: rollout["next", f.key].cpu().numpy() for f in task.info_fields}
    records = []
    for i, seed in enumerate(seeds):
        end = int(ends[i])
        positions = np.concatenate([start_pos[i : i + 1], next_pos[i, : end + 1]], axis=0)
        records.append(
            build_task_episode_record(
                task,
                info={k: v[i, : end + 1] for k, v in info.items()},
                positions=positions,
                steps=end + 1,
                seed=seed,
                inference_latency_ms=timer.median_ms(),
                checkpoint_id=labels.checkpoint_id,
                checkpoint_step=labels.checkpoint_step,
                training_seed=labels.training_seed,
                variant=labels.variant,
                task=labels.task or task.env_id,
            )
        )
    return records
