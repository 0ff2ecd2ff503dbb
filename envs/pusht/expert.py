"""A scripted Push-T expert that plans pushes with look-ahead rollouts in a copy of the physics."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pymunk
import shapely

from kan_policy.envs.pusht.env import (
    AGENT_RADIUS,
    BLOCK_MASS,
    GOAL_POSE,
    SUCCESS_THRESHOLD,
    TEE_BAR,
    TEE_OUTLINE,
    WALL_RADIUS,
    WORKSPACE_SIZE,
    PushTEnv,
    block_goal_coverage,
    tee_to_world,
)
from kan_policy.envs.pusht.tracking import tracking_targets

# The block rotates about its centre of gravity (block-local px), as DP sets it.
_COG_LOCAL = np.array([0.0, 45.0])
# Agent centres stay this far inside the walls (wall line 5/506 + wall radius + agent radius).
_LOW = 5.0 + WALL_RADIUS + AGENT_RADIUS + 1.0
_HIGH = 506.0 - WALL_RADIUS - AGENT_RADIUS - 1.0
_TEE = shapely.Polygon(TEE_OUTLINE)
# Near the goal, 1 px of offset costs ~2.7% coverage and 1 degree ~2.0%, so 1 rad ~ 110 px.
_ANGLE_WEIGHT = 110.0
# The block's moment of inertia as the env builds it (DP counts the bar's moment twice).
_BLOCK_MOMENT = 2.0 * pymunk.moment_for_poly(BLOCK_MASS, TEE_BAR.tolist())
# No pose with a larger `_pose_error` has coverage > 0.95 (max 0.934 at 8 px in 20k samples).
_SUCCESS_POSSIBLE = 10.0
# Agent centres closer than this to the T count as touching it (6 px of slack).
_TOUCHING = AGENT_RADIUS + 6.0


@dataclass(frozen=True)
class _Push:
    """A candidate push: start point, direction and length, all in world px."""

    start: np.ndarray  # (2,) agent position where the push starts
    direction: np.ndarray  # (2,) unit vector
    length: float
    peak_speed: float  # px per control step
    needs_approach: bool
    gap: float  # px travelled before the agent touches the T

    def shortened(self, fraction: float) -> _Push:
        """The same push, going only ``fraction`` of its depth past first contact."""
        length = self.gap + fraction * max(self.length - self.gap, 0.0)
        return dataclasses.replace(self, length=length)


@dataclass(frozen=True)
class _Plan:
    """A scored plan: predicted cost, the targets to execute, and the push it ends with."""

    cost: float
    targets: list[np.ndarray]
    push: _Push | None  # None for a retreat


class PushTExpert:
    """Scripted Push-T expert: look-ahead push selection, minimum-jerk motion, human-like variety.

    How it works. The expert repeats a *decide, then execute open-loop* cycle:

    1. **Candidates.** About a third of the candidate pushes come from a quasi-static,
       frictionless contact model (`_model_corrections`): for every point of a 5 px grid on the
       T's outline it predicts, in closed form, how far a push along the inward normal should
       go to best cancel the pose error, and keeps the points with the smallest predicted
       residual (plus a little random jitter). The rest are random: a random outline point and
       a direction within ±35° of its inward normal, with a length that shrinks with the
       error; when the agent already touches the T, half of them "continue from here".
    2. **Plans.** A candidate that starts away from the agent gets an approach path around the
       T: straight if that keeps clear of the T, otherwise along the T's outline inflated by
       the agent radius + 8 px, usually the shorter way round (the longer one with a
       probability that grows as both become similar), shortcut where clear and
       corner-smoothed (Chaikin). The path is timed with a minimum-jerk profile (bell-shaped
       speed, zero at both ends) with a little Ornstein-Uhlenbeck (low-pass) noise that fades
       out at both ends, followed by a 1-2 step pause. The push itself is a straight
       minimum-jerk stroke plus one still step. The agent is PD-driven and lags a commanded
       path by ~2 steps at speed (tens of px, enough to clip the T on every approach), so the
       targets are solved for (`tracking_targets`): the agent lands on the planned path, and
       the target sequence continues smoothly from the targets already sent.
    3. **Look-ahead.** Every plan is executed in a private copy of the physics (a second
       `PushTEnv` restored with `set_state` from the true simulator state, stepped with
       `simulate`), so what is scored is what will happen. Cost (`_pose_cost`): 0.3 x the
       pose error ``|centre-of-gravity offset| px + 110 px/rad * |angle error|`` plus 50 x
       the coverage deficit ``1 - coverage`` (the pose error alone ranks near-goal poses badly:
       some of error 6 reach coverage 0.95, others of error 4 do not), plus a small per-step
       cost that fades out near the goal; a plan that reaches the env's termination coverage
       (0.95 = success by default; an env made with a higher one gets demonstrations that push
       the T past the threshold: measured no better for training, see README) wins outright,
       the quickest first. If no plan beats the current pose, a fresh batch is drawn (up to 3
       batches); then shallower versions (60 / 35 / 15 % of the depth past contact) of the
       most promising pushes are tried, because near the goal the good pushes tend to
       overshoot; if still nothing improves and the agent touches the T, it backs off 20 px
       instead of making the pose worse, and decides again.
    4. **Choice.** Among plans within ``tie_margin`` (scaled down near the goal) of the best
       one it picks at random, so episodes differ in which side and which edge the T is pushed
       from (multimodal data), then executes the chosen plan's targets one per step and
       decides again.

    Per-episode randomness (seeded by ``seed``): movement speed (0.8-1.25x), pauses, candidate
    sampling, way round the T, near-tie choices and the path noise. No white noise is ever
    added per step, and strokes are noise-free so the final alignment stays precise.

    The expert reads the privileged simulator state (``env.unwrapped.get_state()``), so it works
    for both observation types (``KP/PushT-v0`` and ``KP/PushTKeypoints-v0``).

    Args:
        seed: Seed of the expert's random generator (None: fresh entropy).
        n_candidates: Pushes scored per decision.
        tie_margin: Plans within this cost margin (px-equivalent) of the best are equally
            likely.

    Example:
        >>> env = gym.make("KP/PushT-v0")
        >>> obs, _ = env.reset(seed=0)
        >>> expert = PushTExpert(seed=0)
        >>> expert.reset(env)
        >>> action = expert.act(obs, env)  # (2,) float32 target position in px
    """

    VERSION = "2"

    def __init__(self, seed: int | None = None, *, n_candidates: int = 32, tie_margin: float = 1.5):
        if isinstance(n_candidates, bool) or not isinstance(n_candidates, int) or n_candidates < 1:
            raise ValueError(f"n_candidates must be an int >= 1, got {n_candidates!r}")
        if not (isinstance(tie_margin, int | float) and tie_margin >= 0):
            raise ValueError(f"tie_margin must be a float >= 0, got {tie_margin!r}")
        self.n_candidates = n_candidates
        self.tie_margin = float(tie_margin)
        self._rng = np.random.default_rng(seed)
        self._planner = PushTEnv(obs_type="state")
        self._planner.reset(seed=0)
        self._queue: list[np.ndarray] = []
        self._sent: list[np.ndarray] = []  # the last two targets, oldest first
        self._speed = 1.0
        self._aim = SUCCESS_THRESHOLD

    # --- public API ---------------------------------------------------------------------------
    def reset(self, env: gym.Env) -> None:
        """Start a new episode (``env`` has just been reset); draws this episode's speed.

        Plans aim at the env's ``termination_coverage`` (>= the success threshold), so an
        env that ends episodes later makes the expert push the T further home.
        """
        self._aim = float(getattr(env.unwrapped, "termination_coverage", SUCCESS_THRESHOLD))
        self._queue = []
        self._sent = []
        self._speed = float(self._rng.uniform(0.8, 1.25))

    def act(self, obs: np.ndarray, env: gym.Env) -> np.ndarray:
        """Next target position.

        Args:
            obs: The env's observation (unused: the expert reads the privileged state).
            env: The env being controlled (any wrapper around `PushTEnv`).

        Returns:
            ``(2,)`` float32 target agent position in px.
        """
        del obs
        if not self._queue:
            self._decide(env.unwrapped.get_state())
        target = self._queue.pop(0)
        self._sent = [*self._sent[-1:], target]
        return target.astype(np.float32)

    # --- deciding -----------------------------------------------------------------------------
    def _decide(self, sim_state: np.ndarray) -> None:
        agent, block = sim_state[:2], sim_state[4:7]
        error = _pose_error(block)
        current = _pose_cost(block, block_goal_coverage(block))
        plans: list[_Plan] = []
        for _ in range(3):  # resample while no plan is predicted to improve on the current pose
            pushes = self._model_pushes(agent, block) + self._sample_pushes(agent, block, error)
            plans += [self._plan(push, sim_state, error) for push in pushes]
            if min(p.cost for p in plans) < current:
                break
        if min(p.cost for p in plans) >= current:
            # Near the goal the best pushes often overshoot: try shallower versions of them.
            promising = sorted(plans, key=lambda p: p.cost)[: self.n_candidates // 4]
            plans += [
                self._plan(p.push.shortened(f), sim_state, error)
                for p in promising
                for f in (0.6, 0.35, 0.15)
            ]
        best = min(p.cost for p in plans)
        if best >= current and _centre_gap(agent, block) < _TOUCHING:
            # Nothing improves: back off rather than make it worse, and decide again from there.
            plans = [self._retreat(sim_state, error)]
            best = plans[0].cost
        margin = self.tie_margin * min(1.0, error / 20.0)
        tied = [p for p in plans if p.cost <= best + margin]
        self._queue = list(tied[int(self._rng.integers(len(tied)))].targets)

    def _plan(self, push: _Push, sim_state: np.ndarray, error: float) -> _Plan:
        path = _stroke(push)
        if push.needs_approach:
            path = self._approach(sim_state[:2], push.start, sim_state[4:7]) + path
        targets = self._targets_for(path, sim_state)
        return _Plan(self._score(targets, sim_state, error), targets, push)

    def _retreat(self, sim_state: np.ndarray, error: float) -> _Plan:
        """Move the agent 20 px straight away from the nearest point of the T, then hold."""
        agent, block = sim_state[:2], sim_state[4:7]
        local_agent = _world_to_local(agent, block)
        away = _local_dir_to_world(local_agent - _nearest_outline_point(local_agent), block)
        away /= max(float(np.linalg.norm(away)), 1e-9)
        path = np.array([agent, np.clip(agent + 20.0 * away, _LOW, _HIGH)])
        targets = self._targets_for([*_resample_min_jerk(path, 4), path[-1]], sim_state)
        return _Plan(self._score(targets, sim_state, error), targets, None)

    def _model_pushes(self, agent: np.ndarray, block: np.ndarray) -> list[_Push]:
        """Pushes that the contact model of `_model_corrections` says correct the pose best."""
        rng = self._rng
        residual, depth, starts, inward = _model_corrections(block)
        usable = np.all((starts > _LOW) & (starts < _HIGH), axis=1) & (depth > 0.3)
        noisy = residual + rng.uniform(0, 1.0, len(residual))
        order = [i for i in np.argsort(noisy) if usable[i]]
        pushes = []
        for i in order[: self.n_candidates // 3]:
            length = 4.0 + depth[i] * float(rng.uniform(0.6, 1.1))
            peak = self._speed * (2.5 + 9.0 * min(1.0, depth[i] / 40.0))
            needs_approach = float(np.linalg.norm(starts[i] - agent)) > 3.0
            pushes.append(_Push(starts[i], inward[i], length, peak, needs_approach, 4.0))
        return pushes

    def _sample_pushes(self, agent: np.ndarray, block: np.ndarray, error: float) -> list[_Push]:
        rng = self._rng
        scale = float(np.clip(error, 2.0, 90.0))
        fine = error < 12.0
        pushes = []
        local_agent = _world_to_local(agent, block)
        gap = _centre_gap(agent, block)
        n_here = self.n_candidates // 2 if gap < _TOUCHING else 0
        for i in range(self.n_candidates):
            if i < n_here:
                nearest = _nearest_outline_point(local_agent)
                inward = _local_dir_to_world(nearest - local_agent, block)
                inward /= max(np.linalg.norm(inward), 1e-9)
                start = agent.copy()
                direction = _rotate(inward, math.radians(rng.uniform(-40, 40)))
                needs_approach = False
                extra = max(0.0, gap - AGENT_RADIUS)
            else:
                point, normal = _sample_outline_point(rng)
                offset = AGENT_RADIUS + 4.0
                start = tee_to_world((point + normal * offset)[None], block[:2], block[2])[0]
                if not (_LOW < start[0] < _HIGH and _LOW < start[1] < _HIGH):
                    continue
                inward = -_local_dir_to_world(normal, block)
                direction = _rotate(inward, math.radians(rng.uniform(-35, 35)))
                needs_approach = float(np.linalg.norm(start - agent)) > 3.0
                extra = 4.0
            length = extra + scale * float(rng.uniform(0.2, 1.3))
            peak = self._speed * (3.0 + 9.0 * min(1.0, error / 40.0)) * (0.8 if fine else 1.0)
            pushes.append(_Push(start, direction, length, peak, needs_approach, extra))
        return pushes

    def _score(
        self,
        targets: list[np.ndarray],
        sim_state: np.ndarray,
        error: float,
    ) -> float:
        """`_pose_cost` after executing ``targets`` from ``sim_state``, plus a cost per step.

        A plan that reaches success scores ``-1000 + steps``, so the quickest success wins.
        """
        planner = self._planner
        planner.set_state(sim_state)
        for k, target in enumerate(targets):
            pose = planner.simulate(target)
            # Only poses close to the goal can succeed: skip the polygon intersection elsewhere.
            close = _pose_error(pose) < _SUCCESS_POSSIBLE
            if close and block_goal_coverage(pose) > self._aim:
                return -1000.0 + k
        step_cost = 0.1 * min(1.0, error / 50.0)
        return _pose_cost(pose, block_goal_coverage(pose)) + step_cost * len(targets)

    # --- moving -------------------------------------------------------------------------------
    def _targets_for(self, path: list[np.ndarray], sim_state: np.ndarray) -> list[np.ndarray]:
        """Targets that put the agent on ``path`` (one point per step), kept on the table."""
        previous = np.array(self._sent) if self._sent else None
        targets = tracking_targets(np.array(path), sim_state[:2], sim_state[2:4], previous)
        return list(np.clip(targets, 0.0, float(WORKSPACE_SIZE)))

    def _approach(
        self,
        agent: np.ndarray,
        goal: np.ndarray,
        block: np.ndarray,
    ) -> list[np.ndarray]:
        path = self._path_around(agent, goal, block)
        length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
        peak = self._speed * float(self._rng.uniform(22.0, 32.0))
        n_steps = max(3, math.ceil(1.875 * length / peak))
        points = _resample_min_jerk(path, n_steps)
        points = points + self._ou_noise(n_steps, sigma=1.5)
        pause = int(self._rng.integers(1, 3))
        return [*points, *([goal] * pause)]

    def _path_around(
        self,
        start: np.ndarray,
        goal: np.ndarray,
        block: np.ndarray,
    ) -> np.ndarray:
        """Path from ``start`` to ``goal`` around the T, the shorter way round more often."""
        clearance = 8.0
        tee = shapely.Polygon(tee_to_world(TEE_OUTLINE, block[:2], block[2]))
        keep_out = tee.buffer(AGENT_RADIUS + clearance / 2)
        if not keep_out.intersects(shapely.LineString([start, goal])):
            return np.array([start, goal])
        ring = tee.buffer(AGENT_RADIUS + clearance, quad_segs=4).exterior
        total = ring.length
        s0 = ring.project(shapely.Point(start))
        s1 = ring.project(shapely.Point(goal))
        forward = (s1 - s0) % total
        backward = total - forward
        short_is_forward = forward <= backward
        ratio = min(forward, backward) / max(forward, backward, 1e-9)
        prefer_long = self._rng.random() < 0.5 * ratio**2
        go_forward = short_is_forward != prefer_long
        n = max(4, int((forward if go_forward else backward) / 10.0))
        offsets = np.linspace(0.0, forward if go_forward else -backward, n)
        ring_pts = np.array([ring.interpolate((s0 + o) % total).coords[0] for o in offsets])
        path = np.vstack([start, ring_pts, goal])
        path = _shortcut(path, keep_out)
        path = _chaikin(path, 2)
        return np.clip(path, _LOW, _HIGH)

    def _ou_noise(self, n: int, sigma: float) -> np.ndarray:
        rho = 0.85
        noise = np.zeros((n, 2))
        x = np.zeros(2)
        for k in range(n):
            x = rho * x + sigma * math.sqrt(1 - rho**2) * self._rng.standard_normal(2)
            noise[k] = x
        envelope = np.sin(np.pi * np.arange(1, n + 1) / (n + 1))[:, None]
        return noise * envelope


# --- geometry helpers -------------------------------------------------------------------------
def _model_corrections(block: np.ndarray) -> tuple[np.ndarray, ...]:
    """Best single push at every outline grid point under a quasi-static frictionless model.

    A push of depth ``d`` along the inward normal ``u`` at lever arm ``r`` (from the centre of
    gravity) moves the block by ``d k u / m`` and turns it by ``d k (r x u) / I``, with
    ``k = 1 / (1/m + (r x u)^2 / I)``. The depth that minimises the remaining weighted pose
    error has a closed form.

    Args:
        block: ``(3,)`` block pose (origin px, angle rad).

    Returns:
        ``(residual, depth, starts, inward)``: per grid point the predicted pose error after the
        push (px-equivalent), the depth (px), the agent start point ``(G, 2)`` 4 px clear of
        contact, and the push direction ``(G, 2)``.
    """
    cog = tee_to_world(_COG_LOCAL[None], block[:2], block[2])[0]
    need_p = _GOAL_COG - cog
    need_a = (GOAL_POSE[2] - block[2] + math.pi) % (2 * math.pi) - math.pi
    points = tee_to_world(_GRID_POINTS, block[:2], block[2])
    c, s = math.cos(block[2]), math.sin(block[2])
    inward = -_GRID_NORMALS @ np.array([[c, s], [-s, c]])
    lever = points - cog
    cross = lever[:, 0] * inward[:, 1] - lever[:, 1] * inward[:, 0]
    k = 1.0 / (1.0 / BLOCK_MASS + cross**2 / _BLOCK_MOMENT)
    move = inward * (k / BLOCK_MASS)[:, None]
    turn = k * cross / _BLOCK_MOMENT
    w2 = _ANGLE_WEIGHT**2
    depth = (move @ need_p + w2 * turn * need_a) / (np.sum(move**2, axis=1) + w2 * turn**2)
    depth = np.clip(depth, 0.0, 120.0)
    left = need_p - depth[:, None] * move
    residual = np.hypot(left[:, 0], left[:, 1]) + _ANGLE_WEIGHT * np.abs(need_a - depth * turn)
    starts = points - inward * (AGENT_RADIUS + 4.0)
    return residual, depth, starts, inward


def _pose_cost(block_pose: np.ndarray, coverage: float) -> float:
    """What plans minimise: pose error far from the goal, coverage deficit near it (px-equiv.).

    The pose error alone is a poor guide to coverage at the precision success needs (poses of
    error 6 reach coverage 0.95 while others of error 4 stay below 0.90), so the coverage
    deficit, at ~37 px-equivalents per unit near the goal, dominates once the T overlaps it.
    """
    return 0.3 * _pose_error(block_pose) + 50.0 * (1.0 - coverage)


def _centre_gap(agent: np.ndarray, block: np.ndarray) -> float:
    """Distance (px) from the agent's centre to the T; below `_TOUCHING` it (nearly) touches."""
    return float(_TEE.distance(shapely.Point(_world_to_local(agent, block))))


