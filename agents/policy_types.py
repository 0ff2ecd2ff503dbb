"""Registry of policy families: the name a snapshot records -> its config and policy classes.

A family registers once (``register_policy_type("bet", "pkg.bet_config.BETConfig",
"pkg.bet_policy.BETPolicy")``); snapshots store the name and :func:`build_policy` rebuilds the
policy from the stored config, so loading, evaluation and training never name a policy class.
Classes are given as dotted paths and imported on first use (no import cycles, no cost for
families that are not used).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hydra.utils import get_object

from kan_policy.agents.chunked_policy import ChunkedPolicy, ChunkedPolicyConfig


@dataclass(frozen=True)
class PolicyType:
    """One policy family.

    Attributes:
        name: What snapshots record, e.g. ``"diffusion"``.
        config_class: Dotted path of the config dataclass (with ``from_dict``/``to_dict``).
        policy_class: Dotted path of the policy ``nn.Module`` (built as ``policy_class(config)``).
    """

    name: str
    config_class: str
    policy_class: str

    def config_from_dict(self, config: Mapping[str, Any]) -> ChunkedPolicyConfig:
        """The typed config of a stored config dict (unknown keys are errors)."""
        return get_object(self.config_class).from_dict(config)

    def instantiate(self, config: ChunkedPolicyConfig) -> ChunkedPolicy:
        """A freshly initialised policy of this family.

        Raises:
            TypeError: ``config`` is not this family's config class.
        """
        config_class = get_object(self.config_class)
        if not isinstance(config, config_class):
            raise TypeError(
                f"policy type {self.name!r} takes a {config_class.__name__}, "
                f"got {type(config).__name__}"
            )
        return get_object(self.policy_class)(config)


_POLICY_TYPES: dict[str, PolicyType] = {}


def register_policy_type(name: str, config_class: str, policy_class: str) -> PolicyType:
    """Register a policy family under ``name`` (re-registering the same entry is a no-op).

    Raises:
        ValueError: ``name`` is taken by another entry.
    """
    entry = PolicyType(name, config_class, policy_class)
    if _POLICY_TYPES.get(name, entry) != entry:
        raise ValueError(f"policy type {name!r} is already registered as {_POLICY_TYPES[name]}")
    _POLICY_TYPES[name] = entry
    return entry


def unregister_policy_type(name: str) -> None:
    """Remove a registered family (tests; a no-op for unknown names)."""
    _POLICY_TYPES.pop(name, None)


def get_policy_type(name: str) -> PolicyType:
    """The registered family ``name``.

    Raises:
        ValueError: Unknown name (the message lists the registered ones).
    """
    if name not in _POLICY_TYPES:
        raise ValueError(f"unknown policy type {name!r}; registered: {sorted(_POLICY_TYPES)}")
    return _POLICY_TYPES[name]


def registered_policy_types() -> tuple[str, ...]:
    """Names of the registered families, sorted."""
    return tuple(sorted(_POLICY_TYPES))


register_policy_type(
    "diffusion",
    "kan_policy.agents.policy_config.DiffusionPolicyConfig",
    "kan_policy.agents.diffusion_policy.DiffusionPolicy",
)
register_policy_type(
    "bet", "kan_policy.agents.bet_config.BETPolicyConfig", "kan_policy.agents.bet_policy.BETPolicy"
)
register_policy_type(
    "ibc", "kan_policy.agents.ibc_config.IBCPolicyConfig", "kan_policy.agents.ibc_policy.IBCPolicy"
)
