"""Headless OpenCV rasteriser for Push-T frames (no pygame, no window, no display)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from kan_policy.envs.pusht.task import WORKSPACE_SIZE

# DP's pygame colour names, as RGB.
BACKGROUND_RGB = (255, 255, 255)
GOAL_RGB = (144, 238, 144)  # LightGreen
BLOCK_RGB = (119, 136, 153)  # LightSlateGray
AGENT_RGB = (65, 105, 225)  # RoyalBlue
WALL_RGB = (211, 211, 211)  # LightGray
TARGET_RGB = (255, 0, 0)

_SHIFT_BITS = 4  # sub-pixel precision of cv2 drawing: coordinates in 1/16 px


def render_pusht_frame(
    block_polygons: Sequence[np.ndarray],
    goal_polygons: Sequence[np.ndarray],
    agent_pos: np.ndarray,
    agent_radius: float,
    walls: np.ndarray,
    wall_radius: float,
    size: int,
    target: np.ndarray | None = None,
) -> np.ndarray:
    """Draws one Push-T frame straight at ``size`` x ``size`` px (anti-aliased).

    Layering as DP: goal region, walls, block, agent, then a red cross at the last target. The
    picture is visually like DP's, not pixel-identical (DP draws with pygame at 512 px and
    downsizes with `cv2.resize`).

    Args:
        block_polygons: Block polygons, each ``(V, 2)`` world px.
        goal_polygons: Goal-region polygons, each ``(V, 2)`` world px.
        agent_pos: ``(2,)`` agent centre, world px.
        agent_radius: Agent radius, px.
        walls: ``(W, 2, 2)`` wall segment end points, world px.
        wall_radius: Wall half-thickness, px.
        size: Output side length, px (> 0).
        target: Optional ``(2,)`` last action target, world px.

    Returns:
        ``(size, size, 3)`` uint8 RGB image; row = world y, column = world x (scaled).
    """
    if size < 1:
        raise ValueError(f"size must be a positive int, got {size!r}")
    scale = size / WORKSPACE_SIZE
    fixed = float(1 << _SHIFT_BITS) * scale
    image = np.full((size, size, 3), BACKGROUND_RGB, dtype=np.uint8)

    def to_fixed(points: np.ndarray) -> np.ndarray:
        return np.round(np.asarray(points, dtype=np.float64) * fixed).astype(np.int32)

    for polygon in goal_polygons:
        cv2.fillPoly(image, [to_fixed(polygon)], GOAL_RGB, cv2.LINE_AA, _SHIFT_BITS)
    thickness = max(1, round(2 * wall_radius * scale))
    for a, b in np.asarray(walls):
        pa, pb = to_fixed(a), to_fixed(b)
        cv2.line(image, _pt(pa), _pt(pb), WALL_RGB, thickness, cv2.LINE_AA, _SHIFT_BITS)
    for polygon in block_polygons:
        cv2.fillPoly(image, [to_fixed(polygon)], BLOCK_RGB, cv2.LINE_AA, _SHIFT_BITS)
    centre = to_fixed(agent_pos)
    radius = round(agent_radius * fixed)
    cv2.circle(image, _pt(centre), radius, AGENT_RGB, -1, cv2.LINE_AA, _SHIFT_BITS)
    if target is not None:
        marker = (np.asarray(target, dtype=np.float64) * scale).astype(np.int32)
        cv2.drawMarker(
            image,
            _pt(marker),
            TARGET_RGB,
            markerType=cv2.MARKER_CROSS,
            markerSize=max(1, int(8 / 96 * size)),
            thickness=max(1, int(1 / 96 * size)),
        )
    return image


def _pt(point: np.ndarray) -> tuple[int, int]:
    """Converts a 2-vector to the python-int point tuple cv2 expects."""
    return int(point[0]), int(point[1])
