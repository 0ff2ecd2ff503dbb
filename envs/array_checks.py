"""Validation of array arguments that envs receive (actions, states, targets)."""

from __future__ import annotations

from typing import Any

import numpy as np


def finite_vector(value: Any, size: int, name: str) -> np.ndarray:
    """``value`` as a finite float64 vector of shape ``(size,)``.

    Raises:
        ValueError: Not numeric, another shape, or NaN/inf entries (the message names ``name``).
    """
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        msg = f"{name} must be a numeric array of shape ({size},), got {value!r}"
        raise ValueError(msg) from err
    if array.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite (no NaN/inf), got {array}")
    return array
