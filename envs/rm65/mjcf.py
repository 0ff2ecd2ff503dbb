"""The MJCF of the RM65-6F arm with a generic parallel gripper on a table, built from primitives.

Every body frame of the arm is the MDH frame of the same index (`kinematics.MDH`): body ``linkI``
sits at ``RotX(alpha_{I-1}) TransX(a_{I-1}) TransZ(d_I) RotZ(offset_I)`` in its parent and hinge
``jointI`` turns it about its local z, so MuJoCo's ``qpos`` equals the MDH joint angles. No RealMan
file (mesh or URDF) is used: the links are capsules from each frame's origin to the next one, the
joint housings cylinders along the joint axes.

Assumptions (not official data): centres of mass at the geometric centres of the link primitives,
inertias of those primitives at the official masses; a stiff, critically damped position servo
per joint (stiffness and armature below) under the URDF's torque limits, with gravity
compensated (as the real controller does; ``gravcomp``); the arm does not collide with itself
(its controller is responsible for that), only with the table and the objects. Gripper:
RealMan's gripper model is not public in a licensed form, so it is a generic parallel gripper:
a 0.06 x 0.11 x 0.05 m palm, two box fingers on coupled slide joints (0-0.04 m each, 0-80 mm
opening), one position actuator of ±40 N, and the TCP 0.13 m beyond the flange, between the
fingertips.
"""

from __future__ import annotations

import numpy as np

from kan_policy.envs.rm65.kinematics import (
    JOINT_EFFORT_LIMITS,
    JOINT_LIMITS,
    LINK_MASSES,
    MDH,
    N_JOINTS,
)

TIMESTEP = 0.005  # s, physics step
FINGER_STROKE = 0.04  # m per finger: the opening is 0 .. 2 * FINGER_STROKE
TCP_OFFSET = 0.13  # m along the flange's z axis
GRIPPER_FORCE = 40.0  # N
TABLE_HEIGHT = 0.75  # m, the table top is the world's z = 0 and the floor is this far below
#: Table top extent in the base frame, m: x_min, x_max, y_min, y_max.
TABLE_EXTENT = (-0.25, 0.85, -0.6, 0.6)
_SCENE_CAMERA = np.array([1.1, -0.9, 0.95])  # m: front right of the robot, looking at the table
_SCENE_TARGET = np.array([0.2, 0.0, 0.12])
_WRIST_CAMERA = np.array([-0.07, 0.0, 0.06])  # m, gripper frame: beside the palm
_WRIST_TARGET = np.array([0.0, 0.0, 0.25])
_SERVO_KP = np.array([1500.0, 1500.0, 800.0, 300.0, 300.0, 200.0])  # N m / rad
_SERVO_DAMPING_RATIO = 1.0
_ARMATURE = 0.1  # kg m^2, joint-side motor inertia (stabilises the stiff servo at 2 ms)
_LINK_RADII = (0.045, 0.045, 0.040, 0.035, 0.035, 0.035)  # m
_HOUSING_HALF_LENGTH = 0.05  # m
_PALM_HALF = (0.03, 0.055, 0.025)  # m
_PALM_MASS, _FINGER_MASS = 0.4, 0.05  # kg
_FINGER_HALF = (0.012, 0.006, 0.045)  # m: pad half sizes (x, y = thickness, z = length)
_FINGER_BASE = 2 * _PALM_HALF[2] + 0.005  # m beyond the flange, where the fingers start


def fmt(values: np.ndarray | tuple[float, ...]) -> str:
    """Numbers as an MJCF attribute value."""
    return " ".join(f"{float(v):.12g}" for v in values)


def _look_at(position: np.ndarray, target: np.ndarray, up: tuple = (0.0, 0.0, 1.0)) -> np.ndarray:
    """MJCF ``xyaxes`` (6,) of a camera at ``position`` looking at ``target``, ``up`` upwards."""
    forward = (target - position) / np.linalg.norm(target - position)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    return np.concatenate([right, np.cross(right, forward)])


