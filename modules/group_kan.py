"""GroupKAN: KAT's Group-KAN MLP block (eq. (8) of the KAN Policy paper)."""

import math

import torch
from torch import Tensor, nn

from kan_policy.modules.group_rational import KAT_NUM_GROUPS, GroupRational


class GroupKAN(nn.Module):
    r"""Group-KAN block: ``fc2(drop(K2(fc1(drop(K1(x))))))`` (eq. (8)).

    ``K1`` and ``K2`` are :class:`~kan_policy.modules.group_rational.GroupRational` activations,
    ``K1`` initialised as the identity and ``K2`` as GELU; ``fc1``/``fc2`` are ``nn.Linear``
    with PyTorch's default init. The order follows KAT's ``KAN`` block: act1 -> drop1 -> fc1 ->
    act2 -> drop2 -> fc2. All rational coefficients are ordinary trainable parameters (the KAN
    Policy code never optimised them); use
    :func:`~kan_policy.modules.group_rational.rational_param_groups` to keep them out of weight
    decay.

    Args:
        in_features: Input width ``C_in`` (divisible by ``num_groups``).
        hidden_features: Hidden width (divisible by ``num_groups``); defaults to ``in_features``.
        out_features: Output width; defaults to ``in_features``.
        num_groups: Rational groups of ``K1`` and ``K2``; must divide ``in_features`` and
            ``hidden_features``. Defaults to the largest such divisor up to KAT's default
            ``KAT_NUM_GROUPS`` (8; e.g. 3 for ``GroupKAN(3)``, 6 for ``GroupKAN(12)``).
        drop: Dropout probability after each rational.
        formula: Rational formula, ``"paper"`` or ``"kat_kernel"`` (see ``GroupRational``).
        device: Device of all parameters.
        dtype: Floating dtype of all parameters.

    Shapes:
        ``(..., C_in) -> (..., out_features)``.
    """

    def __init__(
        self,
        in_features: int,
        hidden_features: int | None = None,
        out_features: int | None = None,
        num_groups: int | None = None,
        drop: float = 0.0,
        *,
        formula: str = "paper",
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        hidden_features = in_features if hidden_features is None else hidden_features
        out_features = in_features if out_features is None else out_features
        for name, width in (("in_features", in_features), ("hidden_features", hidden_features)):
            if isinstance(width, bool) or not isinstance(width, int) or width < 1:
                raise ValueError(f"{name} must be an int >= 1, got {width!r}")
        common = math.gcd(in_features, hidden_features)
        if num_groups is None:
            num_groups = max(g for g in range(1, KAT_NUM_GROUPS + 1) if common % g == 0)
        elif isinstance(num_groups, bool) or not isinstance(num_groups, int) or num_groups < 1:
            raise ValueError(f"num_groups must be None or an int >= 1, got {num_groups!r}")
        elif common % num_groups:
            valid = [g for g in range(1, common + 1) if common % g == 0]
            raise ValueError(
                f"num_groups={num_groups} must divide in_features={in_features} and "
                f"hidden_features={hidden_features}; valid values: {valid}"
            )
        if not 0.0 <= drop < 1.0:
            raise ValueError(f"drop must be in [0, 1), got {drop!r}")
        factory = {"device": device, "dtype": dtype}
        self.act1 = GroupRational(num_groups, init="identity", formula=formula, **factory)
        self.drop1 = nn.Dropout(drop)
        self.fc1 = nn.Linear(in_features, hidden_features, **factory)
        self.act2 = GroupRational(num_groups, init="gelu", formula=formula, **factory)
        self.drop2 = nn.Dropout(drop)
        self.fc2 = nn.Linear(hidden_features, out_features, **factory)

    def reset_parameters(self) -> None:
        """Re-initialise as the constructor does (e.g. after ``to_empty``)."""
        for layer in (self.act1, self.fc1, self.act2, self.fc2):
            layer.reset_parameters()

    def forward(self, x: Tensor) -> Tensor:
        """Apply the block.

        Args:
            x: Inputs, shape ``(..., C_in)``.

        Returns:
            Outputs, shape ``(..., out_features)``.
        """
        if x.dim() < 1 or x.shape[-1] != self.fc1.in_features:
            raise ValueError(
                f"x must have shape (..., {self.fc1.in_features}) (in_features), "
                f"got {tuple(x.shape)}"
            )
        x = self.fc1(self.drop1(self.act1(x)))
        return self.fc2(self.drop2(self.act2(x)))
