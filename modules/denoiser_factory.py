"""Typed, validated denoiser configs and the factory that builds every variant by name.

Variants: ``dp_c`` (Diffusion Policy U-Net), ``kp_c`` (U-Net with the Emb-KAN core), ``dp_t``
(Diffusion Policy transformer), ``kp_t`` (transformer with a Group-KAN head), and the ablations
``dp_c_groupkan`` (U-Net + Group-KAN on its output) and ``dp_t_kanlinear`` (transformer with a
KANLinear head). Each has a ``paper`` preset (the original widths), a ``cpu`` preset (narrow
enough to train on 2 CPU cores in about 20 minutes) and a ``tiny`` preset (milliseconds per
step: smoke tests and CI, not meant to learn a task).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Literal

from torch import nn

from kan_policy.modules.conditional_unet1d import ConditionalUnet1D
from kan_policy.modules.group_kan import GroupKAN
from kan_policy.modules.kan_linear import KANLinear
from kan_policy.modules.transformer_denoiser import TransformerDenoiser
from kan_policy.modules.unet_cores import EmbKANCore

DENOISERS = ("dp_c", "kp_c", "dp_t", "kp_t", "dp_c_groupkan", "dp_t_kanlinear")
PRESET_NAMES = ("paper", "cpu", "tiny")
_TASK_FIELDS = ("action_dim", "obs_dim", "n_obs_steps", "horizon")


def _check_positive_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")


def _as_int_tuple(name: str, value: Any, length: int | None = None) -> tuple[int, ...]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise ValueError(f"{name} must be a sequence of positive ints, got {value!r}")
    items = tuple(value)
    for item in items:
        _check_positive_int(f"every entry of {name}", item)
    if not items or (length is not None and len(items) != length):
        expected = f"{length} entries" if length is not None else "at least one entry"
        raise ValueError(f"{name} must have {expected}, got {value!r}")
    return items


def _check_choice(name: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")


def _check_task_dims(config: UNetConfig | TransformerConfig) -> None:
    for name in _TASK_FIELDS:
        _check_positive_int(name, getattr(config, name))


def _check_kan(config: UNetConfig | TransformerConfig) -> None:
    _check_positive_int("kan_grid_size", config.kan_grid_size)
    _check_positive_int("kan_spline_order", config.kan_spline_order)


@dataclass(frozen=True)
class UNetConfig:
    """Configuration of :class:`ConditionalUnet1D` denoisers (dp_c, kp_c, dp_c_groupkan).

    Attributes:
        action_dim: A.
        obs_dim: Do, observation features per step.
        n_obs_steps: To.
        horizon: H, predicted steps; divisible by 2 ** (len(down_dims) - 1).
        down_dims: Channel widths per U-Net level, each divisible by ``n_groups``.
        kernel_size: Odd convolution width.
        n_groups: GroupNorm groups.
        diffusion_step_embed_dim: Width of the step encoding (even, >= 4).
        cond_predict_scale: FiLM scale and bias (True) or bias only.
        core: ``"residual"`` (DP-C mid blocks) or ``"emb_kan"`` (KP-C).
        embed_dims: Emb-KAN widths (C, E1, E2), required for ``core="emb_kan"``; C == down_dims[-1],
            E1 divisible by ``n_groups``.
        kan_grid_size: KANLinear grid intervals in the Emb-KAN blocks.
        kan_spline_order: KANLinear spline order in the Emb-KAN blocks.
        output_head: ``"none"`` or ``"group_kan"`` (Group-KAN per time step over
            the action channels).
        head_num_groups: Rational groups of the Group-KAN head; divides ``action_dim``.
    """

    action_dim: int
    obs_dim: int
    n_obs_steps: int
    horizon: int
    down_dims: tuple[int, ...] = (64, 128, 256)
    kernel_size: int = 5
    n_groups: int = 8
    diffusion_step_embed_dim: int = 256
    cond_predict_scale: bool = True
    core: Literal["residual", "emb_kan"] = "residual"
    embed_dims: tuple[int, int, int] | None = None
    kan_grid_size: int = 5
    kan_spline_order: int = 4
    output_head: Literal["none", "group_kan"] = "none"
    head_num_groups: int = 2

    def __post_init__(self) -> None:
        _check_task_dims(self)
        object.__setattr__(self, "down_dims", _as_int_tuple("down_dims", self.down_dims))
        _check_positive_int("kernel_size", self.kernel_size)
        if self.kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd, got {self.kernel_size}")
        _check_positive_int("n_groups", self.n_groups)
        for width in self.down_dims:
            if width % self.n_groups:
                raise ValueError(
                    f"every down_dims entry must be divisible by n_groups={self.n_groups}, "
                    f"got {self.down_dims}"
                )
        _check_positive_int("diffusion_step_embed_dim", self.diffusion_step_embed_dim)
        if self.diffusion_step_embed_dim < 4 or self.diffusion_step_embed_dim % 2:
            raise ValueError(
                "diffusion_step_embed_dim must be even and >= 4, "
                f"got {self.diffusion_step_embed_dim}"
            )
        factor = 2 ** (len(self.down_dims) - 1)
        if self.horizon % factor:
            raise ValueError(
                f"horizon must be divisible by 2 ** (len(down_dims) - 1) = {factor} "
                f"(down_dims={self.down_dims}), got {self.horizon}"
            )
        if not isinstance(self.cond_predict_scale, bool):
            raise ValueError(f"cond_predict_scale must be a bool, got {self.cond_predict_scale!r}")
        _check_choice("core", self.core, ("residual", "emb_kan"))
        _check_choice("output_head", self.output_head, ("none", "group_kan"))
        if self.core == "emb_kan":
            self._check_emb_kan()
        if self.output_head == "group_kan":
            _check_positive_int("head_num_groups", self.head_num_groups)
            if self.action_dim % self.head_num_groups:
                raise ValueError(
                    f"action_dim ({self.action_dim}) must be divisible by head_num_groups "
                    f"({self.head_num_groups}) for the Group-KAN output head"
                )

    def _check_emb_kan(self) -> None:
        if self.embed_dims is None:
            raise ValueError("embed_dims (C, E1, E2) is required for core='emb_kan'")
        embed_dims = _as_int_tuple("embed_dims", self.embed_dims, length=3)
        object.__setattr__(self, "embed_dims", embed_dims)
        if embed_dims[0] != self.down_dims[-1]:
            raise ValueError(
                f"embed_dims[0] must equal down_dims[-1]={self.down_dims[-1]}, got {embed_dims}"
            )
        if embed_dims[1] % self.n_groups:
            raise ValueError(
                f"embed_dims[1] must be divisible by n_groups={self.n_groups}, got {embed_dims}"
            )
        _check_kan(self)


@dataclass(frozen=True)
class TransformerConfig:
    """Configuration of :class:`TransformerDenoiser` denoisers (dp_t, kp_t, dp_t_kanlinear).

    Attributes:
        action_dim: A.
        obs_dim: Do, observation features per step.
        n_obs_steps: To.
        horizon: T, action tokens.
        n_layer: Decoder layers.
        n_head: Attention heads; divides ``n_emb``.
        n_emb: Token width (even, >= 4).
        p_drop_emb: Embedding dropout in [0, 1).
        p_drop_attn: Transformer-layer dropout in [0, 1).
        causal_attn: Causal target and memory masks.
        n_cond_layers: Memory encoder layers (0 = MLP encoder).
        head: ``"linear"``, ``"group_kan"`` (GroupKAN(n_emb, n_emb, A)) or ``"kan_linear"``
            (KANLinear(n_emb, A) with efficient-kan's SiLU base activation).
        head_num_groups: Rational groups of a Group-KAN head; divides ``n_emb``.
        kan_grid_size: Grid intervals of a KANLinear head.
        kan_spline_order: Spline order of a KANLinear head.
    """

    action_dim: int
    obs_dim: int
    n_obs_steps: int
    horizon: int
    n_layer: int = 4
    n_head: int = 4
    n_emb: int = 128
    p_drop_emb: float = 0.0
    p_drop_attn: float = 0.01
    causal_attn: bool = True
    n_cond_layers: int = 0
    head: Literal["linear", "group_kan", "kan_linear"] = "linear"
    head_num_groups: int = 8
    kan_grid_size: int = 5
    kan_spline_order: int = 3

    def __post_init__(self) -> None:
        _check_task_dims(self)
        for name in ("n_layer", "n_head", "n_emb"):
            _check_positive_int(name, getattr(self, name))
        if self.n_emb % self.n_head:
            raise ValueError(f"n_emb ({self.n_emb}) must be divisible by n_head ({self.n_head})")
        if self.n_emb < 4 or self.n_emb % 2:
            raise ValueError(f"n_emb must be even and >= 4, got {self.n_emb}")
        for name in ("p_drop_emb", "p_drop_attn"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < 1:
                raise ValueError(f"{name} must be a probability in [0, 1), got {value!r}")
        if not isinstance(self.causal_attn, bool):
            raise ValueError(f"causal_attn must be a bool, got {self.causal_attn!r}")
        if isinstance(self.n_cond_layers, bool) or not isinstance(self.n_cond_layers, int):
            raise ValueError(f"n_cond_layers must be an int >= 0, got {self.n_cond_layers!r}")
        if self.n_cond_layers < 0:
            raise ValueError(f"n_cond_layers must be an int >= 0, got {self.n_cond_layers!r}")
        _check_choice("head", self.head, ("linear", "group_kan", "kan_linear"))
        if self.head == "group_kan":
            _check_positive_int("head_num_groups", self.head_num_groups)
            if self.n_emb % self.head_num_groups:
                raise ValueError(
                    f"n_emb ({self.n_emb}) must be divisible by head_num_groups "
                    f"({self.head_num_groups}) for the Group-KAN head"
                )
        if self.head == "kan_linear":
            _check_kan(self)


DenoiserConfig = UNetConfig | TransformerConfig

# The structural choice each name stands for; overrides may not change it.
_VARIANTS: Mapping[str, tuple[type[DenoiserConfig], Mapping[str, str]]] = MappingProxyType(
    {
        "dp_c": (UNetConfig, {"core": "residual", "output_head": "none"}),
        "kp_c": (UNetConfig, {"core": "emb_kan", "output_head": "none"}),
        "dp_c_groupkan": (UNetConfig, {"core": "residual", "output_head": "group_kan"}),
        "dp_t": (TransformerConfig, {"head": "linear"}),
        "kp_t": (TransformerConfig, {"head": "group_kan"}),
        "dp_t_kanlinear": (TransformerConfig, {"head": "kan_linear"}),
    }
)

_DP_C_PAPER = {"down_dims": (256, 512, 1024)}
_DP_C_CPU = {"down_dims": (32, 64, 128)}
# Diffusion Policy's Push-T transformer; the KAN Policy authors' KP-T config uses p_drop_attn 0.3.
_DP_T_PAPER = {"n_layer": 8, "n_head": 4, "n_emb": 256, "p_drop_attn": 0.01}
_DP_T_CPU = {"n_layer": 4, "n_head": 4, "n_emb": 128, "p_drop_attn": 0.01}
_UNET_TINY = {"down_dims": (16, 32), "diffusion_step_embed_dim": 16, "n_groups": 4}
_TRANSFORMER_TINY = {"n_layer": 1, "n_head": 2, "n_emb": 32}

_PRESET_TABLE = {
    "dp_c": {"paper": _DP_C_PAPER, "cpu": _DP_C_CPU, "tiny": _UNET_TINY},
    "kp_c": {
        "paper": {"down_dims": (256, 320, 512), "embed_dims": (512, 768, 1024)},
        "cpu": {"down_dims": (32, 64, 128), "embed_dims": (128, 32, 64)},
        "tiny": {**_UNET_TINY, "embed_dims": (32, 16, 24), "kan_grid_size": 3},
    },
    "dp_c_groupkan": {"paper": _DP_C_PAPER, "cpu": _DP_C_CPU, "tiny": _UNET_TINY},
    "dp_t": {"paper": _DP_T_PAPER, "cpu": _DP_T_CPU, "tiny": _TRANSFORMER_TINY},
    "kp_t": {
        "paper": {**_DP_T_PAPER, "p_drop_attn": 0.3},
        "cpu": _DP_T_CPU,
        "tiny": {**_TRANSFORMER_TINY, "head_num_groups": 4},
    },
    "dp_t_kanlinear": {
        "paper": _DP_T_PAPER,
        "cpu": _DP_T_CPU,
        "tiny": {**_TRANSFORMER_TINY, "kan_grid_size": 3},
    },
}
PRESETS: Mapping[str, Mapping[str, Mapping[str, Any]]] = MappingProxyType(
    {
        name: MappingProxyType(
            {preset: MappingProxyType(dict(fields)) for preset, fields in table.items()}
        )
        for name, table in _PRESET_TABLE.items()
    }
)
"""``PRESETS[name][preset]``: architecture fields of each variant's :data:`PRESET_NAMES` presets."""


def make_denoiser_config(
    name: str,
    *,
    action_dim: int,
    obs_dim: int,
    n_obs_steps: int,
    horizon: int,
    preset: str = "cpu",
    overrides: Mapping[str, Any] | None = None,
) -> DenoiserConfig:
    """Builds and validates the config of a named denoiser.

    Args:
        name: One of :data:`DENOISERS`.
        action_dim: A.
        obs_dim: Do.
        n_obs_steps: To.
        horizon: H.
        preset: One of :data:`PRESET_NAMES`.
        overrides: Architecture fields replacing the preset's (sequences may be lists).

    Returns:
        A :class:`UNetConfig` or :class:`TransformerConfig`.

    Raises:
        ValueError: Unknown name, preset or override key, or an inconsistent config.
    """
    if name not in _VARIANTS:
        raise ValueError(f"unknown denoiser {name!r}; valid names: {DENOISERS}")
    if preset not in PRESET_NAMES:
        raise ValueError(f"unknown preset {preset!r}; valid presets: {PRESET_NAMES}")
    config_cls, structure = _VARIANTS[name]
    overrides = dict(overrides or {})
    fields = [f.name for f in dataclasses.fields(config_cls)]
    allowed = [f for f in fields if f not in _TASK_FIELDS and f not in structure]
    unknown = sorted(set(overrides) - set(allowed))
    if unknown:
        raise ValueError(
            f"unknown override key(s) {unknown} for denoiser {name!r}; valid keys: {allowed} "
            f"(task sizes {_TASK_FIELDS} are arguments, {tuple(structure)} is fixed by the name)"
        )
    return config_cls(
        action_dim=action_dim,
        obs_dim=obs_dim,
        n_obs_steps=n_obs_steps,
        horizon=horizon,
        **{**PRESETS[name][preset], **overrides, **structure},
    )


def build_denoiser(config: DenoiserConfig) -> nn.Module:
    """Builds the denoiser a validated config describes.

    Args:
        config: A :class:`UNetConfig` or :class:`TransformerConfig`.

    Returns:
        A module ``(sample (B, H, A), timestep (B,) or scalar, obs (B, To, Do)) -> (B, H, A)``.
    """
    if isinstance(config, UNetConfig):
        return _build_unet(config)
    if isinstance(config, TransformerConfig):
        return _build_transformer(config)
    raise TypeError(
        f"config must be a UNetConfig or TransformerConfig, got {type(config).__name__}"
    )


def _build_unet(config: UNetConfig) -> ConditionalUnet1D:
    core_builder = None
    if config.core == "emb_kan":
        core_builder = functools.partial(
            _build_emb_kan_core,
            embed_dims=config.embed_dims,
            kernel_size=config.kernel_size,
            n_groups=config.n_groups,
            cond_predict_scale=config.cond_predict_scale,
            grid_size=config.kan_grid_size,
            spline_order=config.kan_spline_order,
        )
    output_head = None
    if config.output_head == "group_kan":
        # The authors' ablation: a KAT KAN MLP (hidden = input width) over the action channels.
        a = config.action_dim
        output_head = GroupKAN(a, a, a, num_groups=config.head_num_groups)
    return ConditionalUnet1D(
        action_dim=config.action_dim,
        obs_dim=config.obs_dim,
        n_obs_steps=config.n_obs_steps,
        down_dims=config.down_dims,
        kernel_size=config.kernel_size,
        n_groups=config.n_groups,
        diffusion_step_embed_dim=config.diffusion_step_embed_dim,
        cond_predict_scale=config.cond_predict_scale,
        core_builder=core_builder,
        output_head=output_head,
    )


def _build_emb_kan_core(dim: int, cond_dim: int, **kwargs: Any) -> EmbKANCore:
    return EmbKANCore(dim, cond_dim, **kwargs)


def _build_transformer(config: TransformerConfig) -> TransformerDenoiser:
    head_builders = {
        "linear": None,
        "group_kan": lambda n_emb, out: GroupKAN(
            n_emb, n_emb, out, num_groups=config.head_num_groups
        ),
        "kan_linear": lambda n_emb, out: KANLinear(
            n_emb, out, grid_size=config.kan_grid_size, spline_order=config.kan_spline_order
        ),
    }
    return TransformerDenoiser(
        action_dim=config.action_dim,
        obs_dim=config.obs_dim,
        n_obs_steps=config.n_obs_steps,
        horizon=config.horizon,
        n_layer=config.n_layer,
        n_head=config.n_head,
        n_emb=config.n_emb,
        p_drop_emb=config.p_drop_emb,
        p_drop_attn=config.p_drop_attn,
        causal_attn=config.causal_attn,
        n_cond_layers=config.n_cond_layers,
        head_builder=head_builders[config.head],
    )


def make_denoiser(
    name: str,
    *,
    action_dim: int,
    obs_dim: int,
    n_obs_steps: int,
    horizon: int,
    preset: str = "cpu",
    overrides: Mapping[str, Any] | None = None,
) -> nn.Module:
    """Builds a named denoiser variant.

    Args:
        name: One of :data:`DENOISERS`.
        action_dim: A.
        obs_dim: Do.
        n_obs_steps: To.
        horizon: H.
        preset: One of :data:`PRESET_NAMES`.
        overrides: Architecture fields replacing the preset's; see :class:`UNetConfig` /
            :class:`TransformerConfig`.

    Returns:
        A module ``(sample (B, H, A), timestep (B,) or scalar, obs (B, To, Do)) -> (B, H, A)``.

    Raises:
        ValueError: Unknown name, preset or override key, or an inconsistent config.
    """
    return build_denoiser(
        make_denoiser_config(
            name,
            action_dim=action_dim,
            obs_dim=obs_dim,
            n_obs_steps=n_obs_steps,
            horizon=horizon,
            preset=preset,
            overrides=overrides,
        )
    )


def count_parameters(module: nn.Module) -> int:
    """Number of scalar parameters of ``module`` (shared parameters counted once).

    Args:
        module: Any module.

    Returns:
        Total element count of ``module.parameters()``.
    """
    return sum(p.numel() for p in module.parameters())
