"""Push-T: Diffusion Policy's planar pushing task (env, scripted expert, importer, rendering).

Importing this package registers ``KP/PushT-v0`` (5-D state) and ``KP/PushTKeypoints-v0``
(20-D keypoints) in the task registry and with Gymnasium (`task`); the simulator is imported
only when an env is made.
"""

from kan_policy.envs.pusht import task  # noqa: F401  (registers the tasks)