def _quat_rot_x_then_z(alpha: float, theta: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of ``RotX(alpha) RotZ(theta)``."""
    qx = np.array([np.cos(alpha / 2), np.sin(alpha / 2), 0.0, 0.0])
    qz = np.array([np.cos(theta / 2), 0.0, 0.0, np.sin(theta / 2)])
    w1, x1, y1, z1 = qx
    w2, x2, y2, z2 = qz
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def _next_origin(row: int) -> np.ndarray:
    """Origin of MDH frame ``row + 2`` in frame ``row + 1`` (zero after the last frame)."""
    if row + 1 >= N_JOINTS:
        return np.zeros(3)
    a, alpha, d, _ = MDH[row + 1]
    return np.array([a, -np.sin(alpha) * d, np.cos(alpha) * d])


def _link_body(row: int, inner: str) -> str:
    a, alpha, d, offset = MDH[row]
    pos = np.array([a, -np.sin(alpha) * d, np.cos(alpha) * d])
    quat = _quat_rot_x_then_z(alpha, offset)
    i, radius, mass = row + 1, _LINK_RADII[row], LINK_MASSES[row]
    tip = _next_origin(row)
    housing = (
        f'<geom name="link{i}_housing" class="arm" type="cylinder" '
        f'size="{radius} {_HOUSING_HALF_LENGTH}" rgba="0.85 0.85 0.88 1"'
    )
    if np.linalg.norm(tip) > 1e-9:
        link = (
            f'<geom name="link{i}_link" class="arm" type="capsule" fromto="0 0 0 {fmt(tip)}" '
            f'size="{radius * 0.9}" mass="{mass}" rgba="0.92 0.92 0.94 1"/>'
        )
        housing += ' mass="0"/>'
    else:
        link = ""
        housing += f' mass="{mass}"/>'
    limit = JOINT_LIMITS[row]
    return (
        f'<body name="link{i}" pos="{fmt(pos)}" quat="{fmt(quat)}" gravcomp="1">'
        f'<joint name="joint{i}" type="hinge" axis="0 0 1" range="{-limit:.12g} {limit:.12g}" '
        f'armature="{_ARMATURE}" damping="0.5"/>'
        f"{housing}{link}{inner}</body>"
    )


def _gripper() -> str:
    px, py, pz = _PALM_HALF
    fx, fy, fz = _FINGER_HALF

    def finger(name: str, sign: int) -> str:
        return (
            f'<body name="{name}" pos="0 0 {_FINGER_BASE}" gravcomp="1">'
            f'<joint name="{name}_slide" type="slide" axis="0 {sign} 0" '
            f'range="0 {FINGER_STROKE}" damping="5" armature="0.01"/>'
            f'<geom name="{name}_pad" class="pad" type="box" size="{fx} {fy} {fz}" '
            f'pos="0 {sign * fy} {fz}" mass="{_FINGER_MASS}"/></body>'
        )

    return (
        f'<site name="flange" pos="0 0 0" size="0.008" rgba="1 0 0 1"/>'
        f'<body name="gripper" pos="0 0 0" gravcomp="1">'
        f'<geom name="palm" class="arm" type="box" size="{px} {py} {pz}" pos="0 0 {pz + 0.005}" '
        f'mass="{_PALM_MASS}" rgba="0.2 0.2 0.22 1"/>'
        f'<site name="tcp" pos="0 0 {TCP_OFFSET}" size="0.006" rgba="0 1 0 1"/>'
        f'<camera name="wrist" pos="{fmt(_WRIST_CAMERA)}" '
        f'xyaxes="{fmt(_look_at(_WRIST_CAMERA, _WRIST_TARGET, up=(-1.0, 0.0, 0.0)))}" fovy="80"/>'
        f"{finger('left_finger', 1)}{finger('right_finger', -1)}</body>"
    )


def arm_xml() -> str:
    """The ``base_link`` body (the MDH base frame at the world origin) with arm and gripper."""
    inner = _gripper()
    for row in reversed(range(N_JOINTS)):
        inner = _link_body(row, inner)
    return (
        '<body name="base_link" pos="0 0 0">'
        '<geom name="base" class="arm" type="cylinder" size="0.0535 0.1" pos="0 0 0.1" '
        'mass="1.862" rgba="0.85 0.85 0.88 1"/>'
        f"{inner}</body>"
    )


def actuators_xml() -> str:
    """Joint position servos (URDF torque limits) and the gripper's position actuator."""
    servos = "".join(
        f'<position name="servo{i + 1}" joint="joint{i + 1}" kp="{_SERVO_KP[i]}" '
        f'dampratio="{_SERVO_DAMPING_RATIO}" ctrlrange="{-JOINT_LIMITS[i]:.12g} '
        f'{JOINT_LIMITS[i]:.12g}" forcerange="{-JOINT_EFFORT_LIMITS[i]} '
        f'{JOINT_EFFORT_LIMITS[i]}"/>'
        for i in range(N_JOINTS)
    )
    gripper = (
        f'<position name="gripper" joint="left_finger_slide" kp="2000" dampratio="1" '
        f'ctrlrange="0 {FINGER_STROKE}" forcerange="{-GRIPPER_FORCE} {GRIPPER_FORCE}"/>'
    )
    return f"<actuator>{servos}{gripper}</actuator>"


def scene_xml(objects: str = "", assets: str = "", extra: str = "") -> str:
    """The full MJCF: table, floor, lights, scene camera, the arm, and the task's ``objects``.

    Args:
        objects: Task bodies, inserted into ``<worldbody>``.
        assets: Task materials and textures, inserted into ``<asset>``.
        extra: Further top-level elements (e.g. ``<contact>``, ``<equality>`` of the task).

    Contact classes: geoms of class ``arm``/``pad`` (contype 2, conaffinity 1) touch the table
    and objects but not each other; objects (the default: contype 1, conaffinity 3) touch all.
    """
    x0, x1, y0, y1 = TABLE_EXTENT
    center = ((x0 + x1) / 2, (y0 + y1) / 2)
    half = ((x1 - x0) / 2, (y1 - y0) / 2)
    return f"""<mujoco model="rm65_6f_scene">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual><global offwidth="640" offheight="480"/><quality shadowsize="1024"/></visual>
  <default>
    <geom contype="1" conaffinity="3" friction="1 0.01 0.001" solref="0.01 1"/>
    <default class="arm"><geom contype="2" conaffinity="1"/></default>
    <default class="pad"><geom contype="2" conaffinity="1" condim="4" friction="1.5 0.02 0.002"
      rgba="0.1 0.1 0.1 1"/></default>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
      rgb1="0.3 0.3 0.32" rgb2="0.25 0.25 0.27"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
    {assets}
  </asset>
  <worldbody>
    <light name="top" pos="0.3 0 1.5" dir="0 0 -1" diffuse="0.8 0.8 0.8" castshadow="false"/>
    <light name="side" pos="1.2 -0.8 1.0" dir="-1 0.6 -0.8" diffuse="0.4 0.4 0.4"
      castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 {-TABLE_HEIGHT}" material="floor"/>
    <geom name="table" type="box" size="{half[0]} {half[1]} 0.025"
      pos="{center[0]} {center[1]} -0.025" rgba="0.62 0.5 0.38 1"/>
    <camera name="scene" pos="{fmt(_SCENE_CAMERA)}" fovy="45"
      xyaxes="{fmt(_look_at(_SCENE_CAMERA, _SCENE_TARGET))}"/>
    {arm_xml()}
    {objects}
  </worldbody>
  <equality>
    <joint name="finger_coupling" joint1="right_finger_slide" joint2="left_finger_slide"
      solref="0.005 1"/>
  </equality>
  {actuators_xml()}
  {extra}
</mujoco>
"""


def open_box_xml(name: str, inner_half: float, height: float, wall: float, rgba: str) -> str:
    """Geoms of an open-top square box (floor + four walls), for a body at the box's floor centre.

    Args:
        name: Prefix of the geom names.
        inner_half: Half the inner side length, m.
        height: Wall height above the floor's top, m.
        wall: Wall and floor thickness, m.
        rgba: Colour.
    """
    h, o = height / 2, inner_half + wall / 2
    span = inner_half + wall
    walls = (
        (f"{o} 0 {h}", f"{wall / 2} {span} {h}"),
        (f"{-o} 0 {h}", f"{wall / 2} {span} {h}"),
        (f"0 {o} {h}", f"{span} {wall / 2} {h}"),
        (f"0 {-o} {h}", f"{span} {wall / 2} {h}"),
    )
    geoms = [
        f'<geom name="{name}_floor" type="box" size="{span} {span} {wall / 2}" '
        f'pos="0 0 {-wall / 2}" rgba="{rgba}"/>'
    ]
    geoms += [
        f'<geom name="{name}_wall{i}" type="box" size="{size}" pos="{pos}" rgba="{rgba}"/>'
        for i, (pos, size) in enumerate(walls)
    ]
    return "".join(geoms)
