"""The 9 block keypoints of the Push-T keypoint observation.

Diffusion Policy (DP) picks its keypoints once by farthest-point sampling over a pygame raster of
the T with a seeded random start; its exact points depend on pygame's rasteriser and cannot be
reproduced without it. We use the same idea with a deterministic, rasteriser-free procedure, so the
points are ours (well spread over the T), not DP's exact ones.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely.geometry as sg


def farthest_point_keypoints(
    polygons: Sequence[np.ndarray], n_keypoints: int = 9, grid_step: float = 1.0
) -> np.ndarray:
    """Picks well-spread points inside a union of polygons by farthest-point sampling.

    The candidate set is the centres of a regular grid of ``grid_step`` px cells that fall inside
    the union. The first point is the candidate nearest to the union's centroid; each next point is
    the candidate farthest from all chosen ones (ties go to the lowest candidate index, so the
    result is deterministic).

    Args:
        polygons: Polygons, each an ``(V, 2)`` array of vertices in px (block-local coordinates).
        n_keypoints: Number of points to pick, ``>= 1``.
        grid_step: Candidate grid spacing in px, ``> 0``.

    Returns:
        ``(n_keypoints, 2)`` float64 array of points in px, in the polygons' coordinates.
    """
    if not isinstance(n_keypoints, int) or n_keypoints < 1:
        raise ValueError(f"n_keypoints must be a positive int, got {n_keypoints!r}")
    if not grid_step > 0:
        raise ValueError(f"grid_step must be > 0, got {grid_step!r}")
    shape = sg.MultiPolygon([sg.Polygon(np.asarray(p, dtype=np.float64)) for p in polygons])
    shape = shape.buffer(0)  # merge polygons sharing an edge into one valid region
    min_x, min_y, max_x, max_y = shape.bounds
    xs = np.arange(min_x + grid_step / 2, max_x, grid_step)
    ys = np.arange(min_y + grid_step / 2, max_y, grid_step)
    grid = np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1).reshape(-1, 2)
    import shapely  # local: the vectorised predicate lives in the top-level namespace

    candidates = grid[shapely.contains_xy(shape, grid[:, 0], grid[:, 1])]
    if len(candidates) < n_keypoints:
        raise ValueError(
            f"only {len(candidates)} grid points fall inside the polygons; "
            f"lower grid_step (got {grid_step}) or n_keypoints (got {n_keypoints})"
        )
    centroid = np.array(shape.centroid.coords[0])
    chosen = [int(np.argmin(np.linalg.norm(candidates - centroid, axis=1)))]
    min_dist = np.linalg.norm(candidates - candidates[chosen[0]], axis=1)
    for _ in range(n_keypoints - 1):
        nxt = int(np.argmax(min_dist))
        chosen.append(nxt)
        min_dist = np.minimum(min_dist, np.linalg.norm(candidates - candidates[nxt], axis=1))
    return candidates[chosen].copy()
