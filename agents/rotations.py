"""Batched rotation conversions in torch: axis-angle <-> matrix <-> 6-D (Zhou et al., 2019).

All functions take any batch shape ``(*B, ...)``, keep dtype and device, and have no branches
on the data (smooth formulas, so they also run on CUDA without syncs). Matrices act on column
vectors (``x' = R x``). The 6-D layout is Diffusion Policy's (pytorch3d's
``matrix_to_rotation_6d``): the first two rows of ``R``, row 0 then row 1.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

#: Floor of the vector norms Gram-Schmidt divides by (a degenerate 6-D input stays finite).
_NORM_FLOOR = 1e-12


def _hat(vector: Tensor) -> Tensor:
    """``(*B, 3)`` -> the ``(*B, 3, 3)`` cross-product matrix ``[v]x``."""
    x, y, z = vector.unbind(-1)
    zero = torch.zeros_like(x)
    rows = (
        torch.stack([zero, -z, y], dim=-1),
        torch.stack([z, zero, -x], dim=-1),
        torch.stack([-y, x, zero], dim=-1),
    )
    return torch.stack(rows, dim=-2)


def axis_angle_to_matrix(axis_angle: Tensor) -> Tensor:
    """Rodrigues' formula: ``(*B, 3)`` rotation vectors (rad, any norm) -> ``(*B, 3, 3)``.

    ``R = I + sin(t)/t K + (1 - cos t)/t^2 K^2`` with ``K = [v]x``, ``t = |v|``; the two
    coefficients are written with ``sinc``, exact at ``t = 0``.
    """
    theta = torch.linalg.vector_norm(axis_angle, dim=-1)[..., None, None]
    hat = _hat(axis_angle)
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device)
    first = torch.sinc(theta / math.pi)  # sin(t) / t
    second = 0.5 * torch.sinc(theta / (2 * math.pi)).square()  # (1 - cos t) / t^2
    return eye + first * hat + second * (hat @ hat)


def matrix_to_quaternion(matrix: Tensor) -> Tensor:
    """``(*B, 3, 3)`` rotation matrices -> unit quaternions ``(*B, 4)`` as (w, x, y, z), w >= 0.

    Each of the four components gives a formula for all four; the one with the largest
    magnitude is used (Shepperd's method), which stays accurate near 180-degree turns.
    """
    m = matrix
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # 4 q_i^2 for i = w, x, y, z
    sq = torch.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22],
        dim=-1,
    )
    wx, wy, wz = (
        m[..., 2, 1] - m[..., 1, 2],
        m[..., 0, 2] - m[..., 2, 0],
        m[..., 1, 0] - m[..., 0, 1],
    )
    xy, xz, yz = (
        m[..., 1, 0] + m[..., 0, 1],
        m[..., 2, 0] + m[..., 0, 2],
        m[..., 2, 1] + m[..., 1, 2],
    )
    # Row i holds 4 q_i (w, x, y, z) (the names above: 4 times those products).
    candidates = torch.stack(
        [
            torch.stack([sq[..., 0], wx, wy, wz], dim=-1),
            torch.stack([wx, sq[..., 1], xy, xz], dim=-1),
            torch.stack([wy, xy, sq[..., 2], yz], dim=-1),
            torch.stack([wz, xz, yz, sq[..., 3]], dim=-1),
        ],
        dim=-2,
    )
    # / (4 |q_i|) = / (2 sqrt(4 q_i^2)): the quaternion, up to sign.
    candidates = candidates / (2 * sq.clamp_min(_NORM_FLOOR).sqrt())[..., None]
    best = sq.argmax(dim=-1)[..., None, None].expand(*sq.shape[:-1], 1, 4)
    quaternion = candidates.gather(-2, best).squeeze(-2)
    quaternion = quaternion / torch.linalg.vector_norm(quaternion, dim=-1, keepdim=True)
    return torch.where(quaternion[..., :1] < 0, -quaternion, quaternion)


def matrix_to_axis_angle(matrix: Tensor) -> Tensor:
    """The logarithm map: ``(*B, 3, 3)`` -> the canonical rotation vector ``(*B, 3)``, |v| <= pi.

    Via the quaternion with ``w >= 0``: ``t = 2 atan2(|q_xyz|, w)``,
    ``v = q_xyz t / sin(t / 2)``. At exactly pi both signs of the axis are the same rotation.
    """
    quaternion = matrix_to_quaternion(matrix)
    w, xyz = quaternion[..., :1], quaternion[..., 1:]
    half_angle = torch.atan2(torch.linalg.vector_norm(xyz, dim=-1, keepdim=True), w)
    # t / sin(t / 2) = 2 / sinc(t / (2 pi)) with t / (2 pi) <= 1/2: never divides by 0.
    return xyz * (2 / torch.sinc(half_angle / math.pi))


def matrix_to_rotation_6d(matrix: Tensor) -> Tensor:
    """``(*B, 3, 3)`` -> ``(*B, 6)``: the first two rows of the matrix."""
    return matrix[..., :2, :].reshape(*matrix.shape[:-2], 6)


def rotation_6d_to_matrix(rotation_6d: Tensor) -> Tensor:
    """``(*B, 6)`` -> ``(*B, 3, 3)``: Gram-Schmidt on the two rows, the third their cross product.

    Any input whose two 3-vectors are not parallel (nor zero) gives a proper rotation; the
    nearest one in the sense of Zhou et al.'s mapping, not of the Frobenius norm.
    """
    first, second = rotation_6d[..., :3], rotation_6d[..., 3:]
    row0 = first / torch.linalg.vector_norm(first, dim=-1, keepdim=True).clamp_min(_NORM_FLOOR)
    second = second - (row0 * second).sum(-1, keepdim=True) * row0
    row1 = second / torch.linalg.vector_norm(second, dim=-1, keepdim=True).clamp_min(_NORM_FLOOR)
    row2 = torch.linalg.cross(row0, row1, dim=-1)
    return torch.stack([row0, row1, row2], dim=-2)
