"""Per-field min-max normalizer as Diffusion Policy's ``LinearNormalizer`` in ``limits`` mode."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from typing import Any

import torch
from torch import Tensor, nn

_STAT_NAMES = ("scale", "offset", "input_min", "input_max", "input_mean", "input_std")


class _FieldStats(nn.Module):
    """Affine map and input statistics of one field; every buffer has the field's feature shape."""

    scale: Tensor
    offset: Tensor
    input_min: Tensor
    input_max: Tensor
    input_mean: Tensor
    input_std: Tensor

    def __init__(self, feature_shape: torch.Size, dtype: torch.dtype = torch.float32) -> None:
        super().__init__()
        for name in _STAT_NAMES:
            self.register_buffer(name, torch.zeros(feature_shape, dtype=dtype))


class LinearNormalizer(nn.Module):
    """Maps each field's features to ``[output_min, output_max]`` from fitted per-feature limits.

    Per feature, ``scale = (out_max - out_min) / (max - min)`` and
    ``offset = out_min - scale * min``; features whose range is below ``range_eps`` keep
    ``scale = 1`` and are only shifted so that their minimum lands on ``(out_max + out_min) / 2``
    (DP's ``limits`` mode with ``fit_offset``).
    ``normalize(x) = x * scale + offset``.

    All state lives in buffers of per-field submodules, so it is part of any owning module's
    ``state_dict``. An unfitted instance can ``load_state_dict`` a fitted one's state (also as a
    submodule of a policy): a load pre-hook creates the missing fields with the stored shapes.

    Args:
        range_eps: Ranges below this are treated as constant features (data units).
        output_min: Lower end of the normalized range.
        output_max: Upper end of the normalized range.
    """

    def __init__(
        self, range_eps: float = 1e-4, output_min: float = -1.0, output_max: float = 1.0
    ) -> None:
        super().__init__()
        if not range_eps >= 0:
            raise ValueError(f"range_eps must be >= 0, got {range_eps}")
        if not output_max > output_min:
            raise ValueError(
                f"output_max must exceed output_min, got output_min={output_min}, "
                f"output_max={output_max}"
            )
        self.range_eps = float(range_eps)
        self.output_min = float(output_min)
        self.output_max = float(output_max)
        self.fields = nn.ModuleDict()
        self.register_load_state_dict_pre_hook(_create_missing_fields)

    # --------------------------------------------------------------------------------- fitting

    @staticmethod
    def _check_field_name(key: Any) -> None:
        if not isinstance(key, str) or not key or "." in key:
            raise ValueError(f"field names must be non-empty str without '.', got {key!r}")

    def fit(self, data: Mapping[str, Tensor], last_n_dims: int = 1) -> LinearNormalizer:
        """Fit (or refit) the fields in ``data``; fields not in ``data`` are kept.

        Args:
            data: Field name -> samples of shape ``(*batch, *features)``, where ``features`` are the
                last ``last_n_dims`` dimensions and every batch element is one sample.
            last_n_dims: Number of trailing feature dimensions that get their own limits.

        Returns:
            ``self``.

        Raises:
            ValueError: On NaN/inf values, no samples, a bad ``last_n_dims`` or field name.
            TypeError: On a non-floating tensor or a non-tensor value.
        """
        if isinstance(last_n_dims, bool) or not isinstance(last_n_dims, int) or last_n_dims < 1:
            raise ValueError(f"last_n_dims must be an int >= 1, got {last_n_dims!r}")
        fitted = {}
        for key, value in data.items():
            self._check_field_name(key)
            if not isinstance(value, Tensor) or not (
                value.is_floating_point() or value.dtype in (torch.int32, torch.int64)
            ):
                raise TypeError(f"data[{key!r}] must be a float or int tensor, got {value!r}")
            if value.ndim <= last_n_dims:
                raise ValueError(
                    f"data[{key!r}] needs at least {last_n_dims + 1} dims (batch + "
                    f"{last_n_dims} feature dims), got shape {tuple(value.shape)}"
                )
            feature_shape = value.shape[value.ndim - last_n_dims :]
            flat = value.detach().reshape(-1, math.prod(feature_shape)).to(torch.float64)
            if flat.shape[0] == 0:
                raise ValueError(f"data[{key!r}] has no samples")
            if not torch.isfinite(flat).all():
                raise ValueError(f"data[{key!r}] contains NaN or inf values")
            fitted[key] = self._limits_stats(flat, feature_shape)
        for key, stats in fitted.items():
            self.fields[key] = stats.to(self._device_hint())
        return self

    def _limits_stats(self, flat: Tensor, feature_shape: torch.Size) -> _FieldStats:
        input_min = flat.min(dim=0).values
        input_max = flat.max(dim=0).values
        input_range = input_max - input_min
        constant = input_range < self.range_eps
        out_span = self.output_max - self.output_min
        scale = out_span / torch.where(
            constant, torch.full_like(input_range, out_span), input_range
        )
        offset = torch.where(
            constant,
            (self.output_max + self.output_min) / 2 - input_min,
            self.output_min - scale * input_min,
        )
        std = flat.std(dim=0, unbiased=False) if flat.shape[0] > 1 else torch.zeros_like(input_min)
        stats = _FieldStats(feature_shape)
        values = (scale, offset, input_min, input_max, flat.mean(dim=0), std)
        for name, value in zip(_STAT_NAMES, values):
            getattr(stats, name).copy_(value.reshape(feature_shape))
        return stats

    def _device_hint(self) -> torch.device:
        for buffer in self.buffers():
            return buffer.device
        return torch.device("cpu")

    # ------------------------------------------------------------------------------- mapping

    def __contains__(self, key: object) -> bool:
        return key in self.fields

    def keys(self) -> Iterator[str]:
        """Names of the fitted fields."""
        return iter(self.fields.keys())

    def _field(self, key: str, x: Tensor) -> _FieldStats:
        if key not in self.fields:
            raise KeyError(f"field {key!r} is not fitted; fitted fields: {list(self.fields)}")
        if not isinstance(x, Tensor) or not x.is_floating_point():
            raise TypeError(f"x for field {key!r} must be a floating tensor, got {x!r}")
        stats = self.fields[key]
        feature_shape = stats.scale.shape
        if x.shape[x.ndim - len(feature_shape) :] != feature_shape or x.ndim < len(feature_shape):
            raise ValueError(
                f"x for field {key!r} must end with feature shape {tuple(feature_shape)}, "
                f"got {tuple(x.shape)}"
            )
        return stats

    def normalize(self, key: str, x: Tensor) -> Tensor:
        """Map raw values to the normalized range.

        Args:
            key: Fitted field name.
            x: Raw values, shape ``(*batch, *features)``.

        Returns:
            ``x * scale + offset`` with ``x``'s shape and dtype.
        """
        stats = self._field(key, x)
        return x * stats.scale.to(x.dtype) + stats.offset.to(x.dtype)

    def unnormalize(self, key: str, x: Tensor) -> Tensor:
        """Inverse of :meth:`normalize`.

        Args:
            key: Fitted field name.
            x: Normalized values, shape ``(*batch, *features)``.

        Returns:
            ``(x - offset) / scale`` with ``x``'s shape and dtype.
        """
        stats = self._field(key, x)
        return (x - stats.offset.to(x.dtype)) / stats.scale.to(x.dtype)

    def input_stats(self, key: str) -> dict[str, Tensor]:
        """Fitted statistics of a field (population std), each of the field's feature shape.

        Args:
            key: Fitted field name.

        Returns:
            Dict with ``min``, ``max``, ``mean`` and ``std``.
        """
        if key not in self.fields:
            raise KeyError(f"field {key!r} is not fitted; fitted fields: {list(self.fields)}")
        stats = self.fields[key]
        return {
            "min": stats.input_min,
            "max": stats.input_max,
            "mean": stats.input_mean,
            "std": stats.input_std,
        }


def _create_missing_fields(
    normalizer: LinearNormalizer, state_dict: Mapping[str, Tensor], prefix: str, *args: Any
) -> None:
    """Load pre-hook: give an unfitted normalizer the fields (and shapes) a state dict holds."""
    field_prefix = f"{prefix}fields."
    for name, value in state_dict.items():
        if name.startswith(field_prefix) and name.endswith(".scale"):
            key = name[len(field_prefix) : -len(".scale")]
            if key not in normalizer.fields:
                stats = _FieldStats(value.shape, value.dtype)
                normalizer.fields[key] = stats.to(normalizer._device_hint())
