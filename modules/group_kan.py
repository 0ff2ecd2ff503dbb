"""GroupKAN: KAT's Group-KAN MLP block (eq. (8) of the KAN Policy paper)."""

from torch import Tensor, nn

from kan_policy.modules.group_rational import GroupRational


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
        num_groups: Rational groups of ``K1`` and ``K2``.
        drop: Dropout probability after each rational.
        formula: Rational formula, ``"paper"`` or ``"kat_kernel"`` (see ``GroupRational``).

    Shapes:
        ``(..., C_in) -> (..., out_features)``.
    """

    def __init__(
        self,
        in_features: int,
        hidden_features: int | None = None,
        out_features: int | None = None,
        num_groups: int = 8,
        drop: float = 0.0,
        *,
        formula: str = "paper",
    ) -> None:
        super().__init__()
        hidden_features = in_features if hidden_features is None else hidden_features
        out_features = in_features if out_features is None else out_features
        for name, width in (("in_features", in_features), ("hidden_features", hidden_features)):
            if isinstance(width, bool) or not isinstance(width, int) or width < 1:
                raise ValueError(f"{name} must be an int >= 1, got {width!r}")
            if isinstance(num_groups, int) and num_groups >= 1 and width % num_groups:
                raise ValueError(f"{name}={width} must be divisible by num_groups={num_groups}")
        if not 0.0 <= drop < 1.0:
            raise ValueError(f"drop must be in [0, 1), got {drop!r}")
        self.act1 = GroupRational(num_groups, init="identity", formula=formula)
        self.drop1 = nn.Dropout(drop)
        self.fc1 = nn.Linear(in_features, hidden_features)
        self.act2 = GroupRational(num_groups, init="gelu", formula=formula)
        self.drop2 = nn.Dropout(drop)
        self.fc2 = nn.Linear(hidden_features, out_features)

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
