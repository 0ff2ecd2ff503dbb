"""Action representations of a policy's model, independent of the env it acts in.

A codec maps env actions ``(..., env_dim)`` (what ``env.step`` takes and datasets store) to the
model's actions ``(..., model_dim)`` (what the normalizer, the loss and the network see) and
back. :class:`Rotation6DCodec` is Diffusion Policy's ``rotation_rep: rotation_6d`` for
absolute-pose actions: axis-angle is discontinuous (one orientation has many vectors, and the
canonical one flips sign at pi), the 6-D representation of Zhou et al. (2019) is continuous.

Which entries of an env action are rotations comes from the task's action layout
(:func:`axis_angle_starts`): a :class:`~kan_policy.envs.task_registry.LayoutField` of 3 entries
whose unit names ``axis-angle`` (e.g. robomimic's ``eef_target_rot``, ``"rad (axis-angle, world
frame)"``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import torch
from torch import Tensor

from kan_policy.agents.rotations import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_rotation_6d,
    rotation_6d_to_matrix,
)

if TYPE_CHECKING:
    from kan_policy.envs.task_registry import LayoutField

#: The ``policy.action_rotation`` settings: the env's axis-angle as it is, or 6-D.
AXIS_ANGLE, ROTATION_6D = "axis_angle", "rotation_6d"
ACTION_ROTATIONS = (AXIS_ANGLE, ROTATION_6D)
#: What the unit of an axis-angle layout field names.
AXIS_ANGLE_UNIT_MARK = "axis-angle"
_AXIS_ANGLE_DIM, _ROTATION_6D_DIM = 3, 6


@runtime_checkable
class ActionCodec(Protocol):
    """A bijection (up to equivalent rotations) between env actions and model actions.

    Attributes:
        env_dim: Size of an env action.
        model_dim: Size of a model action.
    """

    env_dim: int
    model_dim: int

    def encode(self, action: Tensor) -> Tensor:
        """``(..., env_dim)`` env actions -> ``(..., model_dim)`` model actions (same dtype)."""
        ...

    def decode(self, model_action: Tensor) -> Tensor:
        """``(..., model_dim)`` model actions -> ``(..., env_dim)`` env actions (same dtype)."""
        ...

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible description (:func:`codec_from_dict` rebuilds the codec)."""
        ...


@dataclass(frozen=True)
class IdentityCodec:
    """The model acts in env actions (every task's default)."""

    env_dim: int

    @property
    def model_dim(self) -> int:
        """Equal to ``env_dim``."""
        return self.env_dim

    def encode(self, action: Tensor) -> Tensor:
        """``action`` itself."""
        return action

    def decode(self, model_action: Tensor) -> Tensor:
        """``model_action`` itself."""
        return model_action

    def to_dict(self) -> dict[str, Any]:
        """``{"kind": "identity", "env_dim": ...}``."""
        return {"kind": "identity", "env_dim": self.env_dim}


@dataclass(frozen=True)
class Rotation6DCodec:
    """Each axis-angle block (3 entries, rad) becomes the 6-D rotation in its place.

    The other entries pass through in order, so robomimic's per-arm ``[pos 3, axis-angle 3,
    gripper 1]`` becomes Diffusion Policy's ``[pos 3, rotation_6d 6, gripper 1]`` (two arms:
    20 of 14). :meth:`decode` orthonormalises the 6-D output (Gram-Schmidt) and returns the
    canonical rotation vector (norm <= pi, each entry within +-pi), which every action box of
    ours holds (robomimic's: +-2 pi).

    Args:
        env_dim: Size of an env action.
        rotation_starts: Index of the first entry of each axis-angle block, ascending.

    Raises:
        ValueError: No blocks, overlapping blocks or one that does not fit in ``env_dim``.
    """

    env_dim: int
    rotation_starts: tuple[int, ...]

    def __post_init__(self) -> None:
        starts = tuple(int(s) for s in self.rotation_starts)
        object.__setattr__(self, "rotation_starts", starts)
        if not starts:
            raise ValueError("Rotation6DCodec needs at least one axis-angle block")
        ends = [s + _AXIS_ANGLE_DIM for s in starts]
        if (
            starts[0] < 0
            or ends[-1] > self.env_dim
            or any(end > nxt for end, nxt in zip(ends, starts[1:]))
        ):
            raise ValueError(
                f"rotation_starts {list(starts)} must be ascending, non-overlapping blocks of "
                f"{_AXIS_ANGLE_DIM} within env_dim={self.env_dim}"
            )

    @property
    def model_dim(self) -> int:
        """``env_dim + 3`` per block."""
        return self.env_dim + (_ROTATION_6D_DIM - _AXIS_ANGLE_DIM) * len(self.rotation_starts)

    def _model_starts(self) -> tuple[int, ...]:
        grow = _ROTATION_6D_DIM - _AXIS_ANGLE_DIM
        return tuple(s + grow * i for i, s in enumerate(self.rotation_starts))

    def encode(self, action: Tensor) -> Tensor:
        """``(..., env_dim)`` -> ``(..., model_dim)``: each block axis-angle -> 6-D."""
        return _map_blocks(
            action,
            self.rotation_starts,
            _AXIS_ANGLE_DIM,
            lambda block: matrix_to_rotation_6d(axis_angle_to_matrix(block)),
        )

    def decode(self, model_action: Tensor) -> Tensor:
        """``(..., model_dim)`` -> ``(..., env_dim)``: each 6-D block -> canonical axis-angle."""
        return _map_blocks(
            model_action,
            self._model_starts(),
            _ROTATION_6D_DIM,
            lambda block: matrix_to_axis_angle(rotation_6d_to_matrix(block)),
        )

    def to_dict(self) -> dict[str, Any]:
        """``{"kind": "rotation_6d", "env_dim": ..., "rotation_starts": [...]}``."""
        return {
            "kind": ROTATION_6D,
            "env_dim": self.env_dim,
            "rotation_starts": list(self.rotation_starts),
        }


