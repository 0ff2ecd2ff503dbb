"""Diffusion Policy's transformer denoiser with a pluggable output head (DP-T, KP-T, ablation)."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from kan_policy.modules.denoiser_inputs import check_denoiser_inputs
from kan_policy.modules.kan_linear import KANLinear
from kan_policy.modules.unet_blocks import SinusoidalPosEmb

HeadBuilder = Callable[[int, int], nn.Module]
"""``head_builder(n_emb, output_dim)`` returns a module ``(B, T, n_emb) -> (B, T, output_dim)``."""

_KAN_LINEAR_DECAYED = ("base_weight", "spline_weight")


class TransformerDenoiser(nn.Module):
    """Epsilon-predicting transformer over action tokens (DP's ``TransformerForDiffusion``).

    Memory tokens (1 + To): the sinusoidal step embedding and ``Linear(Do, n_emb)`` of each
    observation, plus learned positions, through an encoder (MLP ``Linear-Mish-Linear`` when
    ``n_cond_layers == 0``, else a pre-LN ``nn.TransformerEncoder``). Action tokens
    ``Linear(A, n_emb)`` plus learned positions go through a pre-LN ``nn.TransformerDecoder``
    (GELU FFN of width 4 n_emb) with cross-attention to the memory, then ``LayerNorm`` and the head
    (default ``Linear(n_emb, A)``).

    With ``causal_attn`` action token t attends to action tokens <= t, to the step token and to
    observation tokens 1..t+1, i.e. ``memory_mask[t, s] = 0 if t >= s - 1 else -inf`` (Diffusion
    Policy's mask). Linear/embedding weights and positions are initialised N(0, 0.02), biases 0,
    LayerNorms 1/0; this includes ``nn.Linear`` layers inside the head (as the KAN Policy authors'
    code does), while other head parameters (spline weights, rational coefficients) keep their own
    initialisation.

    Args:
        action_dim: A, action channels (input and output).
        obs_dim: Do, observation features per step.
        n_obs_steps: To, observation steps.
        horizon: T, number of action tokens.
        n_layer: Decoder layers.
        n_head: Attention heads (divides ``n_emb``).
        n_emb: Token width.
        p_drop_emb: Dropout on token embeddings.
        p_drop_attn: Dropout inside the transformer layers.
        causal_attn: Use the causal target and memory masks.
        n_cond_layers: Transformer encoder layers on the memory; 0 selects the MLP encoder.
        head_builder: Builds the head from ``(n_emb, action_dim)``; default ``nn.Linear``.
    """

    def __init__(
        self,
        action_dim: int,
        obs_dim: int,
        n_obs_steps: int,
        horizon: int,
        n_layer: int = 8,
        n_head: int = 4,
        n_emb: int = 256,
        p_drop_emb: float = 0.0,
        p_drop_attn: float = 0.01,
        causal_attn: bool = True,
        n_cond_layers: int = 0,
        head_builder: HeadBuilder | None = None,
    ) -> None:
        super().__init__()
        if n_emb % n_head:
            raise ValueError(f"n_emb ({n_emb}) must be divisible by n_head ({n_head})")
        self.action_dim, self.obs_dim = action_dim, obs_dim
        self.n_obs_steps, self.horizon = n_obs_steps, horizon
        n_cond_tokens = 1 + n_obs_steps

        self.input_emb = nn.Linear(action_dim, n_emb)
        self.pos_emb = nn.Parameter(torch.zeros(1, horizon, n_emb))
        self.drop = nn.Dropout(p_drop_emb)
        self.time_emb = SinusoidalPosEmb(n_emb)
        self.cond_obs_emb = nn.Linear(obs_dim, n_emb)
        self.cond_pos_emb = nn.Parameter(torch.zeros(1, n_cond_tokens, n_emb))
        layer = {
            "d_model": n_emb,
            "nhead": n_head,
            "dim_feedforward": 4 * n_emb,
            "dropout": p_drop_attn,
            "activation": "gelu",
            "batch_first": True,
            "norm_first": True,
        }
        if n_cond_layers > 0:
            self.encoder = nn.TransformerEncoder(
                nn.TransformerEncoderLayer(**layer), n_cond_layers, enable_nested_tensor=False
            )
        else:
            self.encoder = nn.Sequential(
                nn.Linear(n_emb, 4 * n_emb), nn.Mish(), nn.Linear(4 * n_emb, n_emb)
            )
        self.decoder = nn.TransformerDecoder(nn.TransformerDecoderLayer(**layer), n_layer)
        if causal_attn:
            steps = torch.arange(horizon)
            future = steps[None, :] > steps[:, None]
            unseen_obs = steps[:, None] < torch.arange(n_cond_tokens)[None, :] - 1
            self.register_buffer("tgt_mask", _additive_mask(future), persistent=False)
            self.register_buffer("memory_mask", _additive_mask(unseen_obs), persistent=False)
        else:
            self.tgt_mask = None
            self.memory_mask = None
        self.ln_f = nn.LayerNorm(n_emb)
        self.head = (head_builder or nn.Linear)(n_emb, action_dim)
        self.apply(init_transformer_weights)
        nn.init.normal_(self.pos_emb, std=0.02)
        nn.init.normal_(self.cond_pos_emb, std=0.02)

    def forward(
        self, sample: torch.Tensor, timestep: torch.Tensor | int | float, obs: torch.Tensor
    ) -> torch.Tensor:
        """Predicts the noise in ``sample``.

        Args:
            sample: Noisy action chunk, shape (B, T, A).
            timestep: Diffusion step, scalar or shape (B,).
            obs: Observation history, shape (B, To, Do).

        Returns:
            Predicted noise, shape (B, T, A).
        """
        steps = check_denoiser_inputs(
            sample,
            timestep,
            obs,
            horizon=self.horizon,
            action_dim=self.action_dim,
            n_obs_steps=self.n_obs_steps,
            obs_dim=self.obs_dim,
        )
        cond = torch.cat((self.time_emb(steps).unsqueeze(1), self.cond_obs_emb(obs)), dim=1)
        memory = self.encoder(self.drop(cond + self.cond_pos_emb))
        x = self.drop(self.input_emb(sample) + self.pos_emb)
        # Saying the mask is causal spares the decoder its data-dependent check of the mask (a
        # graph break under torch.compile).
        x = self.decoder(
            x,
            memory,
            tgt_mask=self.tgt_mask,
            memory_mask=self.memory_mask,
            tgt_is_causal=self.tgt_mask is not None,
        )
        return self.head(self.ln_f(x))

    def optim_groups(self, weight_decay: float) -> list[dict]:
        """AdamW parameter groups following Diffusion Policy's decay / no-decay split.

        Decayed: weights of ``nn.Linear`` and ``nn.MultiheadAttention`` (including those inside the
        head) and the base/spline weights of a ``KANLinear`` head. Not decayed: everything else
        (biases, LayerNorm weights, positional embeddings, KANLinear spline scalers, rational
        coefficients of a Group-KAN head). Every parameter lands in exactly one group; unlike the
        KAN Policy authors' code, none (e.g. the rational coefficients) is dropped from the
        optimizer.

        Args:
            weight_decay: Decay of the first group.

        Returns:
            ``[{"params": decayed, "weight_decay": weight_decay},
            {"params": others, "weight_decay": 0.0}]``.
        """
        return transformer_optim_groups(self, weight_decay)


def _additive_mask(blocked: torch.Tensor) -> torch.Tensor:
    """Bool mask (True = blocked) -> float mask with -inf at blocked and 0 elsewhere."""
    return torch.zeros(blocked.shape).masked_fill(blocked, float("-inf"))


def init_transformer_weights(module: nn.Module) -> None:
    """Diffusion Policy's ``TransformerForDiffusion._init_weights`` for the layer types it knows."""
    if isinstance(module, (nn.Linear, nn.Embedding)):
        nn.init.normal_(module.weight, mean=0.0, std=0.02)
        if isinstance(module, nn.Linear) and module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.MultiheadAttention):
        for name in ("in_proj_weight", "q_proj_weight", "k_proj_weight", "v_proj_weight"):
            weight = getattr(module, name)
            if weight is not None:
                nn.init.normal_(weight, mean=0.0, std=0.02)
        for name in ("in_proj_bias", "bias_k", "bias_v"):
            bias = getattr(module, name)
            if bias is not None:
                nn.init.zeros_(bias)
    elif isinstance(module, nn.LayerNorm):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)


def transformer_optim_groups(module: nn.Module, weight_decay: float) -> list[dict]:
    """Diffusion Policy's (and minGPT's) decay / no-decay split of a transformer's parameters.

    Decayed: weights of ``nn.Linear`` and ``nn.MultiheadAttention`` and the base/spline weights of
    ``KANLinear`` layers. Not decayed: everything else (biases, LayerNorm weights, positional
    embeddings, KANLinear spline scalers, rational coefficients). Every trainable parameter lands in
    exactly one group.

    Returns:
        ``[{"params": decayed, "weight_decay": weight_decay},
        {"params": others, "weight_decay": 0.0}]``.
    """
    decayed: dict[int, nn.Parameter] = {}
    for sub in module.modules():
        for name, param in sub.named_parameters(recurse=False):
            if (
                isinstance(sub, (nn.Linear, nn.MultiheadAttention)) and name.endswith("weight")
            ) or (isinstance(sub, KANLinear) and name in _KAN_LINEAR_DECAYED):
                decayed[id(param)] = param
    others = [p for p in module.parameters() if id(p) not in decayed]
    return [
        {"params": list(decayed.values()), "weight_decay": weight_decay},
        {"params": others, "weight_decay": 0.0},
    ]
