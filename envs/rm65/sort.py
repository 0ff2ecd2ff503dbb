"""Sort: pick the one object on the table and place it into the box labelled with its shape."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from kan_policy.envs.rm65.arm_env import RM65Env
from kan_policy.envs.rm65.mjcf import TABLE_EXTENT, TABLE_HEIGHT, fmt, open_box_xml
from kan_policy.envs.rm65.task import SORT_CONTROL_HZ, SORT_SHAPES

#: Half sizes (x, y, z) of each object's bounding box, m; the z half size is its rest height.
OBJECT_HALF_SIZES = {
    "cuboid": (0.03, 0.0175, 0.02),
    "cylinder": (0.02, 0.02, 0.03),
    "cone": (0.025, 0.025, 0.03),
    "cube": (0.02, 0.02, 0.02),
}
OBJECT_MASS = 0.06  # kg
#: Object start: centre (x, y) m, uniform half ranges (m), yaw uniform in [-pi, pi).
OBJECT_START = np.array([0.33, 0.0])
OBJECT_START_RANGE = np.array([0.035, 0.06])
#: The four box slots (x, y) m and their jitter (m, uniform per axis).
BOX_SLOTS = np.array([[0.30, 0.22], [0.30, -0.22], [0.16, 0.30], [0.16, -0.30]])
BOX_JITTER = 0.015
BOX_INNER_HALF = 0.045  # m: 0.09 x 0.09 m inside
BOX_HEIGHT = 0.04  # m, walls above the box floor
BOX_WALL = 0.006  # m
LIFT_HEIGHT = 0.03  # m above its rest height: an object this high in the gripper is acquired
_PARKED = np.array([-0.6, 0.0, -TABLE_HEIGHT])  # m: unused objects wait on the floor behind it
_PARKED_SPACING = np.array([0.12, 0.0, 0.0])  # m
_BOX_COLOUR = "0.55 0.45 0.35 1"
_COLOURS = ("0.9 0.3 0.2 1", "0.2 0.7 0.3 1", "0.95 0.75 0.1 1", "0.6 0.3 0.8 1")


def _parked(index: int, shape: str) -> np.ndarray:
    """Where the object ``index`` rests while another one is on the table, m."""
    return _PARKED + index * _PARKED_SPACING + [0.0, 0.0, OBJECT_HALF_SIZES[shape][2]]


def _cone_vertices(radius: float, half_height: float, n: int = 16) -> str:
    angles = 2 * np.pi * np.arange(n) / n
    ring = [(radius * np.cos(a), radius * np.sin(a), -half_height) for a in angles]
    return " ".join(f"{v:.6g}" for p in [*ring, (0.0, 0.0, half_height)] for v in p)


def _object_geom(shape: str, name: str, rgba: str, *, label: bool = False) -> str:
    """A geom of ``shape`` (a label is a small flat visual copy)."""
    hx, hy, hz = (0.4 * v for v in OBJECT_HALF_SIZES[shape]) if label else OBJECT_HALF_SIZES[shape]
    extra = 'contype="0" conaffinity="0"' if label else f'mass="{OBJECT_MASS}"'
    if shape in ("cuboid", "cube"):
        geometry = f'type="box" size="{hx} {hy} {hz}"'
    elif shape == "cylinder":
        geometry = f'type="cylinder" size="{hx} {hz}"'
    else:
        geometry = f'type="mesh" mesh="cone{"_label" if label else ""}"'
    return f'<geom name="{name}" {geometry} {extra} rgba="{rgba}"/>'


def _label_body(slot: int, index: int, shape: str) -> str:
    """The label ``shape`` of box ``slot`` (shown only when it is the box's label)."""
    name, height = f"box{slot}_label_{shape}", 0.4 * OBJECT_HALF_SIZES[shape][2]
    geom = _object_geom(shape, f"{name}_geom", _COLOURS[index], label=True)
    return f'<body name="{name}" pos="0 0 {height}">{geom}</body>'


class RM65SortEnv(RM65Env):
    r"""Sort (the paper's Fig. 3b) on a simulated RealMan RM65-6F with a parallel gripper.

    ## Description
    One of four objects of similar size (a 0.06 x 0.035 x 0.04 m cuboid, a cylinder of radius
    0.02 m and height 0.06 m, a cone of base radius 0.025 m and height 0.06 m, a 0.04 m cube;
    0.06 kg each) lies on the table, and four open boxes (0.09 x 0.09 m inside, 0.04 m walls)
    stand around it, each labelled with one of the four shapes (a small copy of the shape on
    the box floor). The arm must pick the object and place it into the box whose label matches
    its shape. Base frame: x forward, y left, z up, origin at the robot base on the table top.
    The three stages the paper analyses (its Fig. 4) are reported per step in `info`.

    ## Action Space
    `Box(low, high, (7,), float32)`: TCP delta pose + gripper, as `RM65Env` documents.

    ## Observation Space
    `Dict` of float64 boxes (flattened in this order by the task registry
    after `RM65Env`'s proprioception, 49 entries):

    | Key           | Shape | Unit | Meaning |
    |---------------|-------|------|---------|
    | object_pos    | 3     | m    | object centre |
    | object_quat   | 4     | 1    | object orientation (w, x, y, z), w >= 0 |
    | object_shape  | 4     | 1    | one-hot: cuboid, cylinder, cone, cube |
    | box_pos       | 8     | m    | (x, y) of the four box centres, slot order |
    | box_labels    | 16    | 1    | per slot, one-hot of its label shape (as object_shape) |

    ## Rewards
    Sparse: 1.0 on the step that succeeds, else 0.0.

    ## Success Criteria
    The object rests (speed < 0.05 m/s) inside the matching box (its centre within the box's
    inner square and below the wall tops) and the gripper has let go of it (no finger pad
    touches it); `info["is_success"]` (= `placed`).

    ## Info
    `tcp_position` ((3,) m), `is_success`, `action_clipped` (bools), `object_position`
    ((3,) m), `shape_index` (int64: as `object_shape`), the stage flags `acquired` (the object
    was lifted 0.03 m while both finger pads touch it), `identified` (it was carried, so held,
    over the inner square of the matching box) and `placed` (success), each latched (true from
    the step it first held), and `failed` (bool).

    ## Starting State
    The arm at its home pose (TCP at (0.3, 0, 0.25) m pointing down, gripper open). The shape
    of ``reset(seed=s)`` is ``s % 4`` (40 consecutive test seeds: 10 of each; an unseeded reset
    draws it); the object's centre is drawn in (0.33 ± 0.035, 0 ± 0.06) m with a uniform yaw;
    the boxes stand at the slots (0.30, ±0.22) and (0.16, ±0.30) m ± 0.015 m per axis with a
    uniformly drawn assignment of labels. 0.2 s of physics settle the object.

    ## Episode End
    ### Termination
    Success, or failure: the object rests released in a box of another label, or leaves the
    table. Stepping after termination raises `gymnasium.error.ResetNeeded`.
    ### Truncation
    Never by the env; `gym.make` adds `TimeLimit(300)` (30 s at 10 Hz).

    ## Arguments
    Those of `RM65Env` (rendering only).

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": SORT_CONTROL_HZ}
    control_hz = SORT_CONTROL_HZ

    def _objects_xml(self) -> tuple[str, str, str]:
        hx, _, hz = OBJECT_HALF_SIZES["cone"]
        assets = (
            f'<mesh name="cone" vertex="{_cone_vertices(hx, hz)}"/>'
            f'<mesh name="cone_label" vertex="{_cone_vertices(0.4 * hx, 0.4 * hz)}"/>'
        )
        bodies = []
        for i, shape in enumerate(SORT_SHAPES):
            bodies.append(
                f'<body name="{shape}" pos="{fmt(_parked(i, shape))}">'
                f'<freejoint name="{shape}_free"/>'
                f"{_object_geom(shape, f'{shape}_geom', _COLOURS[i])}</body>"
            )
        for slot, (x, y) in enumerate(BOX_SLOTS):
            labels = "".join(_label_body(slot, i, shape) for i, shape in enumerate(SORT_SHAPES))
            walls = open_box_xml(f"box{slot}", BOX_INNER_HALF, BOX_HEIGHT, BOX_WALL, _BOX_COLOUR)
            pos = f"{x} {y} {BOX_WALL}"
            bodies.append(f'<body name="box{slot}" mocap="true" pos="{pos}">{walls}{labels}</body>')
        return "".join(bodies), assets, ""

    def _task_spaces(self) -> dict[str, spaces.Box]:
        n = len(SORT_SHAPES)
        return {
            "object_pos": spaces.Box(-np.inf, np.inf, (3,), np.float64),
            "object_quat": spaces.Box(-1.0, 1.0, (4,), np.float64),
            "object_shape": spaces.Box(0.0, 1.0, (n,), np.float64),
            "box_pos": spaces.Box(-1.0, 1.0, (2 * len(BOX_SLOTS),), np.float64),
            "box_labels": spaces.Box(0.0, 1.0, (n * len(BOX_SLOTS),), np.float64),
        }

    def _place_objects(self, rng: np.random.Generator) -> None:
        n = len(SORT_SHAPES)
        seed = self.reset_seed
        self._shape = int(seed % n) if seed is not None else int(rng.integers(n))
        self._labels = rng.permutation(n)
        self._boxes = BOX_SLOTS + rng.uniform(-BOX_JITTER, BOX_JITTER, BOX_SLOTS.shape)
        xy = OBJECT_START + rng.uniform(-OBJECT_START_RANGE, OBJECT_START_RANGE)
        yaw = rng.uniform(-np.pi, np.pi)
        for slot in range(len(BOX_SLOTS)):
            self.data.mocap_pos[self.model.body(f"box{slot}").mocapid[0], :2] = self._boxes[slot]
            for i, shape in enumerate(SORT_SHAPES):
                geom = self.model.geom(f"box{slot}_label_{shape}_geom").id
                self.model.geom_rgba[geom, 3] = float(i == self._labels[slot])  # show one label
        for i, shape in enumerate(SORT_SHAPES):
            qadr = self.model.jnt_qposadr[self.model.joint(f"{shape}_free").id]
            if i == self._shape:
                pose = [*xy, OBJECT_HALF_SIZES[shape][2], np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
            else:
                pose = [*_parked(i, shape), 1.0, 0.0, 0.0, 0.0]
            self.data.qpos[qadr : qadr + 7] = pose
        self._target_slot = int(np.flatnonzero(self._labels == self._shape)[0])
        self._stages = {"acquired": False, "identified": False, "placed": False}
        self._failed = False

    # --- the object and its stages --------------------------------------------------------------
    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre (3,) m and orientation quaternion (4,) (w >= 0) of this episode's object."""
        body = self.model.body(SORT_SHAPES[self._shape]).id
        quat = self.data.xquat[body].copy()
        return self.data.xpos[body].copy(), quat if quat[0] >= 0 else -quat

    def object_shape(self) -> str:
        """This episode's object shape."""
        return SORT_SHAPES[self._shape]

    def target_box(self) -> np.ndarray:
        """Centre (x, y) m of the box labelled with the object's shape."""
        return self._boxes[self._target_slot].copy()

    def object_held(self) -> bool:
        """Whether both finger pads touch the object."""
        return self._pad_contacts() == 2

    def _pad_contacts(self) -> int:
        """How many finger pads touch the object (0-2)."""
        geom = self.model.geom(f"{SORT_SHAPES[self._shape]}_geom").id
        pads = {self.model.geom(f"{side}_finger_pad").id for side in ("left", "right")}
        touching = set()
        for contact in self.data.contact[: self.data.ncon]:
            pair = {contact.geom1, contact.geom2}
            if geom in pair:
                touching |= pair & pads
        return len(touching)

    def _box_containing(self, position: np.ndarray) -> int | None:
        for slot, centre in enumerate(self._boxes):
            inside = np.all(np.abs(position[:2] - centre) <= BOX_INNER_HALF)
            if inside and position[2] < BOX_WALL + BOX_HEIGHT:
                return slot
        return None

    def _update_stages(self) -> bool:
        position, _ = self.object_pose()
        held = self._pad_contacts() == 2
        lifted = position[2] >= OBJECT_HALF_SIZES[self.object_shape()][2] + LIFT_HEIGHT
        stages = self._stages
        stages["acquired"] |= held and lifted
        over_target = np.all(np.abs(position[:2] - self.target_box()) <= BOX_INNER_HALF)
        stages["identified"] |= stages["acquired"] and held and bool(over_target)
        body = self.model.body(SORT_SHAPES[self._shape]).id
        resting = (
            float(np.linalg.norm(self.data.cvel[body][3:])) < 0.05 and self._pad_contacts() == 0
        )
        slot = self._box_containing(position)
        stages["placed"] |= resting and slot == self._target_slot
        x0, x1, y0, y1 = TABLE_EXTENT
        off_table = not (x0 <= position[0] <= x1 and y0 <= position[1] <= y1) or position[2] < 0
        return (resting and slot is not None and slot != self._target_slot) or off_table

    def _task_observation(self) -> dict[str, np.ndarray]:
        position, quat = self.object_pose()
        n = len(SORT_SHAPES)
        return {
            "object_pos": position,
            "object_quat": quat,
            "object_shape": np.eye(n)[self._shape],
            "box_pos": self._boxes.ravel().copy(),
            "box_labels": np.eye(n)[self._labels].ravel(),
        }

    def _task_info(self) -> dict[str, Any]:
        return {
            "object_position": self.object_pose()[0],
            "shape_index": np.int64(self._shape),
            **{key: np.bool_(value) for key, value in self._stages.items()},
            "failed": np.bool_(self._failed),
        }

    def _evaluate(self) -> tuple[bool, bool]:
        self._failed = self._update_stages()
        return self._stages["placed"], self._failed and not self._stages["placed"]