def _pose_error(block_pose: np.ndarray) -> float:
    """Centre-of-gravity distance (px) plus `_ANGLE_WEIGHT` times the wrapped angle error (rad)."""
    cog = tee_to_world(_COG_LOCAL[None], block_pose[:2], block_pose[2])[0]
    angle = (block_pose[2] - GOAL_POSE[2] + math.pi) % (2 * math.pi) - math.pi
    return float(np.linalg.norm(cog - _GOAL_COG) + _ANGLE_WEIGHT * abs(angle))


def _rotate(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _local_dir_to_world(v: np.ndarray, block: np.ndarray) -> np.ndarray:
    return _rotate(v, float(block[2]))


def _world_to_local(p: np.ndarray, block: np.ndarray) -> np.ndarray:
    return _rotate(p - block[:2], -float(block[2]))


_EDGES = list(zip(TEE_OUTLINE, np.roll(TEE_OUTLINE, -1, axis=0)))
_EDGE_LENGTHS = np.array([np.linalg.norm(b - a) for a, b in _EDGES])


def _outward_normal(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = (b - a) / np.linalg.norm(b - a)
    normal = np.array([d[1], -d[0]])
    mid = (a + b) / 2
    return normal if not _TEE.contains(shapely.Point(mid + normal)) else -normal


_NORMALS = [_outward_normal(a, b) for a, b in _EDGES]


def _outline_grid(spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``spacing`` px along each edge (kept clear of corners) and their normals."""
    points, normals = [], []
    for (a, b), normal, length in zip(_EDGES, _NORMALS, _EDGE_LENGTHS):
        n = max(1, int(length // spacing))
        margin = min(0.45, 6.0 / length)
        for t in np.linspace(margin, 1 - margin, n):
            points.append(a + t * (b - a))
            normals.append(normal)
    return np.array(points), np.array(normals)


_GRID_POINTS, _GRID_NORMALS = _outline_grid(5.0)
_GOAL_COG = tee_to_world(_COG_LOCAL[None], GOAL_POSE[:2], GOAL_POSE[2])[0]


def _sample_outline_point(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A point on the T outline (length-weighted, away from corners) and its outward normal."""
    i = int(rng.choice(len(_EDGES), p=_EDGE_LENGTHS / _EDGE_LENGTHS.sum()))
    a, b = _EDGES[i]
    margin = min(0.45, 8.0 / _EDGE_LENGTHS[i])
    t = rng.uniform(margin, 1 - margin)
    return a + t * (b - a), _NORMALS[i]


def _nearest_outline_point(local_point: np.ndarray) -> np.ndarray:
    ring = _TEE.exterior
    return np.array(ring.interpolate(ring.project(shapely.Point(local_point))).coords[0])


def _stroke(push: _Push) -> list[np.ndarray]:
    """Agent path of a minimum-jerk push, one point per step, ending with one still step."""
    n = max(2, math.ceil(1.875 * push.length / push.peak_speed))
    tau = np.arange(1, n + 1) / n
    s = push.length * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    targets = [push.start + si * push.direction for si in s]
    return [*targets, targets[-1]]


def _resample_min_jerk(path: np.ndarray, n_steps: int) -> np.ndarray:
    """Points along a polyline at minimum-jerk arc lengths, one per step ``1..n_steps``."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    tau = np.arange(1, n_steps + 1) / n_steps
    s = cum[-1] * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    return np.stack([np.interp(s, cum, path[:, 0]), np.interp(s, cum, path[:, 1])], axis=1)


def _shortcut(path: np.ndarray, keep_out: shapely.Geometry) -> np.ndarray:
    """Greedy string pulling: skip waypoints while the direct segment stays clear."""
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and keep_out.intersects(shapely.LineString([path[i], path[j]])):
            j -= 1
        out.append(path[j])
        i = j
    return np.array(out)


def _chaikin(path: np.ndarray, iterations: int) -> np.ndarray:
    """Corner cutting that keeps both end points."""
    for _ in range(iterations):
        if len(path) < 3:
            return path
        q = 0.75 * path[:-1] + 0.25 * path[1:]
        r = 0.25 * path[:-1] + 0.75 * path[1:]
        path = np.vstack([path[0], np.stack([q, r], axis=1).reshape(-1, 2)[1:-1], path[-1]])
    return path
