"""Franka Kitchen: gymnasium-robotics' kitchen with D4RL's 60-D observation (env, expert, formats).

Importing this package registers ``KP/Kitchen-v0`` in the task registry and with Gymnasium
(`task`); gymnasium-robotics and MuJoCo are imported only when an env is made. It also sets
``MUJOCO_GL=egl`` (unless set) for headless rendering: MuJoCo reads it at its first import, so
a process that imports ``mujoco`` before ``kan_policy.envs`` must set it itself.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from kan_policy.envs.kitchen import task  # noqa: F401  (registers the task)
