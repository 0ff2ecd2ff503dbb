"""kan_policy.envs: Gymnasium environments of the KAN Policy suite and their TorchRL factory.

Importing this package registers the ``KP/*`` ids with Gymnasium. Registration is lazy (entry
points are strings), so no simulator is imported here; ``gym.make("kan_policy.envs:KP/PushT-v0")``
works in a fresh interpreter. `make_env` (TorchRL) is imported on first access.
"""

from __future__ import annotations

from typing import Any

from gymnasium.envs.registration import register, registry

from kan_policy.envs.dataset_catalog import register_kp_datasets

PUSHT_MAX_EPISODE_STEPS = 300

_REGISTRATIONS: dict[str, dict[str, Any]] = {
    "KP/PushT-v0": {
        "entry_point": "kan_policy.envs.pusht.env:PushTEnv",
        "max_episode_steps": PUSHT_MAX_EPISODE_STEPS,
        "kwargs": {"obs_type": "state"},
    },
    "KP/PushTKeypoints-v0": {
        "entry_point": "kan_policy.envs.pusht.env:PushTEnv",
        "max_episode_steps": PUSHT_MAX_EPISODE_STEPS,
        "kwargs": {"obs_type": "keypoints"},
    },
}

for _env_id, _spec in _REGISTRATIONS.items():
    if _env_id not in registry:
        register(id=_env_id, **_spec)

# `load_dataset("kp:<name>")`; deferred until torchrl's dataset registry is imported.
register_kp_datasets()

__all__ = ["PUSHT_MAX_EPISODE_STEPS", "make_env"]


def __getattr__(name: str) -> Any:
    # torchrl is heavy; import the factory only when it is asked for.
    if name == "make_env":
        from kan_policy.envs.torchrl_env import make_env

        return make_env
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
