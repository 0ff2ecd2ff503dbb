"""Give: hand a held part over into a receptacle on a moving "hand", past glove distractors."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from kan_policy.envs.rm65.arm_env import HOME_TCP, RM65Env
from kan_policy.envs.rm65.mjcf import TABLE_EXTENT, TIMESTEP, fmt, open_box_xml
from kan_policy.envs.rm65.task import GIVE_CONTROL_HZ, GIVE_HOLD_STEPS

PART_HALF = (0.015, 0.015, 0.03)  # m: a 0.03 x 0.03 x 0.06 m part
PART_MASS = 0.05  # kg
RECEPTACLE_INNER_HALF = 0.035  # m: 0.07 x 0.07 m inside
RECEPTACLE_HEIGHT = 0.04  # m
RECEPTACLE_WALL = 0.005  # m
#: The hand's path centre: x, y, z (receptacle floor) ranges, m.
HAND_CENTRE_LOW = np.array([0.24, -0.12, 0.04])
HAND_CENTRE_HIGH = np.array([0.32, 0.12, 0.08])
#: Path: per axis ``amplitude * sin(2 pi f t + phase)``; amplitude scale 0.5-1 of this (m),
#: frequency 0.05-0.12 Hz (peak speed about 0.03 m/s).
HAND_AMPLITUDE = np.array([0.025, 0.04, 0.015])
HAND_FREQUENCY = (0.05, 0.12)
#: Glove (distractor) slots (x, y, receptacle floor z) m; two are used, away from the hand.
GLOVE_SLOTS = np.array([[0.18, 0.26, 0.05], [0.18, -0.26, 0.05], [0.40, 0.2, 0.06],
                        [0.40, -0.2, 0.06], [0.42, 0.0, 0.06]])  # fmt: skip
GLOVE_CLEARANCE = 0.14  # m from the hand's path centre (x, y)
N_GLOVES = 2
FALLEN_HEIGHT = 0.035  # m: a part centre below this is on the table


class RM65GiveEnv(RM65Env):
    r"""Give (the paper's Fig. 3c) on a simulated RealMan RM65-6F with a parallel gripper.

    ## Description
    The gripper holds a part (a 0.03 x 0.03 x 0.06 m block, 0.05 kg). A "hand" carrying an open
    receptacle (0.07 x 0.07 m inside, 0.04 m walls) hovers over the table and moves along a
    smooth random path; two gloves with the same receptacles stand elsewhere as distractors
    (they differ in colour: skin for the hand, blue for the gloves). The arm must release the
    part into the hand's receptacle. Base frame: x forward, y left, z up, origin at the robot
    base on the table top. Control at 20 Hz, as the paper's Give.

    ## Action Space
    `Box(low, high, (7,), float32)`: TCP delta pose + gripper, as `RM65Env` documents.

    ## Observation Space
    `Dict` of float64 boxes (flattened in this order by the task registry
    after `RM65Env`'s proprioception, 33 entries):

    | Key           | Shape | Unit | Meaning |
    |---------------|-------|------|---------|
    | part_pos      | 3     | m    | part centre |
    | part_quat     | 4     | 1    | part orientation (w, x, y, z), w >= 0 |
    | hand_pos      | 3     | m    | centre of the hand receptacle's floor |
    | hand_vel      | 3     | m/s  | velocity of the hand |
    | glove_pos     | 6     | m    | centres of the two glove receptacles' floors |

    ## Rewards
    Sparse: 1.0 on the step that succeeds, else 0.0.

    ## Success Criteria
    The part is released (no finger pad touches it) and inside the hand's receptacle (its
    centre within the inner square, between the floor and the wall tops) for 5 consecutive
    control steps (0.25 s); `info["is_success"]`. (We chose release into the receptacle, not a
    held hand-over, so that success needs the gripper to let go, as a real hand-over does.)

    ## Info
    `tcp_position` ((3,) m), `is_success`, `action_clipped` (bools), `part_position` ((3,) m),
    `hand_position` ((3,) m), `in_hand` (bool: released inside the hand's receptacle this
    step), `failed` (bool).

    ## Starting State
    The arm at its home pose (TCP at (0.3, 0, 0.25) m pointing down) holding the part centred
    between the closed fingers. The hand's path centre is drawn in x 0.24-0.32, y -0.12-0.12,
    z 0.04-0.08 m; per axis an amplitude of 0.5-1 x (0.025, 0.04, 0.015) m, a frequency of
    0.05-0.12 Hz and a phase. Two of five glove slots at least 0.14 m from the path centre are
    drawn. All from the seeded generator; 0.2 s of physics settle the grasp.

    ## Episode End
    ### Termination
    Success, or failure: the part is released into a glove's receptacle, falls onto the table
    or leaves it. Stepping after termination raises `gymnasium.error.ResetNeeded`.
    ### Truncation
    Never by the env; `gym.make` adds `TimeLimit(600)` (30 s at 20 Hz).

    ## Arguments
    Those of `RM65Env` (rendering only).

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": GIVE_CONTROL_HZ}
    control_hz = GIVE_CONTROL_HZ

    def _objects_xml(self) -> tuple[str, str, str]:
        def receptacle(name: str, rgba: str) -> str:
            box = open_box_xml(
                name, RECEPTACLE_INNER_HALF, RECEPTACLE_HEIGHT, RECEPTACLE_WALL, "0.85 0.85 0.8 1"
            )
            palm = (
                f'<geom name="{name}_palm" type="box" size="0.05 0.06 0.008" '
                f'pos="0 0 {-RECEPTACLE_WALL - 0.008}" rgba="{rgba}"/>'
            )
            return f'<body name="{name}" mocap="true" pos="0.3 0 0.3">{box}{palm}</body>'

        px, py, pz = PART_HALF
        part = (
            f'<body name="part" pos="{fmt(HOME_TCP)}"><freejoint name="part_free"/>'
            f'<geom name="part" type="box" size="{px} {py} {pz}" mass="{PART_MASS}" '
            'rgba="0.9 0.5 0.1 1"/></body>'
        )
        gloves = "".join(receptacle(f"glove{i}", "0.2 0.35 0.8 1") for i in range(N_GLOVES))
        return receptacle("hand", "0.9 0.72 0.6 1") + gloves + part, "", ""

    def _task_spaces(self) -> dict[str, spaces.Box]:
        return {
            "part_pos": spaces.Box(-np.inf, np.inf, (3,), np.float64),
            "part_quat": spaces.Box(-1.0, 1.0, (4,), np.float64),
            "hand_pos": spaces.Box(-1.0, 1.0, (3,), np.float64),
            "hand_vel": spaces.Box(-1.0, 1.0, (3,), np.float64),
            "glove_pos": spaces.Box(-1.0, 1.0, (3 * N_GLOVES,), np.float64),
        }

    def _place_objects(self, rng: np.random.Generator) -> None:
        self._centre = rng.uniform(HAND_CENTRE_LOW, HAND_CENTRE_HIGH)
        self._amplitude = HAND_AMPLITUDE * rng.uniform(0.5, 1.0, 3)
        self._frequency = rng.uniform(*HAND_FREQUENCY, 3)
        self._phase = rng.uniform(0.0, 2 * np.pi, 3)
        far = np.linalg.norm(GLOVE_SLOTS[:, :2] - self._centre[:2], axis=1) >= GLOVE_CLEARANCE
        self._gloves = GLOVE_SLOTS[rng.choice(np.flatnonzero(far), N_GLOVES, replace=False)]
        for i, glove in enumerate(self._gloves):
            self.data.mocap_pos[self.model.body(f"glove{i}").mocapid[0]] = glove
        self._move_hand(0.0)
        qadr = self.model.jnt_qposadr[self.model.joint("part_free").id]
        self.data.qpos[qadr : qadr + 7] = [*HOME_TCP, 1.0, 0.0, 0.0, 0.0]
        self.data.qpos[self._finger_qpos] = PART_HALF[1]
        self._set_gripper(1.0)
        self._in_hand_steps = 0

    def hand_position(self, time: float) -> np.ndarray:
        """The hand receptacle's floor centre (3,) m at simulation time ``time`` s."""
        angle = 2 * np.pi * self._frequency * time + self._phase
        return self._centre + self._amplitude * np.sin(angle)

    def hand_velocity(self, time: float) -> np.ndarray:
        """The hand's velocity (3,) m/s at simulation time ``time`` s."""
        omega = 2 * np.pi * self._frequency
        return self._amplitude * omega * np.cos(omega * time + self._phase)

    def _move_hand(self, time: float) -> None:
        self.data.mocap_pos[self.model.body("hand").mocapid[0]] = self.hand_position(time)

    def _before_physics_step(self, time: float) -> None:
        self._move_hand(time + TIMESTEP)

    def part_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre (3,) m and orientation quaternion (4,) (w >= 0) of the part."""
        body = self.model.body("part").id
        quat = self.data.xquat[body].copy()
        return self.data.xpos[body].copy(), quat if quat[0] >= 0 else -quat

    def _released(self) -> bool:
        part = self.model.geom("part").id
        pads = {self.model.geom(f"{side}_finger_pad").id for side in ("left", "right")}
        contacts = self.data.contact[: self.data.ncon]
        return not any(part in (c.geom1, c.geom2) and {c.geom1, c.geom2} & pads for c in contacts)

    @staticmethod
    def _inside(part: np.ndarray, floor: np.ndarray) -> bool:
        offset = part - floor
        return bool(
            np.all(np.abs(offset[:2]) <= RECEPTACLE_INNER_HALF)
            and 0.0 <= offset[2] <= RECEPTACLE_HEIGHT
        )

    def _task_observation(self) -> dict[str, np.ndarray]:
        position, quat = self.part_pose()
        time = float(self.data.time)
        return {
            "part_pos": position,
            "part_quat": quat,
            "hand_pos": self.hand_position(time),
            "hand_vel": self.hand_velocity(time),
            "glove_pos": self._gloves.ravel().copy(),
        }

    def _in_hand(self) -> bool:
        part = self.part_pose()[0]
        return self._released() and self._inside(part, self.hand_position(float(self.data.time)))

    def _task_info(self) -> dict[str, Any]:
        return {
            "part_position": self.part_pose()[0],
            "hand_position": self.hand_position(float(self.data.time)),
            "in_hand": np.bool_(self._in_hand()),
            "failed": np.bool_(self._failed()),
        }

    def _failed(self) -> bool:
        part = self.part_pose()[0]
        x0, x1, y0, y1 = TABLE_EXTENT
        off_table = not (x0 <= part[0] <= x1 and y0 <= part[1] <= y1)
        in_glove = self._released() and any(self._inside(part, g) for g in self._gloves)
        return in_glove or off_table or part[2] < FALLEN_HEIGHT

    def _evaluate(self) -> tuple[bool, bool]:
        self._in_hand_steps = self._in_hand_steps + 1 if self._in_hand() else 0
        success = self._in_hand_steps >= GIVE_HOLD_STEPS
        return success, self._failed() and not success
