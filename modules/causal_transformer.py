"""A minGPT-style causal transformer over a sequence of feature vectors (BET's trunk)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from kan_policy.modules.transformer_denoiser import (
    HeadBuilder,
    init_transformer_weights,
    transformer_optim_groups,
)


class CausalTransformer(nn.Module):
    """``head(ln_f(blocks(drop(Linear(x) + pos))))`` with causal self-attention.

    The minGPT model of Behavior Transformers (Shafiullah et al. 2022): a linear token embedding
    plus learned positions, ``n_layer`` pre-LN blocks (causal multi-head self-attention, then a
    GELU MLP of width ``4 n_embd``; ``nn.TransformerEncoderLayer`` with ``norm_first``), a final
    LayerNorm and the head (default ``Linear(n_embd, output_dim)``). Token ``t`` sees tokens
    ``<= t`` only. Linear weights and positions are initialised N(0, 0.02), biases 0, LayerNorms
    1/0 (minGPT's init, also applied to ``nn.Linear`` layers inside the head).

    Args:
        input_dim: Features per input token.
        output_dim: Features per output token.
        block_size: Maximum sequence length T.
        n_layer: Transformer blocks.
        n_head: Attention heads (divides ``n_embd``).
        n_embd: Token width.
        dropout: Dropout on the embeddings, attention weights and block outputs.
        head_builder: Builds the head from ``(n_embd, output_dim)``; default ``nn.Linear``.

    Shapes:
        ``(B, T <= block_size, input_dim) -> (B, T, output_dim)``.
    """

    def __init__(
        self,
        input_dim: int,
        output_dim: int,
        block_size: int,
        *,
        n_layer: int = 4,
        n_head: int = 4,
        n_embd: int = 72,
        dropout: float = 0.1,
        head_builder: HeadBuilder | None = None,
    ) -> None:
        super().__init__()
        if n_embd % n_head:
            raise ValueError(f"n_embd ({n_embd}) must be divisible by n_head ({n_head})")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {dropout!r}")
        self.input_dim, self.block_size = input_dim, block_size
        self.tok_emb = nn.Linear(input_dim, n_embd)
        self.pos_emb = nn.Parameter(torch.zeros(1, block_size, n_embd))
        self.drop = nn.Dropout(dropout)
        layer = nn.TransformerEncoderLayer(
            d_model=n_embd,
            nhead=n_head,
            dim_feedforward=4 * n_embd,
            dropout=dropout,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        self.blocks = nn.TransformerEncoder(layer, n_layer, enable_nested_tensor=False)
        self.ln_f = nn.LayerNorm(n_embd)
        self.head = (head_builder or nn.Linear)(n_embd, output_dim)
        steps = torch.arange(block_size)
        future = torch.zeros(block_size, block_size).masked_fill(
            steps[None, :] > steps[:, None], float("-inf")
        )
        self.register_buffer("causal_mask", future, persistent=False)
        self.apply(init_transformer_weights)
        nn.init.normal_(self.pos_emb, std=0.02)

    def forward(self, x: Tensor) -> Tensor:
        """Apply the transformer.

        Args:
            x: Input tokens, shape ``(B, T, input_dim)`` with ``T <= block_size``.

        Returns:
            Output tokens, shape ``(B, T, output_dim)``; token ``t`` depends on ``x[:, :t+1]``.
        """
        if x.ndim != 3 or x.shape[-1] != self.input_dim or x.shape[1] > self.block_size:
            raise ValueError(
                f"x must have shape (B, T <= {self.block_size}, {self.input_dim}), "
                f"got {tuple(x.shape)}"
            )
        length = x.shape[1]
        h = self.drop(self.tok_emb(x) + self.pos_emb[:, :length])
        h = self.blocks(h, mask=self.causal_mask[:length, :length], is_causal=True)
        return self.head(self.ln_f(h))

    def optim_groups(self, weight_decay: float) -> list[dict]:
        """AdamW groups as minGPT: Linear/attention weights decayed, all else not.

        Biases, LayerNorms, positions and the rational coefficients of a Group-KAN head are in
        the ``weight_decay=0`` group (see ``transformer_optim_groups``).
        """
        return transformer_optim_groups(self, weight_decay)
