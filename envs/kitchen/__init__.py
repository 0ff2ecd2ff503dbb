"""Franka Kitchen: gymnasium-robotics' kitchen with D4RL's 60-D observation (env, expert, formats).

Importing this package registers ``KP/Kitchen-v0`` in the task registry and with Gymnasium
(`task`); gymnasium-robotics and MuJoCo are imported only when an env is made.
"""

from kan_policy.envs.kitchen import task  # noqa: F401  (registers the task)
