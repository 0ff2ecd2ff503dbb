"""Any chunked policy as TensorDict modules: one chunk per call, or chunked execution in envs."""

from __future__ import annotations

from tensordict.nn import TensorDictModule
from torchrl.modules import MultiStepActorWrapper

from kan_policy.agents.chunked_policy import ChunkedPolicy
from kan_policy.envs.torchrl_env import OBS_HISTORY_KEY


def make_policy_actor(policy: ChunkedPolicy, *, obs_key: str = OBS_HISTORY_KEY) -> TensorDictModule:
    """Wrap a policy as a ``TensorDictModule``.

    Reads ``obs_key`` ``(*B, To, Do)`` and writes ``action_pred`` ``(*B, H, A)`` (the full predicted
    horizon) and ``action_chunk`` ``(*B, Ta, A)`` (the actions to execute). Stochastic policies draw
    their noise from the generator ``policy.set_sampling_seed`` sets.

    Args:
        policy: A chunked policy with a fitted normalizer.
        obs_key: Key of the observation history in the input tensordict.

    Returns:
        The actor module.
    """
    return TensorDictModule(policy, in_keys=[obs_key], out_keys=["action_pred", "action_chunk"])


def make_chunked_policy(
    policy: ChunkedPolicy,
    *,
    obs_key: str = OBS_HISTORY_KEY,
    replan_interval: int | None = None,
) -> MultiStepActorWrapper:
    """A policy that executes ``n_action_steps`` of each chunk in a batched TorchRL env.

    The env must be batched (``SerialEnv``/``ParallelEnv``), carry an ``is_init`` key
    (``InitTracker``) and provide ``obs_key`` (``CatFrames`` history). A new chunk is sampled on
    reset and every ``replan_interval`` steps (default: ``n_action_steps``, open loop).

    Args:
        policy: A chunked policy with a fitted normalizer.
        obs_key: Key of the observation history.
        replan_interval: Steps between predictions, ``<= n_action_steps``.

    Returns:
        A ``MultiStepActorWrapper`` writing ``action`` each step.
    """
    n_steps = policy.config.n_action_steps
    if replan_interval is not None and not 1 <= replan_interval <= n_steps:
        raise ValueError(f"replan_interval must be in [1, {n_steps}], got {replan_interval}")
    return MultiStepActorWrapper(
        make_policy_actor(policy, obs_key=obs_key),
        n_steps=n_steps,
        replan_interval=replan_interval,
    )
