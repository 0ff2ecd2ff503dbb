"""RealMan RM65-6F tabletop tasks in MuJoCo: the arm model, Cartesian control, tasks, experts.

Importing this package registers ``KP/RM65PushCup-v0`` (and the other RM65 tasks) in the task
registry and with Gymnasium (`task`); MuJoCo is imported only when an env is made.
"""

from kan_policy.envs.rm65 import task  # noqa: F401  (registers the tasks)
