"""Push-T: push a T-shaped block onto a goal pose with a circular pusher (Diffusion Policy)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import pymunk
import shapely
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import EzPickle

from kan_policy.envs.array_checks import finite_vector
from kan_policy.envs.pusht.keypoints import farthest_point_keypoints
from kan_policy.envs.pusht.rendering import render_pusht_frame
from kan_policy.envs.pusht.task import (
    CONTROL_HZ,
    N_BLOCK_KEYPOINTS,
    SUCCESS_THRESHOLD,
    WORKSPACE_SIZE,
)
from kan_policy.envs.seeding import check_seed_range

_arbiter_count = pymunk._chipmunk_cffi.lib.cpArbiterGetCount

# --- Diffusion Policy's constants (diffusion_policy/env/pusht/pusht_env.py) -------------------
SIM_HZ = 100
N_SUBSTEPS = SIM_HZ // CONTROL_HZ
SIM_DT = 1.0 / SIM_HZ
K_P = 100.0
K_V = 20.0
AGENT_RADIUS = 15.0
AGENT_START = (256.0, 400.0)
BLOCK_START = (256.0, 300.0)
BLOCK_MASS = 1.0
TEE_SCALE = 30.0
TEE_LENGTH = 4.0
WALL_RADIUS = 2.0
WALLS = (((5, 506), (5, 5)), ((5, 5), (506, 5)), ((506, 5), (506, 506)), ((5, 506), (506, 506)))
GOAL_POSE = np.array([256.0, 256.0, np.pi / 4])
DEFAULT_DAMPING = 0.0
STATE_DIM = 5
SIM_STATE_DIM = 10

_S, _L = TEE_SCALE, TEE_LENGTH
#: Bar (120 x 30 px) and stem (30 x 90 px) of the T, block-local px, in DP's vertex order.
TEE_BAR = np.array([(-_L * _S / 2, _S), (_L * _S / 2, _S), (_L * _S / 2, 0.0), (-_L * _S / 2, 0.0)])
TEE_STEM = np.array([(-_S / 2, _S), (-_S / 2, _L * _S), (_S / 2, _L * _S), (_S / 2, _S)])
#: Outline of the whole T (union of bar and stem), block-local px, counter-clockwise.
TEE_OUTLINE = np.array(
    [
        (-60.0, 0.0),
        (60.0, 0.0),
        (60.0, 30.0),
        (15.0, 30.0),
        (15.0, 120.0),
        (-15.0, 120.0),
        (-15.0, 30.0),
        (-60.0, 30.0),
    ]
)
#: Our 9 block keypoints (block-local px), computed once; see `keypoints`.
TEE_KEYPOINTS = farthest_point_keypoints([TEE_BAR, TEE_STEM], N_BLOCK_KEYPOINTS)
#: `reset`'s draw ranges (px, high end exclusive), as DP: agent x, y and block origin x, y.
AGENT_DRAW_RANGE = (50, 450)
BLOCK_DRAW_RANGE = (100, 400)
# A keypoint lies within this distance of the block origin, and the non-legacy reset puts the origin
# anywhere in the draw range, so a freshly drawn T can reach past the walls (up to 519.4 px).
_KEYPOINT_REACH = float(np.linalg.norm(TEE_KEYPOINTS, axis=1).max())
KEYPOINT_OBS_RANGE = (
    min(0.0, float(np.floor(BLOCK_DRAW_RANGE[0] - _KEYPOINT_REACH))),
    max(float(WORKSPACE_SIZE), float(np.ceil(BLOCK_DRAW_RANGE[1] + _KEYPOINT_REACH))),
)
_HOLD_MARGIN = 1e-6  # px
# With the block origin in this range (both axes), every keypoint and the origin are in the space.
_ORIGIN_SAFE_RANGE = (
    KEYPOINT_OBS_RANGE[0] + _KEYPOINT_REACH,
    KEYPOINT_OBS_RANGE[1] - _KEYPOINT_REACH,
)


def tee_to_world(local_points: np.ndarray, position: np.ndarray, angle: float) -> np.ndarray:
    """Maps block-local points to world px for a block origin pose.

    Args:
        local_points: ``(N, 2)`` points in block-local px.
        position: ``(2,)`` world px of the block's local origin (pymunk ``body.position``).
        angle: Block angle in rad.

    Returns:
        ``(N, 2)`` float64 world px.
    """
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    return local_points @ rot.T + np.asarray(position, dtype=np.float64)


_GOAL_GEOM = shapely.Polygon(tee_to_world(TEE_OUTLINE, GOAL_POSE[:2], float(GOAL_POSE[2])))
_GOAL_AREA = _GOAL_GEOM.area


def block_goal_coverage(block_pose: np.ndarray) -> float:
    """Fraction of the goal T covered by the block, area(block ∩ goal) / area(goal).

    Args:
        block_pose: ``(3,)`` block origin ``[x px, y px, angle rad]``.

    Returns:
        Coverage in [0, 1].
    """
    block = shapely.Polygon(tee_to_world(TEE_OUTLINE, block_pose[:2], float(block_pose[2])))
    return shapely.intersection(block, _GOAL_GEOM).area / _GOAL_AREA


class PushTEnv(gym.Env, EzPickle):
    r"""Push-T with Diffusion Policy's physics, reset draw and score.

    ## Description
    A circular pusher (the agent) moves on a 512 x 512 px table and must push a T-shaped block onto
    a fixed goal pose (x=256 px, y=256 px, angle=π/4 rad). This is Diffusion Policy's (DP) Push-T
    (`diffusion_policy/env/pusht/pusht_env.py`) on pymunk 7 (7.0-7.3.x), with DP's constants:
    100 Hz simulation, 10 Hz control (10 substeps per `step`), a PD controller
    ``acc = 100 (target - pos) + 20 (0 - vel)`` that drives a *kinematic* circle of radius 15 px,
    four static wall segments (radius 2 px) at 5 px and 506 px, and a T of mass 1 made of a
    120 x 30 px bar and a 30 x 90 px stem. As in DP: the block's moment of inertia counts the bar's
    moment twice (3000, DP's `inertia2` bug), the centre of gravity is the mean of the two box
    centroids (0, 45) px, the space damping is 0 (the block keeps no velocity between substeps: it
    is quasi-static and moves only while pushed), and all shape friction is 0 (DP sets `friction`
    on the bodies, where pymunk ignores it). Image coordinates: x to the right, y down.

    ## Action Space
    `Box(0.0, 512.0, (2,), float32)`: the PD controller's target position for the agent.
    Targets outside the box are clipped to it (Gymnasium's `ClipAction` convention), so any finite
    target, however large, keeps the agent on the table; targets inside the box are used exactly, so
    DP's dynamics are unchanged for every action in the space. (DP and gym-pusht pass out-of-box
    targets unclipped, and their kinematic agent then drives through the walls.) NaN/inf or a shape
    other than (2,) raises `ValueError`.

    | Num | Action            | Min | Max | Type (Unit) |
    |-----|-------------------|-----|-----|-------------|
    | 0   | target x of agent | 0   | 512 | position (px) |
    | 1   | target y of agent | 0   | 512 | position (px) |

    ## Observation Space
    `obs_type="state"` (`KP/PushT-v0`): `Box(low, high, (5,), float64)`, DP's state vector.

    | Num | Observation                         | Min | Max  | Type (Unit) |
    |-----|-------------------------------------|-----|------|-------------|
    | 0   | agent x                             | 0   | 512  | position (px) |
    | 1   | agent y                             | 0   | 512  | position (px) |
    | 2   | block origin x                      | 0   | 512  | position (px) |
    | 3   | block origin y                      | 0   | 512  | position (px) |
    | 4   | block angle modulo 2π               | 0   | 2π   | angle (rad) |

    `obs_type="keypoints"` (`KP/PushTKeypoints-v0`): `Box(low, high, (20,), float64)`: the 9 block
    keypoints in world px, flattened as ``[x0, y0, ..., x8, y8]``, then the agent position, as DP's
    low-dim Push-T (without DP's visibility mask). The keypoints are ours (`TEE_KEYPOINTS`,
    farthest-point sampled on the T, see `kan_policy.envs.pusht.keypoints`), not DP's exact ones.

    | Num   | Observation                  | Min | Max | Type (Unit) |
    |-------|------------------------------|-----|-----|-------------|
    | 0-17  | block keypoint k x, y (k<9)  | -21 | 521 | position (px) |
    | 18    | agent x                      | 0   | 512 | position (px) |
    | 19    | agent y                      | 0   | 512 | position (px) |

    The keypoint bounds are wider than the workspace because a freshly drawn T may stick out across
    a wall (a keypoint is up to 120.4 px from the origin, drawn in [100, 400) px; the solver then
    pushes the T back in): DP's `Box(0, 512)` misses 0.6 % of legacy reset draws (2.4 % with
    `legacy=False`).
    The block origin is the middle of the bar's top edge (block-local (0, 0)); the T's stem points
    along local +y. Observations stay in the space after every `reset` and every
    `step`: the agent, a PD-driven point with a non-negative step response, cannot leave the box of
    its (clipped) targets, and the T is held where its observation is defined (origin in
    [0, 512] px, keypoints in [-21, 521] px). That hold is needed because DP's kinematic agent can
    squeeze the T through the 4 px walls (about 100-240 steps of alternating corner targets and
    pushes do it); at the end of a step that left the T outside, the T is translated back by the
    smallest shift that puts it inside. The hold never acts while the T stays inside, so dynamics
    and DP parity are unchanged there (it also runs after reset's physics step). Only
    `options["reset_to_state"]` with the agent outside the box, or `set_state`, can start
    outside.

    ## Rewards
    ``coverage = area(block ∩ goal) / area(goal)`` (shapely, once per step) and
    ``reward = clip(coverage / 0.95, 0, 1)``: DP's score per step.

    ## Success Criteria
    ``coverage > 0.95``; `info["is_success"]`.

    ## Info
    `coverage` (np.float64), `is_success` (np.bool_), `agent_pos` ((2,) float64 px),
    `block_pose` ((3,) float64: origin x px, origin y px, unwrapped angle rad), `n_contacts`
    (np.int64: contact points per substep, rounded up, as DP).

    ## Starting State
    `reset(seed=s)` reproduces DP's legacy draw exactly: ``rs = np.random.RandomState(s)``,
    ``[rs.randint(50, 450), rs.randint(50, 450), rs.randint(100, 400), rs.randint(100, 400),
    rs.randn() * 2π - π]`` = agent x, y, block x, y, angle (a Gaussian angle, std 2π). With
    `legacy=True` (DP's test runner setting) the block position is set *before* the angle, and
    pymunk rotates about the centre of gravity, so the observed block origin differs from the
    drawn one; `legacy=False` sets the angle first. Then one 0.01 s physics step runs, as DP. So
    `reset(seed=100000 + i)` gives DP's test initial states. `reset()` without a seed draws the
    legacy seed as ``self.np_random.integers(0, 25536)`` (DP draws it from `np.random.randint(0,
    25536)`) and then proceeds as above. `options={"reset_to_state": [ax, ay, bx, by, angle]}`
    sets that exact state instead (same ordering rule and physics step). Seeds outside
    ``[0, 2**32)`` (`kan_policy.envs.seeding.SEED_LIMIT`, RandomState's range) raise `ValueError`.

    ## Episode End
    ### Termination
    `coverage > termination_coverage` (default 0.95, the success threshold; a higher one lets
    the scripted expert push the T further home, see `PushTExpert`). Stepping after
    termination raises `gymnasium.error.ResetNeeded`, as does stepping before the first reset.
    ### Truncation
    Never by the env (`truncated=False`); `gym.make` adds `TimeLimit(300)` (DP's `max_steps`).

    ## Simulator state (for look-ahead planning)
    `get_state()` returns the full body state ``[agent x, y, agent vx, vy, block x, y, angle,
    block vx, vy, angular velocity]`` (float64, px, px/s, rad, rad/s); `set_state(state)` rebuilds
    the space from it exactly (no physics step). Later trajectories are bit-identical to the
    original ones when no contact is active at the snapshot. With an active contact they differ
    slightly (about 0.02 px after one step, 0.4 px after ten steps of pushing in our test),
    because pymunk's contact warm-start cache is not restored (pymunk's own `Space.copy` does no
    better). `set_state` also clears the terminated flag, so a planner may step past success;
    `simulate(target)` runs the physics of one step without any of the bookkeeping.

    ## Arguments
    | Parameter   | Type          | Default   | Description |
    |-------------|---------------|-----------|-------------|
    | obs_type    | str           | "state"   | "state" (5-D) or "keypoints" (20-D) |
    | render_mode | str or None   | None      | None or "rgb_array" |
    | render_size | int           | 96        | side of the square rendered image (px) |
    | damping     | float or None | None      | pymunk space damping; None gives DP's 0.0 |
    | legacy      | bool          | True      | DP's legacy position-then-angle state setting |
    | termination_coverage | float | 0.95 | episode ends at coverage above it, in [0.95, 1) |

    Pickling (`EzPickle`) keeps the constructor arguments only, not the simulation: an unpickled
    env needs `reset()` before `step()`.

    ```python
    import gymnasium as gym
    env = gym.make("kan_policy.envs:KP/PushT-v0", render_mode="rgb_array", render_size=512)
    ```

    ## Version History
    * v0: initial version (pymunk 7.0-7.3.x, DP physics and legacy reset draw); keypoint bounds
      widened from [0, 512] to [-21, 521] px so that every reset observation lies in the space.
      Later fixes, same id: out-of-box targets are clipped to the action space (a huge target
      gave a NaN state) and the T is held inside the observation space (it could be pushed
      through a wall). Both only change steps that broke this spec (NaN, observations outside
      the space); every reset and every in-space trajectory that stays in the space is
      bit-identical, so results and datasets made with v0 remain comparable and the id stays v0.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(
        self,
        obs_type: str = "state",
        render_mode: str | None = None,
        render_size: int = 96,
        damping: float | None = None,
        legacy: bool = True,
        termination_coverage: float = SUCCESS_THRESHOLD,
    ) -> None:
        EzPickle.__init__(
            self, obs_type, render_mode, render_size, damping, legacy, termination_coverage
        )
        if obs_type not in ("state", "keypoints"):
            raise ValueError(f"obs_type must be 'state' or 'keypoints', got {obs_type!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if isinstance(render_size, bool) or not isinstance(render_size, int) or render_size < 1:
            raise ValueError(f"render_size must be a positive int, got {render_size!r}")
        if damping is not None and not (isinstance(damping, int | float) and damping >= 0):
            raise ValueError(f"damping must be None or a float >= 0, got {damping!r}")
        if not isinstance(legacy, bool):
            raise TypeError(f"legacy must be a bool, got {type(legacy).__name__}")
        if not (
            isinstance(termination_coverage, int | float)
            and not isinstance(termination_coverage, bool)
            and SUCCESS_THRESHOLD <= termination_coverage < 1.0
        ):
            raise ValueError(
                f"termination_coverage must be a float in [{SUCCESS_THRESHOLD}, 1), "
                f"got {termination_coverage!r}"
            )
        self.obs_type = obs_type
        self.render_mode = render_mode
        self.render_size = render_size
        self.damping = DEFAULT_DAMPING if damping is None else float(damping)
        self.legacy = legacy
        self.termination_coverage = float(termination_coverage)

        ws = float(WORKSPACE_SIZE)
        self.action_space = spaces.Box(0.0, ws, shape=(2,), dtype=np.float32)
        if obs_type == "state":
            high = np.array([ws, ws, ws, ws, 2 * np.pi])
            self.observation_space = spaces.Box(np.zeros(STATE_DIM), high, dtype=np.float64)
        else:
            n = 2 * N_BLOCK_KEYPOINTS
            low = np.concatenate([np.full(n, KEYPOINT_OBS_RANGE[0]), np.zeros(2)])
            high = np.concatenate([np.full(n, KEYPOINT_OBS_RANGE[1]), np.full(2, ws)])
            self.observation_space = spaces.Box(low, high, dtype=np.float64)

        self._space: pymunk.Space | None = None
        self._agent: pymunk.Body | None = None
        self._block: pymunk.Body | None = None
        self._n_contact_points = 0
        self._terminated = False
        self._latest_action: np.ndarray | None = None

    # --- simulation -------------------------------------------------------------------------
    def _build_space(self) -> None:
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = self.damping
        space.add(
            *(pymunk.Segment(space.static_body, a, b, WALL_RADIUS) for a, b in WALLS),
        )
        agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        agent.position = AGENT_START
        space.add(agent, pymunk.Circle(agent, AGENT_RADIUS))

        bar_moment = pymunk.moment_for_poly(BLOCK_MASS, TEE_BAR.tolist())
        # DP computes `inertia2` from the bar's vertices too, so the bar's moment counts twice.
        block = pymunk.Body(BLOCK_MASS, bar_moment + bar_moment)
        bar = pymunk.Poly(block, TEE_BAR.tolist())
        stem = pymunk.Poly(block, TEE_STEM.tolist())
        block.center_of_gravity = (bar.center_of_gravity + stem.center_of_gravity) / 2
        block.position = BLOCK_START
        block.angle = 0.0
        space.add(block, bar, stem)

        space.on_collision(0, 0, post_solve=self._count_contacts)
        self._space, self._agent, self._block = space, agent, block
        self._n_contact_points = 0

    def _count_contacts(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: Any) -> None:
        # == len(arbiter.contact_point_set.points), which builds Python objects per contact and
        # took ~30% of a contact-heavy step; the C count is the same number.
        self._n_contact_points += _arbiter_count(arbiter._arbiter)

    def _place(self, state: np.ndarray) -> None:
        """Sets agent position and block pose with DP's ordering rule (no physics step)."""
        self._agent.position = (float(state[0]), float(state[1]))
        block_pos, block_angle = (float(state[2]), float(state[3])), float(state[4])
        # pymunk rotates about the centre of gravity, so the order changes the block origin.
        if self.legacy:
            self._block.position = block_pos
            self._block.angle = block_angle
        else:
            self._block.angle = block_angle
            self._block.position = block_pos

    def _simulate(self, target: np.ndarray) -> None:
        agent, space = self._agent, self._space
        tx, ty = np.clip(target, 0.0, float(WORKSPACE_SIZE)).tolist()
        for _ in range(N_SUBSTEPS):
            px, py = agent.position
            vx, vy = agent.velocity
            ax = K_P * (tx - px) + K_V * (0.0 - vx)
            ay = K_P * (ty - py) + K_V * (0.0 - vy)
            agent.velocity = (vx + ax * SIM_DT, vy + ay * SIM_DT)
            space.step(SIM_DT)
        self._hold_block_in_observation_space()

    def _hold_block_in_observation_space(self) -> None:
        """Translates the T back inside the observation space if a step pushed it out."""
        x, y = self._block.position
        low, high = _ORIGIN_SAFE_RANGE
        if low <= x <= high and low <= y <= high:  # no keypoint can be outside: the usual case
            return
        origin = np.array([x, y])
        keypoints = tee_to_world(TEE_KEYPOINTS, origin, self._block.angle)
        k_low, k_high = KEYPOINT_OBS_RANGE
        below = np.maximum(0.0 - origin, k_low - keypoints.min(axis=0))
        above = np.maximum(origin - float(WORKSPACE_SIZE), keypoints.max(axis=0) - k_high)
        if (below > 0).any() or (above > 0).any():
            # A little further in than the bound, so that recomputed keypoints round inside it.
            shift = np.maximum(below + _HOLD_MARGIN, 0.0) - np.maximum(above + _HOLD_MARGIN, 0.0)
            self._block.position = tuple((origin + shift).tolist())

    # --- observation / info -----------------------------------------------------------------
    def _block_pose(self) -> np.ndarray:
        x, y = self._block.position
        return np.array([x, y, self._block.angle])

    def _observation(self, block_pose: np.ndarray) -> np.ndarray:
        agent_pos = np.array(self._agent.position)
        if self.obs_type == "state":
            angle = block_pose[2] % (2 * np.pi)
            return np.array([agent_pos[0], agent_pos[1], block_pose[0], block_pose[1], angle])
        keypoints = tee_to_world(TEE_KEYPOINTS, block_pose[:2], float(block_pose[2]))
        return np.concatenate([keypoints.reshape(-1), agent_pos])

    def _info(self, block_pose: np.ndarray, coverage: float) -> dict[str, Any]:
        return {
            "coverage": np.float64(coverage),
            "is_success": np.bool_(coverage > SUCCESS_THRESHOLD),
            "agent_pos": np.array(self._agent.position),
            "block_pose": block_pose,
            "n_contacts": np.int64(math.ceil(self._n_contact_points / N_SUBSTEPS)),
        }

    # --- Gymnasium API ----------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts an episode (see the class docstring, Starting State).

        Args:
            seed: DP legacy seed for `np.random.RandomState`, in ``[0, 2**32)`` (else ValueError);
                also seeds `self.np_random`.
            options: Optional ``{"reset_to_state": (5,) [ax, ay, bx, by, angle]}`` (px, rad).

        Returns:
            ``(observation, info)``.
        """
        if seed is not None:
            check_seed_range(seed, name="reset seed")
        super().reset(seed=seed)
        options = {} if options is None else options
        unknown = set(options) - {"reset_to_state"}
        if unknown:
            raise ValueError(f"options: unknown keys {sorted(unknown)}; expected 'reset_to_state'")
        if "reset_to_state" in options:
            state = finite_vector(options["reset_to_state"], STATE_DIM, "reset_to_state")
        else:
            legacy_seed = seed if seed is not None else int(self.np_random.integers(0, 25536))
            rs = np.random.RandomState(seed=legacy_seed)
            state = np.array(
                [
                    rs.randint(*AGENT_DRAW_RANGE),
                    rs.randint(*AGENT_DRAW_RANGE),
                    rs.randint(*BLOCK_DRAW_RANGE),
                    rs.randint(*BLOCK_DRAW_RANGE),
                    rs.randn() * 2 * np.pi - np.pi,
                ],
                dtype=np.float64,
            )
        self._build_space()
        self._place(state)
        self._space.step(SIM_DT)
        self._hold_block_in_observation_space()
        self._n_contact_points = 0
        self._terminated = False
        self._latest_action = None
        block_pose = self._block_pose()
        coverage = block_goal_coverage(block_pose)
        return self._observation(block_pose), self._info(block_pose, coverage)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Runs 10 physics substeps towards the target position.

        Args:
            action: ``(2,)`` target agent position in px (any float dtype; clipped to the box).

        Returns:
            ``(observation, reward, terminated, truncated=False, info)``.
        """
        if self._space is None:
            raise ResetNeeded("PushTEnv.step called before reset(); call reset() first")
        if self._terminated:
            raise ResetNeeded("PushTEnv.step called after the episode terminated; call reset()")
        target = finite_vector(action, 2, "action")
        self._latest_action = target
        self._n_contact_points = 0
        self._simulate(target)
        block_pose = self._block_pose()
        coverage = block_goal_coverage(block_pose)
        terminated = coverage > self.termination_coverage
        self._terminated = terminated
        reward = float(np.clip(coverage / SUCCESS_THRESHOLD, 0.0, 1.0))
        return (
            self._observation(block_pose),
            reward,
            terminated,
            False,
            self._info(block_pose, coverage),
        )

    def render(self) -> np.ndarray | None:
        """Renders the table (goal, block, agent, walls, last target).

        Returns:
            ``(render_size, render_size, 3)`` uint8 RGB image, or None if `render_mode` is None.
        """
        if self.render_mode is None:
            gym.logger.warn("PushTEnv.render called with render_mode=None; nothing is rendered")
            return None
        if self._space is None:
            raise ResetNeeded("PushTEnv.render called before reset(); call reset() first")
        block_pose = self._block_pose()
        return render_pusht_frame(
            block_polygons=[
                tee_to_world(p, block_pose[:2], float(block_pose[2])) for p in (TEE_BAR, TEE_STEM)
            ],
            goal_polygons=[
                tee_to_world(p, GOAL_POSE[:2], float(GOAL_POSE[2])) for p in (TEE_BAR, TEE_STEM)
            ],
            agent_pos=np.array(self._agent.position),
            agent_radius=AGENT_RADIUS,
            walls=np.array(WALLS, dtype=np.float64),
            wall_radius=WALL_RADIUS,
            size=self.render_size,
            target=self._latest_action,
        )

    # --- planning access ----------------------------------------------------------------------
    def simulate(self, target: np.ndarray) -> np.ndarray:
        """Physics only: one control step (10 substeps) towards ``target``, for planners.

        The same dynamics as `step`, without the coverage, observation, info or termination
        bookkeeping (about 3x faster); the terminated flag is left as it is.

        Args:
            target: ``(2,)`` target agent position in px (finite; clipped to the box).

        Returns:
            ``(3,)`` float64 block pose after the step (origin x, y px, unwrapped angle rad).
        """
        if self._space is None:
            raise ResetNeeded("PushTEnv.simulate called before reset(); call reset() first")
        target = np.asarray(target, dtype=np.float64)
        if not np.isfinite(target).all():
            raise ValueError(f"target must be finite (no NaN/inf), got {target}")
        self._simulate(target)
        return self._block_pose()

    def get_state(self) -> np.ndarray:
        """Returns the full simulator state (see the class docstring, Simulator state).

        Returns:
            ``(10,)`` float64 ``[ax, ay, avx, avy, bx, by, angle, bvx, bvy, bw]``.
        """
        if self._space is None:
            raise ResetNeeded("PushTEnv.get_state called before reset(); call reset() first")
        agent, block = self._agent, self._block
        return np.array(
            [
                *agent.position,
                *agent.velocity,
                *block.position,
                block.angle,
                *block.velocity,
                block.angular_velocity,
            ]
        )

    def set_state(self, state: np.ndarray) -> None:
        """Restores a state from `get_state` (rebuilds the space, runs no physics step).

        Clears the terminated flag, so stepping can continue from the restored state.

        Args:
            state: ``(10,)`` array as returned by `get_state`.
        """
        state = finite_vector(state, SIM_STATE_DIM, "state")
        self._build_space()
        agent, block = self._agent, self._block
        agent.position = (state[0], state[1])
        agent.velocity = (state[2], state[3])
        # Angle before position, so that the origin lands exactly on the saved one.
        block.angle = state[6]
        block.position = (state[4], state[5])
        block.velocity = (state[7], state[8])
        block.angular_velocity = state[9]
        self._terminated = False
