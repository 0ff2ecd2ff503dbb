"""The one table of trainable variants: name, paper label, policy family, config, baseline.

The training entry points, the comparison, snapshot evaluation and the reports read it; a new
variant is one row here (plus its denoiser or policy family, and a config file only where its
training settings differ from an existing one's).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Variant:
    """One trainable variant.

    Attributes:
        name: Config/CLI name, e.g. ``"kp_c"`` (``model.name`` in the training config; for the
            diffusion family also the denoiser's name in ``kan_policy.modules.denoiser_factory``).
        label: The paper's name, e.g. ``"KP-C"`` (records, tables, plots).
        policy_type: Its family in :mod:`~kan_policy.agents.policy_types`.
        config: Training config file stem in ``kan_policy/agents/training/configs`` (a variant
            that trains like another shares its file; ``model.name`` is set to ``name``).
        baseline: Name of the variant it is compared against (``None``: it is a baseline).
        paper_tables: The paper's tables it appears in (``"I"`` main comparison, ``"II"``
            Group-KAN on BET, IBC and DP-C, ``"III"`` module ablation).
    """

    name: str
    label: str
    policy_type: str
    config: str
    baseline: str | None
    paper_tables: tuple[str, ...]


VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant("dp_c", "DP-C", "diffusion", "dp_c_offline", None, ("I", "II")),
        Variant("kp_c", "KP-C", "diffusion", "kp_c_offline", "dp_c", ("I",)),
        Variant("dp_t", "DP-T", "diffusion", "dp_t_offline", None, ("I",)),
        Variant("kp_t", "KP-T", "diffusion", "kp_t_offline", "dp_t", ("I",)),
        Variant(
            "dp_c_groupkan", "DP-C+Group-KAN", "diffusion", "dp_c_offline", "dp_c", ("II", "III")
        ),
        Variant("dp_t_kanlinear", "DP-T+KANLinear", "diffusion", "dp_t_offline", "dp_t", ("III",)),
        Variant("bet", "BET", "bet", "bet_offline", None, ("II",)),
        Variant("bet_groupkan", "BET+Group-KAN", "bet", "bet_offline", "bet", ("II",)),
        Variant("ibc", "IBC", "ibc", "ibc_offline", None, ("II",)),
        Variant("ibc_groupkan", "IBC+Group-KAN", "ibc", "ibc_offline", "ibc", ("II",)),
    )
}


def get_variant(name: str) -> Variant:
    """The variant ``name``.

    Raises:
        ValueError: Unknown name (the message lists the variants).
    """
    if name not in VARIANTS:
        raise ValueError(f"variant must be one of {list(VARIANTS)}, got {name!r}")
    return VARIANTS[name]


def variant_label(name: str) -> str:
    """The paper's label of ``name`` (``name`` itself for a variant not in the table)."""
    return VARIANTS[name].label if name in VARIANTS else name


def table_variants(paper_table: str) -> tuple[str, ...]:
    """The variants of one of the paper's tables, in table order.

    Raises:
        ValueError: A table no variant appears in (the message lists the tables).
    """
    tables = sorted({t for v in VARIANTS.values() for t in v.paper_tables})
    if paper_table not in tables:
        raise ValueError(f"paper table must be one of {tables}, got {paper_table!r}")
    return tuple(v.name for v in VARIANTS.values() if paper_table in v.paper_tables)


def comparison_pairs(names: Sequence[str]) -> list[tuple[str, str]]:
    """``(label, baseline label)`` of every variant in ``names`` whose baseline is also there."""
    present = set(names)
    return [
        (VARIANTS[n].label, VARIANTS[VARIANTS[n].baseline].label)
        for n in names
        if n in VARIANTS and VARIANTS[n].baseline in present
    ]
