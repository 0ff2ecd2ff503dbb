"""kan_policy.modules: KAN building blocks (KANLinear, group rational, Group-KAN, Emb-KAN)."""

from kan_policy.modules.emb_kan import EmbKAN, EmbKANBlock, OverlapPatchEmbed1d
from kan_policy.modules.group_kan import GroupKAN
from kan_policy.modules.group_rational import GroupRational, rational_param_groups
from kan_policy.modules.kan_linear import KANLinear
from kan_policy.modules.lazy_compile import compile_enabled, set_compile_enabled

__all__ = [
    "EmbKAN",
    "EmbKANBlock",
    "GroupKAN",
    "GroupRational",
    "KANLinear",
    "OverlapPatchEmbed1d",
    "compile_enabled",
    "rational_param_groups",
    "set_compile_enabled",
]
