"""The RealMan RM65-6F arm's official data and forward kinematics from its modified-DH table.

Source: RealMan developer centre, "RM65 Series Parameters and D-H Model" (kinematic facts,
re-entered by hand; no RealMan file is used). Convention: modified DH (Craig),
``T_{i-1,i} = RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i + offset_i) TransZ(d_i)``; frame 0 is
the base frame (z up through joint 1), frame 6 the flange (z out of the flange). At zero joint
angles the arm points straight up. numpy only: the MJCF builder and the tests read these values.
"""

from __future__ import annotations

import numpy as np

#: Modified-DH rows ``(a_{i-1} m, alpha_{i-1} rad, d_i m, offset_i rad)`` of the RM65-6F (d6 =
#: 172.5 mm: the six-axis force sensor lengthens the last link; RM65-B has 144 mm).
MDH = np.array(
    [
        [0.0, 0.0, 0.2405, 0.0],
        [0.0, np.pi / 2, 0.0, np.pi / 2],
        [0.256, 0.0, 0.0, np.pi / 2],
        [0.0, np.pi / 2, 0.210, 0.0],
        [0.0, -np.pi / 2, 0.0, 0.0],
        [0.0, np.pi / 2, 0.1725, 0.0],
    ]
)
N_JOINTS = 6
#: Official joint ranges, rad (±178, ±130, ±135, ±178, ±128, ±360 deg).
JOINT_LIMITS = np.deg2rad([178.0, 130.0, 135.0, 178.0, 128.0, 360.0])
#: Official maximum joint speeds, rad/s (180, 180, 225, 225, 225, 225 deg/s).
JOINT_SPEED_LIMITS = np.deg2rad([180.0, 180.0, 225.0, 225.0, 225.0, 225.0])
#: Joint torque limits, N m (the effort limits of RealMan's RM65-6F URDF).
JOINT_EFFORT_LIMITS = np.array([60.0, 60.0, 30.0, 10.0, 10.0, 10.0])
#: Official link masses J1..J6, kg (the official dynamics table).
LINK_MASSES = np.array([1.51, 1.653, 0.726, 0.671, 0.647, 0.107])
#: Official working radius of the 6F version (shoulder to flange, arm stretched), m.
REACH = 0.6385


def mdh_transform(a: float, alpha: float, d: float, theta: float) -> np.ndarray:
    """One modified-DH link transform ``RotX(alpha) TransX(a) RotZ(theta) TransZ(d)``, (4, 4)."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def link_frames(q: np.ndarray) -> np.ndarray:
    """Poses of MDH frames 1..6 in the base frame at joint angles ``q`` (6,) rad: (6, 4, 4)."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (N_JOINTS,):
        raise ValueError(f"q must have shape ({N_JOINTS},), got {q.shape}")
    frames, pose = [], np.eye(4)
    for (a, alpha, d, offset), angle in zip(MDH, q):
        pose = pose @ mdh_transform(a, alpha, d, angle + offset)
        frames.append(pose)
    return np.stack(frames)


def flange_pose(q: np.ndarray) -> np.ndarray:
    """Pose of the flange (MDH frame 6) in the base frame at joint angles ``q`` (6,) rad: (4, 4)."""
    return link_frames(q)[-1]
