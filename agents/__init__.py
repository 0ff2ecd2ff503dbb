"""kan_policy.agents: diffusion policies as TorchRL/TensorDict modules, trained offline.

The policy (:class:`DiffusionPolicy`) owns the normalizer, noise schedule and chunk slicing
around a denoiser from :mod:`kan_policy.modules`; :func:`make_diffusion_actor` and
:func:`make_chunked_policy` expose it to TorchRL; :mod:`.offline_training` trains it with
``torchrl.trainers.Trainer``; :mod:`.evaluation` measures it with the paper's metrics.
"""

from kan_policy.agents.diffusion_actor import make_chunked_policy, make_diffusion_actor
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
from kan_policy.agents.window_sampler import PaddedWindowSampler, make_window_buffer

__all__ = [
    "DiffusionChunkLoss",
    "DiffusionNoiseScheduler",
    "DiffusionPolicy",
    "DiffusionPolicyConfig",
    "EMAModel",
    "LinearNormalizer",
    "PaddedWindowSampler",
    "load_policy_snapshot",
    "make_chunked_policy",
    "make_diffusion_actor",
    "make_window_buffer",
    "read_snapshot_metadata",
    "save_policy_snapshot",
]
