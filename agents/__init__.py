"""kan_policy.agents: chunked policies as TorchRL/TensorDict modules, trained offline.

Every policy family implements one protocol (:class:`ChunkedPolicy`) and registers its type
(:mod:`.policy_types`); the variants are one table (:mod:`.variants`). The diffusion family
(:class:`DiffusionPolicy`) owns the normalizer, noise schedule and chunk slicing around a
denoiser from :mod:`kan_policy.modules`; :func:`make_policy_actor` and
:func:`make_chunked_policy` expose any policy to TorchRL; :mod:`.offline_training` trains it with
``torchrl.trainers.Trainer``; :mod:`.evaluation` measures it with the paper's metrics.
"""

from kan_policy.agents.chunked_actor import make_chunked_policy, make_policy_actor
from kan_policy.agents.chunked_policy import ChunkedPolicy, ChunkedPolicyConfig
from kan_policy.agents.diffusion_loss import DiffusionChunkLoss
from kan_policy.agents.diffusion_policy import DiffusionPolicy
from kan_policy.agents.ema import EMAModel
from kan_policy.agents.noise_scheduler import DiffusionNoiseScheduler
from kan_policy.agents.normalizer import LinearNormalizer
from kan_policy.agents.policy_checkpoint import (
    load_policy_snapshot,
    read_snapshot_metadata,
    save_policy_snapshot,
)
from kan_policy.agents.policy_config import DiffusionPolicyConfig
from kan_policy.agents.policy_types import (
    get_policy_type,
    register_policy_type,
    registered_policy_types,
)
from kan_policy.agents.variants import VARIANTS, Variant, get_variant
from kan_policy.agents.window_sampler import PaddedWindowSampler, make_window_buffer

__all__ = [
    "VARIANTS",
    "ChunkedPolicy",
    "ChunkedPolicyConfig",
    "DiffusionChunkLoss",
    "DiffusionNoiseScheduler",
    "DiffusionPolicy",
    "DiffusionPolicyConfig",
    "EMAModel",
    "LinearNormalizer",
    "PaddedWindowSampler",
    "Variant",
    "get_policy_type",
    "get_variant",
    "load_policy_snapshot",
    "make_chunked_policy",
    "make_policy_actor",
    "make_window_buffer",
    "read_snapshot_metadata",
    "register_policy_type",
    "registered_policy_types",
    "save_policy_snapshot",
]
