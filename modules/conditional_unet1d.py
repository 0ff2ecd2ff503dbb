"""Diffusion Policy's 1-D conditional U-Net denoiser, pluggable core (DP-C, KP-C, ablation)."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from kan_policy.modules.denoiser_inputs import check_denoiser_inputs
from kan_policy.modules.unet_blocks import (
    ConditionalResidualBlock1D,
    Conv1dBlock,
    DiffusionStepEncoder,
    Downsample1d,
    Upsample1d,
)
from kan_policy.modules.unet_cores import ResidualMidCore

CoreBuilder = Callable[[int, int], nn.Module]
"""``core_builder(dim, cond_dim)`` builds ``(x (B, dim, L), cond (B, cond_dim)) -> (B, dim, L)``."""


class ConditionalUnet1D(nn.Module):
    """Epsilon-predicting 1-D U-Net over the action horizon (DP's ``ConditionalUnet1D``).

    The observation history is flattened into a global condition; ``cond = [step_encoder(t); obs]``
    (width ``diffusion_step_embed_dim + n_obs_steps * obs_dim``) is FiLMed into every residual
    block. Down path: per level two residual blocks and a stride-2 downsample (none at the deepest
    level); then the core (DP-C: two residual blocks; KP-C: Emb-KAN stages); up path: skip
    concatenation, two residual blocks, 2x upsample per level; ``Conv1dBlock`` + 1x1 ``Conv1d`` back
    to the action channels; finally an optional per-time-step output head on the channels-last
    result.

    As in Diffusion Policy the skip of the first level is computed but not used by the up path.

    Args:
        action_dim: A, action channels.
        obs_dim: Do, observation features per step.
        n_obs_steps: To, observation steps.
        down_dims: Channel widths per level; the horizon must be divisible by
            2 ** (len(down_dims) - 1).
        kernel_size: Odd convolution width.
        n_groups: GroupNorm groups (divides every width).
        diffusion_step_embed_dim: Width of the diffusion-step encoding.
        cond_predict_scale: FiLM scale and bias (True) or bias only.
        core_builder: Builds the core from ``(down_dims[-1], cond_dim)``; default DP-C's
            :class:`ResidualMidCore`.
        output_head: Module ``(B, H, A) -> (B, H, A)`` applied last, or None.
    """

    def __init__(
        self,
        action_dim: int,
        obs_dim: int,
        n_obs_steps: int,
        down_dims: tuple[int, ...] = (256, 512, 1024),
        kernel_size: int = 5,
        n_groups: int = 8,
        diffusion_step_embed_dim: int = 256,
        cond_predict_scale: bool = True,
        core_builder: CoreBuilder | None = None,
        output_head: nn.Module | None = None,
    ) -> None:
        super().__init__()
        if not down_dims:
            raise ValueError("down_dims must name at least one level width")
        self.action_dim, self.obs_dim, self.n_obs_steps = action_dim, obs_dim, n_obs_steps
        self.downsampling_factor = 2 ** (len(down_dims) - 1)
        cond_dim = diffusion_step_embed_dim + n_obs_steps * obs_dim
        block = {
            "cond_dim": cond_dim,
            "kernel_size": kernel_size,
            "n_groups": n_groups,
            "cond_predict_scale": cond_predict_scale,
        }
        self.step_encoder = DiffusionStepEncoder(diffusion_step_embed_dim)

        in_out = list(zip((action_dim, *down_dims[:-1]), down_dims))
        self.down_modules = nn.ModuleList()
        for level, (dim_in, dim_out) in enumerate(in_out):
            is_last = level == len(in_out) - 1
            self.down_modules.append(
                nn.ModuleList(
                    [
                        ConditionalResidualBlock1D(dim_in, dim_out, **block),
                        ConditionalResidualBlock1D(dim_out, dim_out, **block),
                        nn.Identity() if is_last else Downsample1d(dim_out),
                    ]
                )
            )
        if core_builder is None:
            self.core = ResidualMidCore(down_dims[-1], **block)
        else:
            self.core = core_builder(down_dims[-1], cond_dim)
        self.up_modules = nn.ModuleList(
            nn.ModuleList(
                [
                    ConditionalResidualBlock1D(2 * dim_out, dim_in, **block),
                    ConditionalResidualBlock1D(dim_in, dim_in, **block),
                    Upsample1d(dim_in),
                ]
            )
            for dim_in, dim_out in reversed(in_out[1:])
        )
        self.final_conv = nn.Sequential(
            Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups),
            nn.Conv1d(down_dims[0], action_dim, 1),
        )
        self.output_head = output_head if output_head is not None else nn.Identity()

    def forward(
        self, sample: torch.Tensor, timestep: torch.Tensor | int | float, obs: torch.Tensor
    ) -> torch.Tensor:
        """Predicts the noise in ``sample``.

        Args:
            sample: Noisy action chunk, shape (B, H, A); H divisible by ``downsampling_factor``.
            timestep: Diffusion step, scalar or shape (B,).
            obs: Observation history, shape (B, To, Do).

        Returns:
            Predicted noise, shape (B, H, A).
        """
        steps = check_denoiser_inputs(
            sample,
            timestep,
            obs,
            horizon=None,
            action_dim=self.action_dim,
            n_obs_steps=self.n_obs_steps,
            obs_dim=self.obs_dim,
        )
        if sample.shape[1] % self.downsampling_factor:
            raise ValueError(
                f"horizon {sample.shape[1]} must be divisible by 2 ** (len(down_dims) - 1) "
                f"= {self.downsampling_factor}"
            )
        cond = torch.cat((self.step_encoder(steps), obs.flatten(1)), dim=-1)
        x = sample.transpose(1, 2)
        skips = []
        for res1, res2, downsample in self.down_modules:
            x = res2(res1(x, cond), cond)
            skips.append(x)
            x = downsample(x)
        x = self.core(x, cond)
        for res1, res2, upsample in self.up_modules:
            x = torch.cat((x, skips.pop()), dim=1)
            x = upsample(res2(res1(x, cond), cond))
        return self.output_head(self.final_conv(x).transpose(1, 2))
