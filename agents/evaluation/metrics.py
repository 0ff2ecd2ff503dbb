"""Trajectory metrics of the KAN Policy paper: curvature (eq. 11), DSJ (eq. 12), time, score.

All functions are pure numpy and take executed end-effector positions ``(N, 2)`` or ``(N, 3)``
sampled at the control period ``dt`` (seconds). 2-D positions are embedded as ``(x, y, 0)``.
A task with several end effectors (e.g. two arms) records ``(N, E, 2|3)``: E paths, which
:func:`trajectory_metrics` measures one by one (:func:`path_trajectory_metrics`) and combines
into one number per metric, the mean over the paths (:func:`combine_path_metrics`), as the
paper reports one value per episode.

Conventions:

* Derivatives are second-order central differences at the interior samples ``k = 1 … N-2``:
  ``v_k = (p_{k+1} - p_{k-1}) / (2 dt)``, ``a_k = (p_{k+1} - 2 p_k + p_{k-1}) / dt²``
  (identical to ``np.gradient`` in the interior; its one-sided edge values are not used). Jerk
  is the third forward difference ``np.diff(p, n=3) / dt³``. No smoothing is applied unless
  ``smoothing_sigma`` is given; then positions are first filtered with a Gaussian of that standard
  deviation in samples (``smoothing_sigma=3`` matches the paper authors' smoothness script).
* Curvature ``κ_k = ‖cross(a_k, v_k)‖ / (‖v_k‖³ + gamma)`` with ``gamma = v_ε³`` and ``v_ε``
  (``speed_epsilon``) a speed in length units per second, so ``gamma`` has units ``(length/s)³``.
* Degenerate input (too few samples, no motion, every sample excluded) gives ``NaN``, never ``inf``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from kan_policy.envs.task_registry import TaskSpec

DsjNormalisation = Literal["path_length", "amplitude", "peak_speed"]
DSJ_NORMALISATIONS: tuple[str, ...] = ("path_length", "amplitude", "peak_speed")
_RELATIVE_AMPLITUDE_FLOOR = 1e-9


@dataclass(frozen=True)
class MetricResult:
    """A scalar metric with its unit and the sample bookkeeping behind it.

    Attributes:
        name: Metric name, e.g. ``"curvature"``.
        value: The value (``NaN`` for degenerate input).
        unit: Unit of ``value``, e.g. ``"1/px"``, ``"s"`` or ``"1"`` (dimensionless).
        n_samples: Number of samples that entered ``value``.
        n_excluded: Candidate samples left out (speed gate, zero speed with ``gamma = 0``).
        settings: Parameters the value depends on, with their units (``gamma``, ``gamma_unit``…).
    """

    name: str
    value: float
    unit: str
    n_samples: int
    n_excluded: int = 0
    settings: Mapping[str, float | str] = field(default_factory=dict)

    @property
    def is_nan(self) -> bool:
        """Whether the value is undefined (degenerate input)."""
        return math.isnan(self.value)

    @property
    def excluded_fraction(self) -> float:
        """Fraction of candidate samples that were excluded (``NaN`` when there were none)."""
        total = self.n_samples + self.n_excluded
        return self.n_excluded / total if total else math.nan


@dataclass(frozen=True)
class TrajectoryMetricSettings:
    """Physical parameters of the smoothness metrics for one task.

    Attributes:
        length_unit: Unit of the positions, e.g. ``"px"`` (planar tasks) or ``"m"`` (robots).
        speed_epsilon: ``v_ε`` in ``length_unit``/s; the curvature regulariser is ``gamma = v_ε³``.
        min_speed: Speed gate in ``length_unit``/s for the speed-gated curvature.
        smoothing_sigma: Gaussian smoothing in samples applied before differentiating, or ``None``.
    """

    length_unit: str
    speed_epsilon: float
    min_speed: float
    smoothing_sigma: float | None = None

    def __post_init__(self) -> None:
        _check_length_unit(self.length_unit)
        _check_non_negative("speed_epsilon", self.speed_epsilon)
        _check_non_negative("min_speed", self.min_speed)
        _check_smoothing_sigma(self.smoothing_sigma)


# ----------------------------------------------------------------------------------------------
# Input checks
# ----------------------------------------------------------------------------------------------


def _check_length_unit(length_unit: object) -> str:
    if not isinstance(length_unit, str) or not length_unit:
        raise TypeError(
            f"length_unit must be a non-empty string such as 'px' or 'm', got {length_unit!r}"
        )
    return length_unit


def _check_real(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


def _check_positive(name: str, value: object) -> float:
    value = _check_real(name, value)
    if value <= 0:
        raise ValueError(f"{name} must be > 0, got {value}")
    return value


def _check_non_negative(name: str, value: object) -> float:
    value = _check_real(name, value)
    if value < 0:
        raise ValueError(f"{name} must be >= 0, got {value}")
    return value


def _check_smoothing_sigma(smoothing_sigma: object) -> float | None:
    return None if smoothing_sigma is None else _check_positive("smoothing_sigma", smoothing_sigma)


# For robot tasks in metres: about 1 % and 5 % of a typical peak end-effector speed (~0.2 m/s).
ROBOT_METRIC_SETTINGS = TrajectoryMetricSettings(
    length_unit="m", speed_epsilon=0.002, min_speed=0.01
)


def task_metric_settings(task: TaskSpec) -> TrajectoryMetricSettings:
    """The metric settings a registered task declares (length unit, ``v_ε``, speed gate)."""
    return TrajectoryMetricSettings(
        length_unit=task.length_unit, speed_epsilon=task.speed_epsilon, min_speed=task.min_speed
    )


def as_positions_3d(positions: ArrayLike) -> np.ndarray:
    """Validate positions and embed 2-D ones in 3-D.

    Args:
        positions: Executed positions, shape ``(N, 2)`` or ``(N, 3)``, finite.

    Returns:
        Float64 array of shape ``(N, 3)``; 2-D input gets ``z = 0``.

    Raises:
        ValueError: If the shape is not ``(N, 2|3)`` or a value is not finite.
    """
    array = np.asarray(positions, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] not in (2, 3):
        raise ValueError(f"positions must have shape (N, 2) or (N, 3), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError("positions must be finite (found NaN or inf)")
    if array.shape[1] == 2:
        array = np.concatenate([array, np.zeros((array.shape[0], 1))], axis=1)
    return array


# ----------------------------------------------------------------------------------------------
# Smoothing and derivatives
# ----------------------------------------------------------------------------------------------


def gaussian_smooth(positions: ArrayLike, sigma: float, truncate: float = 4.0) -> np.ndarray:
    """Gaussian-filter positions along time (same result as ``scipy.ndimage.gaussian_filter1d``).

    Edges use reflection ``(c b a | a b c | c b a)``, scipy's default ``mode="reflect"``.

    Args:
        positions: Array of shape ``(N, D)``.
        sigma: Standard deviation of the kernel in samples, > 0.
        truncate: Kernel half-width in standard deviations.

    Returns:
        Smoothed float64 array of shape ``(N, D)``.
    """
    sigma = _check_positive("sigma", sigma)
    array = np.asarray(positions, dtype=np.float64)
    if array.ndim != 2:
        raise ValueError(f"positions must have shape (N, D), got {array.shape}")
    radius = int(truncate * sigma + 0.5)
    offsets = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (offsets / sigma) ** 2)
    kernel /= kernel.sum()
    padded = np.pad(array, ((radius, radius), (0, 0)), mode="symmetric")
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * radius + 1, axis=0)
    return windows @ kernel


def _prepared_positions(positions: ArrayLike, smoothing_sigma: float | None) -> np.ndarray:
    array = as_positions_3d(positions)
    sigma = _check_smoothing_sigma(smoothing_sigma)
    return array if sigma is None else gaussian_smooth(array, sigma)


def central_differences(positions: ArrayLike, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration by central differences at the interior samples.

    Args:
        positions: Positions, shape ``(N, 2|3)`` with ``N >= 3``.
        dt: Sampling period in seconds.

    Returns:
        ``(velocity, acceleration)``, each of shape ``(N - 2, 3)``, in length/s and length/s².
    """
    array = as_positions_3d(positions)
    dt = _check_positive("dt", dt)
    if array.shape[0] < 3:
        raise ValueError(f"central differences need N >= 3 positions, got {array.shape[0]}")
    velocity = (array[2:] - array[:-2]) / (2.0 * dt)
    acceleration = (array[2:] - 2.0 * array[1:-1] + array[:-2]) / dt**2
    return velocity, acceleration


