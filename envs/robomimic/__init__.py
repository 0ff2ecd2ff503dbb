"""robomimic's tasks on robosuite: Gymnasium envs, scripted experts and robomimic HDF5 files.

Importing this package registers ``KP/Lift-v0``, ``KP/Can-v0``, ``KP/Square-v0``,
``KP/Transport-v0`` (two arms) and ``KP/ToolHang-v0``, and the absolute-pose-action variants
``KP/LiftAbs-v0``, ``KP/CanAbs-v0`` and ``KP/SquareAbs-v0``, in the task registry and with
Gymnasium (`task`); robosuite is imported only when an env is made.
"""

from kan_policy.envs.robomimic import task  # noqa: F401  (registers the tasks)