def _map_blocks(
    x: Tensor, starts: Sequence[int], width: int, convert: Callable[[Tensor], Tensor]
) -> Tensor:
    """``x`` with each ``x[..., s : s + width]`` replaced by ``convert`` of it."""
    pieces, previous = [], 0
    for start in starts:
        pieces += [x[..., previous:start], convert(x[..., start : start + width])]
        previous = start + width
    pieces.append(x[..., previous:])
    return torch.cat(pieces, dim=-1)


_CODECS = {"identity": IdentityCodec, ROTATION_6D: Rotation6DCodec}


def codec_from_dict(data: Mapping[str, Any]) -> ActionCodec:
    """Inverse of ``codec.to_dict()``.

    Raises:
        ValueError: Unknown kind or fields.
    """
    fields = dict(data)
    kind = fields.pop("kind", None)
    if kind not in _CODECS:
        raise ValueError(f"unknown action codec {kind!r}; known: {sorted(_CODECS)}")
    try:
        return _CODECS[kind](**fields)
    except TypeError as error:
        raise ValueError(f"action codec {kind!r}: {error}") from None


def axis_angle_starts(layout: Sequence[LayoutField]) -> tuple[int, ...]:
    """Offsets of the axis-angle blocks of a flat action layout.

    Args:
        layout: The action's layout fields in order (``name``, ``dim``, ``unit``).

    Returns:
        The index of the first entry of every field whose unit names ``axis-angle``.

    Raises:
        ValueError: Such a field does not have 3 entries.
    """
    starts, offset = [], 0
    for field in layout:
        if AXIS_ANGLE_UNIT_MARK in field.unit:
            if field.dim != _AXIS_ANGLE_DIM:
                raise ValueError(
                    f"action field {field.name!r} is axis-angle ({field.unit!r}) but has "
                    f"{field.dim} entries, not {_AXIS_ANGLE_DIM}"
                )
            starts.append(offset)
        offset += field.dim
    return tuple(starts)


def codec_for_layout(action_rotation: str, layout: Sequence[LayoutField]) -> ActionCodec:
    """The codec of a ``policy.action_rotation`` setting for an action layout.

    Args:
        action_rotation: One of :data:`ACTION_ROTATIONS`.
        layout: The task's action layout fields (:attr:`TaskSpec.action`).

    Raises:
        ValueError: An unknown setting, or ``rotation_6d`` for a layout without axis-angle
            blocks (the message lists the layout).
    """
    env_dim = sum(field.dim for field in layout)
    if action_rotation == AXIS_ANGLE:
        return IdentityCodec(env_dim)
    if action_rotation != ROTATION_6D:
        raise ValueError(f"must be one of {list(ACTION_ROTATIONS)}, got {action_rotation!r}")
    starts = axis_angle_starts(layout)
    if not starts:
        fields = ", ".join(f"{f.name} ({f.dim}, {f.unit})" for f in layout)
        raise ValueError(
            f"{ROTATION_6D} needs axis-angle rotations in the actions (a field whose unit names "
            f"{AXIS_ANGLE_UNIT_MARK!r}), but they are: {fields}; use {AXIS_ANGLE}"
        )
    return Rotation6DCodec(env_dim, starts)