def path_length(positions: ArrayLike) -> float:
    """Polyline length ``Σ ‖p_{k+1} - p_k‖`` in the positions' length unit."""
    array = as_positions_3d(positions)
    return float(np.linalg.norm(np.diff(array, axis=0), axis=1).sum())


# ----------------------------------------------------------------------------------------------
# Curvature (eq. 11)
# ----------------------------------------------------------------------------------------------


def local_curvature(
    positions: ArrayLike,
    dt: float,
    *,
    speed_epsilon: float = 0.0,
    smoothing_sigma: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample curvature ``‖cross(a, v)‖ / (‖v‖³ + v_ε³)`` at the interior samples.

    Args:
        positions: Positions, shape ``(N, 2|3)``.
        dt: Sampling period in seconds, > 0.
        speed_epsilon: ``v_ε`` in length/s (``gamma = v_ε³``); 0 gives the exact curvature.
        smoothing_sigma: Optional Gaussian smoothing in samples.

    Returns:
        ``(curvature, speed)``, each of shape ``(max(N - 2, 0),)``, in 1/length and length/s.
        Curvature is ``NaN`` where it is undefined (zero speed with ``v_ε = 0``).
    """
    array = _prepared_positions(positions, smoothing_sigma)
    dt = _check_positive("dt", dt)
    gamma = _check_non_negative("speed_epsilon", speed_epsilon) ** 3
    if array.shape[0] < 3:
        return np.empty(0), np.empty(0)
    velocity, acceleration = central_differences(array, dt)
    speed = np.linalg.norm(velocity, axis=1)
    turning = np.linalg.norm(np.cross(acceleration, velocity), axis=1)
    denominator = speed**3 + gamma
    curvature = np.full(speed.shape, np.nan)
    defined = denominator > 0
    curvature[defined] = turning[defined] / denominator[defined]
    curvature[~np.isfinite(curvature)] = np.nan
    return curvature, speed


def _curvature_settings(length_unit: str, speed_epsilon: float, **extra: float | str) -> dict:
    speed_epsilon = _check_non_negative("speed_epsilon", speed_epsilon)
    return {
        "speed_epsilon": speed_epsilon,
        "speed_epsilon_unit": f"{length_unit}/s",
        "gamma": speed_epsilon**3,
        "gamma_unit": f"({length_unit}/s)^3",
        **extra,
    }


def _reduce_curvature(
    name: str,
    positions: ArrayLike,
    dt: float,
    length_unit: str,
    speed_epsilon: float,
    smoothing_sigma: float | None,
    min_speed: float,
    arc_length_weighted: bool,
    settings: dict,
) -> MetricResult:
    length_unit = _check_length_unit(length_unit)
    curvature, speed = local_curvature(
        positions, dt, speed_epsilon=speed_epsilon, smoothing_sigma=smoothing_sigma
    )
    unit = f"1/{length_unit}"
    keep = np.isfinite(curvature) & (speed >= min_speed)
    n_kept = int(keep.sum())
    n_excluded = int(curvature.size - n_kept)
    moving = curvature.size > 0 and path_length(positions) > 0
    if not moving or n_kept == 0:
        return MetricResult(name, math.nan, unit, n_kept, n_excluded, settings)
    if arc_length_weighted:
        weights = speed[keep]
        total = weights.sum()
        value = float((curvature[keep] * weights).sum() / total) if total > 0 else math.nan
    else:
        value = float(curvature[keep].mean())
    return MetricResult(name, value, unit, n_kept, n_excluded, settings)


def mean_curvature(
    positions: ArrayLike,
    dt: float,
    *,
    length_unit: str,
    speed_epsilon: float = 0.0,
    smoothing_sigma: float | None = None,
) -> MetricResult:
    """Mean curvature of one trajectory, the paper's eq. (11): mean over samples of ``κ_k``.

    Args:
        positions: Executed positions, shape ``(N, 2|3)``, in ``length_unit``.
        dt: Control period in seconds.
        length_unit: Unit of the positions (``"px"``, ``"m"``, …).
        speed_epsilon: ``v_ε`` in ``length_unit``/s; ``gamma = v_ε³``.
        smoothing_sigma: Optional Gaussian smoothing in samples.

    Returns:
        Result in ``1/length_unit``; ``NaN`` if ``N < 3``, the path has zero length or every sample
        is undefined (zero speed with ``v_ε = 0``, counted in ``n_excluded``).
    """
    settings = _curvature_settings(length_unit, speed_epsilon)
    return _reduce_curvature(
        "curvature",
        positions,
        dt,
        length_unit,
        speed_epsilon,
        smoothing_sigma,
        min_speed=0.0,
        arc_length_weighted=False,
        settings=settings,
    )


def speed_gated_curvature(
    positions: ArrayLike,
    dt: float,
    *,
    length_unit: str,
    min_speed: float,
    speed_epsilon: float = 0.0,
    smoothing_sigma: float | None = None,
) -> MetricResult:
    """Mean curvature over the samples moving at least ``min_speed`` (others counted as excluded).

    Args:
        positions: Executed positions, shape ``(N, 2|3)``, in ``length_unit``.
        dt: Control period in seconds.
        length_unit: Unit of the positions.
        min_speed: Speed gate in ``length_unit``/s, >= 0.
        speed_epsilon: ``v_ε`` in ``length_unit``/s; ``gamma = v_ε³``.
        smoothing_sigma: Optional Gaussian smoothing in samples.

    Returns:
        Result in ``1/length_unit``; ``NaN`` when no sample passes the gate.
    """
    min_speed = _check_non_negative("min_speed", min_speed)
    settings = _curvature_settings(
        length_unit, speed_epsilon, min_speed=min_speed, min_speed_unit=f"{length_unit}/s"
    )
    return _reduce_curvature(
        "curvature_gated",
        positions,
        dt,
        length_unit,
        speed_epsilon,
        smoothing_sigma,
        min_speed=min_speed,
        arc_length_weighted=False,
        settings=settings,
    )


def arc_length_weighted_curvature(
    positions: ArrayLike,
    dt: float,
    *,
    length_unit: str,
    speed_epsilon: float = 0.0,
    smoothing_sigma: float | None = None,
) -> MetricResult:
    """Speed-weighted mean curvature ``Σ κ_k ‖v_k‖ / Σ ‖v_k‖`` (total turning per path length).

    Args:
        positions: Executed positions, shape ``(N, 2|3)``, in ``length_unit``.
        dt: Control period in seconds.
        length_unit: Unit of the positions.
        speed_epsilon: ``v_ε`` in ``length_unit``/s; ``gamma = v_ε³``.
        smoothing_sigma: Optional Gaussian smoothing in samples.

    Returns:
        Result in ``1/length_unit``; ``NaN`` for degenerate input.
    """
    settings = _curvature_settings(length_unit, speed_epsilon)
    return _reduce_curvature(
        "curvature_arc_weighted",
        positions,
        dt,
        length_unit,
        speed_epsilon,
        smoothing_sigma,
        min_speed=0.0,
        arc_length_weighted=True,
        settings=settings,
    )


# ----------------------------------------------------------------------------------------------
# Dimensionless squared jerk (eq. 12)
# ----------------------------------------------------------------------------------------------


def dimensionless_squared_jerk(
    positions: ArrayLike,
    dt: float,
    *,
    normalisation: DsjNormalisation = "path_length",
    smoothing_sigma: float | None = None,
) -> MetricResult:
    """Dimensionless squared jerk of one trajectory, the paper's eq. (12).

    ``J = Σ_k ‖j_k‖² dt`` with ``j = Δ³p / dt³`` and ``T = (N - 1) dt``; then

    * ``"path_length"`` (paper): ``J T⁵ / L²`` with ``L`` the polyline length;
    * ``"amplitude"`` (Hogan & Sternad 2009): ``J T⁵ / A²`` with ``A = ‖p_{N-1} - p_0‖``, the
      start-to-end distance of a point-to-point movement;
    * ``"peak_speed"`` (Balasubramanian et al. 2012/2015): ``J T³ / v_peak²`` with ``v_peak`` the
      largest central-difference speed.

    All three are independent of ``dt`` and of the length unit for a fixed sample sequence. A
    minimum-jerk straight reach gives 720 (path/amplitude) and 204.8 (peak speed) as ``N → ∞``.

    Args:
        positions: Executed positions, shape ``(N, 2|3)``.
        dt: Control period in seconds.
        normalisation: One of ``"path_length"``, ``"amplitude"``, ``"peak_speed"``.
        smoothing_sigma: Optional Gaussian smoothing in samples.

    Returns:
        Dimensionless result (unit ``"1"``); ``NaN`` if ``N < 4``, the path has zero length or the
        normaliser is zero (an amplitude below ``1e-9`` of the path length counts as zero).
    """
    if normalisation not in DSJ_NORMALISATIONS:
        raise ValueError(
            f"normalisation must be one of {DSJ_NORMALISATIONS}, got {normalisation!r}"
        )
    array = _prepared_positions(positions, smoothing_sigma)
    dt = _check_positive("dt", dt)
    settings = {"normalisation": normalisation, "dt": dt, "dt_unit": "s"}
    n = array.shape[0]
    if n < 4:
        return MetricResult("dsj", math.nan, "1", 0, 0, settings)
    jerk = np.diff(array, n=3, axis=0) / dt**3
    squared_jerk = float((np.linalg.norm(jerk, axis=1) ** 2).sum() * dt)
    duration = (n - 1) * dt
    length = path_length(array)
    if normalisation == "peak_speed":
        velocity, _ = central_differences(array, dt)
        scale = float(np.linalg.norm(velocity, axis=1).max()) ** 2
        factor = duration**3
    elif normalisation == "path_length":
        scale, factor = length**2, duration**5
    else:
        amplitude = float(np.linalg.norm(array[-1] - array[0]))
        # A loop that returns to its start has no amplitude; rounding must not fake one.
        amplitude = amplitude if amplitude > _RELATIVE_AMPLITUDE_FLOOR * length else 0.0
        scale, factor = amplitude**2, duration**5
    if not (length > 0 and scale > 0):
        return MetricResult("dsj", math.nan, "1", jerk.shape[0], 0, settings)
    value = squared_jerk * factor / scale
    value = value if math.isfinite(value) else math.nan
    return MetricResult("dsj", value, "1", jerk.shape[0], 0, settings)


# ----------------------------------------------------------------------------------------------
# Time, success and score
# ----------------------------------------------------------------------------------------------


def steps_until_success(success_flags: ArrayLike, max_steps: int) -> int:
    """Env steps until the first success (inclusive), or ``max_steps`` for a failed episode.

    Args:
        success_flags: Per-step success flags, shape ``(T,)`` with ``T <= max_steps``; entry
            ``t`` is the flag after step ``t + 1``.
        max_steps: The episode cap in steps, > 0.

    Returns:
        Number of steps in ``[1, max_steps]``.
    """
    flags = np.asarray(success_flags)
    if flags.ndim != 1:
        raise ValueError(f"success_flags must have shape (T,), got {flags.shape}")
    if (
        isinstance(max_steps, bool)
        or not isinstance(max_steps, (int, np.integer))
        or max_steps <= 0
    ):
        raise ValueError(f"max_steps must be a positive int, got {max_steps!r}")
    if flags.size > max_steps:
        raise ValueError(f"success_flags has {flags.size} steps, more than max_steps={max_steps}")
    hits = np.flatnonzero(flags.astype(bool))
    return int(hits[0]) + 1 if hits.size else int(max_steps)


def execution_time(n_steps: int, dt: float) -> MetricResult:
    """Execution time ``n_steps * dt`` in seconds (steps until success, or the cap on failure).

    Args:
        n_steps: Number of env steps, >= 0.
        dt: Control period in seconds.

    Returns:
        Result in ``"s"``.
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
        raise ValueError(f"n_steps must be a non-negative int, got {n_steps!r}")
    dt = _check_positive("dt", dt)
    return MetricResult("execution_time", n_steps * dt, "s", int(n_steps), 0, {"dt": dt})


def mean_score(episode_rewards: Sequence[ArrayLike]) -> float:
    """Diffusion Policy's ``test/mean_score``: mean over episodes of each episode's max reward.

    Args:
        episode_rewards: One reward sequence ``(T_i,)`` per episode, at least one episode.

    Returns:
        The mean of per-episode maxima (dimensionless).
    """
    if len(episode_rewards) == 0:
        raise ValueError("episode_rewards must hold at least one episode")
    maxima = []
    for index, rewards in enumerate(episode_rewards):
        array = np.asarray(rewards, dtype=np.float64)
        if array.ndim != 1 or array.size == 0:
            raise ValueError(f"episode_rewards[{index}] must have shape (T,), got {array.shape}")
        maxima.append(array.max())
    return float(np.mean(maxima))


def end_effector_paths(positions: ArrayLike) -> tuple[np.ndarray, ...]:
    """The end-effector paths of an episode's positions.

    Args:
        positions: ``(N, 2|3)`` (one end effector) or ``(N, E, 2|3)`` (E of them), finite.

    Returns:
        One float64 ``(N, 2|3)`` array per end effector, in order.

    Raises:
        ValueError: Another shape, ``E = 0``, or a value that is not finite.
    """
    array = np.asarray(positions, dtype=np.float64)
    if array.ndim not in (2, 3) or array.shape[-1] not in (2, 3) or 0 in array.shape[1:]:
        raise ValueError(
            f"positions must have shape (N, 2|3) or (N, E, 2|3) with E >= 1, got {array.shape}"
        )
    paths = (array,) if array.ndim == 2 else tuple(array[:, e] for e in range(array.shape[1]))
    for path in paths:
        as_positions_3d(path)  # finite
    return paths


def path_trajectory_metrics(
    positions: ArrayLike, dt: float, settings: TrajectoryMetricSettings
) -> list[dict[str, MetricResult]]:
    """The smoothness metrics of each end-effector path (:func:`end_effector_paths`).

    Args:
        positions: Executed positions ``(N, 2|3)`` or ``(N, E, 2|3)``, in ``settings.length_unit``.
        dt: Control period in seconds.
        settings: Units, ``v_ε``, speed gate and smoothing.

    Returns:
        One :func:`trajectory_metrics` result per path, in order.
    """
    return [trajectory_metrics(path, dt, settings) for path in end_effector_paths(positions)]


def combine_path_metrics(per_path: Sequence[Mapping[str, MetricResult]]) -> dict[str, MetricResult]:
    """One result per metric from the results of several end-effector paths: their mean.

    The value is the mean over the paths whose value is defined (``NaN`` if none is); the
    sample counts add up; ``settings`` are the first path's plus ``paths`` (their number) and
    ``combined_over_paths`` (``"mean"``). A single path's results are returned unchanged.

    Args:
        per_path: :func:`trajectory_metrics` results of each path (at least one).

    Returns:
        Metric name → combined result.
    """
    if not per_path:
        raise ValueError("per_path must hold the metrics of at least one path")
    if len(per_path) == 1:
        return dict(per_path[0])
    combined = {}
    for name, first in per_path[0].items():
        results = [metrics[name] for metrics in per_path]
        defined = [r.value for r in results if not r.is_nan]
        combined[name] = MetricResult(
            name=first.name,
            value=float(np.mean(defined)) if defined else math.nan,
            unit=first.unit,
            n_samples=sum(r.n_samples for r in results),
            n_excluded=sum(r.n_excluded for r in results),
            settings={**first.settings, "paths": len(results), "combined_over_paths": "mean"},
        )
    return combined


def trajectory_metrics(
    positions: ArrayLike, dt: float, settings: TrajectoryMetricSettings
) -> dict[str, MetricResult]:
    """All smoothness metrics of one trajectory under one task's settings.

    Args:
        positions: Executed positions, shape ``(N, 2|3)``, in ``settings.length_unit``; or
            ``(N, E, 2|3)``, E end-effector paths, each measured on its own and then averaged
            (:func:`combine_path_metrics`).
        dt: Control period in seconds.
        settings: Units, ``v_ε``, speed gate and smoothing.

    Returns:
        ``{"curvature", "curvature_gated", "curvature_arc_weighted", "dsj"}`` → result; DSJ uses the
        paper's path-length normalisation.
    """
    if np.ndim(positions) == 3:
        return combine_path_metrics(path_trajectory_metrics(positions, dt, settings))
    common = {
        "length_unit": settings.length_unit,
        "speed_epsilon": settings.speed_epsilon,
        "smoothing_sigma": settings.smoothing_sigma,
    }
    return {
        "curvature": mean_curvature(positions, dt, **common),
        "curvature_gated": speed_gated_curvature(
            positions, dt, min_speed=settings.min_speed, **common
        ),
        "curvature_arc_weighted": arc_length_weighted_curvature(positions, dt, **common),
        "dsj": dimensionless_squared_jerk(positions, dt, smoothing_sigma=settings.smoothing_sigma),
    }
