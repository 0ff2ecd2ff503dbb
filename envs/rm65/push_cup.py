"""Push Cup: push a cup on the table, without grasping it, entirely into a blue target area."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from kan_policy.envs.rm65.arm_env import RM65Env
from kan_policy.envs.rm65.mjcf import TABLE_EXTENT
from kan_policy.envs.rm65.task import PUSH_CUP_CONTROL_HZ, PUSH_CUP_DIRECTIONS

CUP_RADIUS = 0.035  # m
CUP_HALF_HEIGHT = 0.045  # m
CUP_MASS = 0.15  # kg
TARGET_CENTER = np.array([0.38, 0.0])  # m, nominal centre of the target area
TARGET_JITTER = 0.015  # m, uniform per axis
TARGET_HALF_SIZE = 0.07  # m: the target area is a 0.14 x 0.14 m square
#: Start offset of the cup from the target centre: distance range (m) and angle jitter (rad).
START_DISTANCE = (0.11, 0.14)
START_ANGLE_JITTER = np.deg2rad(10.0)
#: Start directions (angle of cup - target, rad): front-left, front-right and in front of the
#: target, as seen from the robot (the tool-down workspace is a ring 0.16-0.43 m around the base,
#: which rules out starts beside or behind a target that the cup can be pushed into).
DIRECTION_ANGLES = {"left": 0.75 * np.pi, "right": -0.75 * np.pi, "front": np.pi}
TIP_ANGLE = np.deg2rad(45.0)  # rad of cup tilt that counts as tipped over


class RM65PushCupEnv(RM65Env):
    r"""Push Cup (the paper's Fig. 3a) on a simulated RealMan RM65-6F with a parallel gripper.

    ## Description
    A cup (cylinder, radius 0.035 m, height 0.09 m, 0.15 kg) stands on the table; a blue
    0.14 x 0.14 m target area is drawn on the table near x = 0.38 m. The arm must push the cup
    (not grasp it) until the cup's whole footprint lies inside the area. Base frame: x forward,
    y left, z up, origin at the robot base on the table top (z = 0).

    ## Action Space
    `Box(low, high, (7,), float32)`: TCP delta pose + gripper, as `RM65Env` documents.

    ## Observation Space
    `Dict` of float64 boxes (flattened in this order by the task registry
    after `RM65Env`'s proprioception, 23 entries):

    | Key           | Shape | Unit | Meaning |
    |---------------|-------|------|---------|
    | cup_pos       | 3     | m    | cup centre |
    | cup_quat      | 4     | 1    | cup orientation (w, x, y, z), w >= 0 |
    | target_pos    | 2     | m    | target area centre (x, y) |

    ## Rewards
    Sparse: 1.0 on the step that succeeds, else 0.0.

    ## Success Criteria
    The cup is upright (tilt < 45°) and its footprint circle lies inside the target square:
    ``|cup - target| + 0.035 <= 0.07`` m on both x and y; `info["is_success"]`.

    ## Info
    `tcp_position` ((3,) m), `is_success`, `action_clipped` (bools), `cup_position` ((3,) m),
    `failed` (bool: tipped over or off the table), `start_direction` (int64: 0 front-left,
    1 front-right, 2 front of the target).

    ## Starting State
    The arm at its home pose (TCP at (0.3, 0, 0.25) m pointing down, gripper open); the target
    centre at (0.38, 0) m ± 0.015 m per axis; the cup 0.11-0.14 m from the target centre,
    front-left (135°), front-right (-135°) or in front (180°, towards the robot) of it ± 10°.
    The start direction of ``reset(seed=s)`` is ``s % 3`` (so 90 consecutive test seeds hold 30
    of each, as the paper's tests; an unseeded reset draws it); the rest is drawn from the
    seeded generator. 0.2 s of physics settle the cup.

    ## Episode End
    ### Termination
    Success, or failure: the cup tips over (tilt >= 45°) or its centre leaves the table.
    Stepping after termination raises `gymnasium.error.ResetNeeded`.
    ### Truncation
    Never by the env; `gym.make` adds `TimeLimit(300)` (30 s at 10 Hz).

    ## Arguments
    Those of `RM65Env` (rendering only).

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": PUSH_CUP_CONTROL_HZ}
    control_hz = PUSH_CUP_CONTROL_HZ

    def _objects_xml(self) -> tuple[str, str, str]:
        objects = f"""
    <body name="target" mocap="true" pos="{TARGET_CENTER[0]} {TARGET_CENTER[1]} 0">
      <geom name="target_area" type="box" size="{TARGET_HALF_SIZE} {TARGET_HALF_SIZE} 0.0005"
        pos="0 0 0.0005" contype="0" conaffinity="0" rgba="0.1 0.3 0.9 1"/>
    </body>
    <body name="cup" pos="0.3 0.2 {CUP_HALF_HEIGHT}">
      <freejoint name="cup_free"/>
      <geom name="cup" type="cylinder" size="{CUP_RADIUS} {CUP_HALF_HEIGHT}" mass="{CUP_MASS}"
        friction="0.5 0.01 0.001" rgba="0.95 0.95 0.95 1"/>
      <geom name="cup_rim" type="cylinder" size="{CUP_RADIUS * 0.8} 0.001"
        pos="0 0 {CUP_HALF_HEIGHT}" contype="0" conaffinity="0" rgba="0.5 0.3 0.2 1"/>
    </body>"""
        return objects, "", ""

    def _task_spaces(self) -> dict[str, spaces.Box]:
        return {
            "cup_pos": spaces.Box(-np.inf, np.inf, (3,), np.float64),
            "cup_quat": spaces.Box(-1.0, 1.0, (4,), np.float64),
            "target_pos": spaces.Box(-1.0, 1.0, (2,), np.float64),
        }

    def _place_objects(self, rng: np.random.Generator) -> None:
        n = len(PUSH_CUP_DIRECTIONS)
        seed = self.reset_seed
        self._direction = int(seed % n) if seed is not None else int(rng.integers(n))
        self._target = TARGET_CENTER + rng.uniform(-TARGET_JITTER, TARGET_JITTER, 2)
        angle = DIRECTION_ANGLES[PUSH_CUP_DIRECTIONS[self._direction]] + rng.uniform(
            -START_ANGLE_JITTER, START_ANGLE_JITTER
        )
        distance = rng.uniform(*START_DISTANCE)
        cup = self._target + distance * np.array([np.cos(angle), np.sin(angle)])
        self.data.mocap_pos[self.model.body("target").mocapid[0], :2] = self._target
        qadr = self.model.jnt_qposadr[self.model.joint("cup_free").id]
        self.data.qpos[qadr : qadr + 7] = [*cup, CUP_HALF_HEIGHT, 1.0, 0.0, 0.0, 0.0]

    def target_position(self) -> np.ndarray:
        """Centre (x, y) m of this episode's target area."""
        return self._target.copy()

    def _cup_pose(self) -> tuple[np.ndarray, np.ndarray]:
        body = self.model.body("cup").id
        quat = self.data.xquat[body].copy()
        return self.data.xpos[body].copy(), quat if quat[0] >= 0 else -quat

    def _task_observation(self) -> dict[str, np.ndarray]:
        position, quat = self._cup_pose()
        return {"cup_pos": position, "cup_quat": quat, "target_pos": self._target.copy()}

    def _task_info(self) -> dict[str, Any]:
        return {
            "cup_position": self._cup_pose()[0],
            "failed": np.bool_(self._failed()),
            "start_direction": np.int64(self._direction),
        }

    def _tilt(self) -> float:
        axis = self.data.xmat[self.model.body("cup").id].reshape(3, 3)[:, 2]
        return float(np.arccos(np.clip(axis[2], -1.0, 1.0)))

    def _failed(self) -> bool:
        x, y, z = self._cup_pose()[0]
        x0, x1, y0, y1 = TABLE_EXTENT
        on_table = x0 <= x <= x1 and y0 <= y <= y1 and z > 0.0
        return self._tilt() >= TIP_ANGLE or not on_table

    def _evaluate(self) -> tuple[bool, bool]:
        failed = self._failed()
        offset = np.abs(self._cup_pose()[0][:2] - self._target)
        inside = bool(np.all(offset + CUP_RADIUS <= TARGET_HALF_SIZE))
        return inside and not failed, failed
