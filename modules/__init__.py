"""kan_policy.modules: KAN building blocks and the diffusion denoisers built from them.

KAN layers: ``KANLinear`` (B-spline), ``GroupRational`` (KAT's group rational), ``GroupKAN`` and
the Emb-KAN pieces. Denoisers: one ``ConditionalUnet1D`` with pluggable cores (DP-C / KP-C) and
one ``TransformerDenoiser`` with pluggable heads (DP-T / KP-T), selected by name with
``make_denoiser``.
"""

from kan_policy.modules.conditional_unet1d import ConditionalUnet1D
from kan_policy.modules.denoiser_factory import (
    DENOISERS,
    PRESETS,
    TransformerConfig,
    UNetConfig,
    build_denoiser,
    count_parameters,
    make_denoiser,
    make_denoiser_config,
)
from kan_policy.modules.emb_kan import EmbKAN, EmbKANBlock, OverlapPatchEmbed1d
from kan_policy.modules.group_kan import GroupKAN
from kan_policy.modules.group_rational import GroupRational, rational_param_groups
from kan_policy.modules.kan_linear import KANLinear
from kan_policy.modules.lazy_compile import compile_enabled, set_compile_enabled
from kan_policy.modules.transformer_denoiser import TransformerDenoiser
from kan_policy.modules.unet_blocks import (
    ConditionalResidualBlock1D,
    DiffusionStepEncoder,
    SinusoidalPosEmb,
)
from kan_policy.modules.unet_cores import EmbKANCore, ResidualMidCore

__all__ = [
    "DENOISERS",
    "PRESETS",
    "ConditionalResidualBlock1D",
    "ConditionalUnet1D",
    "DiffusionStepEncoder",
    "EmbKAN",
    "EmbKANBlock",
    "EmbKANCore",
    "GroupKAN",
    "GroupRational",
    "KANLinear",
    "OverlapPatchEmbed1d",
    "ResidualMidCore",
    "SinusoidalPosEmb",
    "TransformerConfig",
    "TransformerDenoiser",
    "UNetConfig",
    "build_denoiser",
    "compile_enabled",
    "count_parameters",
    "make_denoiser",
    "make_denoiser_config",
    "rational_param_groups",
    "set_compile_enabled",
]
