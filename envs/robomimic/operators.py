"""Which operator made each episode: ``kp:`` dataset metadata and robomimic's ``mh`` filter keys.

robomimic's MH files name each demonstration's teleoperator with filter keys (``mask/<key>``:
demo names as bytes): one per operator (``better_operator_1`` ... ``worse_operator_2``, the
names of :data:`~kan_policy.envs.robomimic.mh_expert.OPERATORS`) and one per proficiency level
(``better``, ``okay``, ``worse``: its two operators' demos). A ``kp:`` dataset's episode
operators (:func:`episode_operators`) are

* collected from the ``mh`` source: ``operator_of`` of the episode's entry in ``episode_seeds``;
* imported from a robomimic file: the operator key whose mask holds the episode's demo (read
  from the ``masks`` and ``demo_names`` the importer stores); ``None`` for a demo in none.

Other datasets (the ph ``expert`` source, files without operator keys) have none.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from kan_policy.envs.robomimic.mh_expert import OPERATORS, PROFICIENCY_LEVELS, operator_of
from kan_policy.envs.robomimic.task import MH_SOURCE

#: operator name (its filter key) -> proficiency level (its level's filter key).
PROFICIENCY = {o.name: o.proficiency for o in OPERATORS}


def episode_operators(metadata: Mapping[str, Any]) -> list[str | None] | None:
    """Each episode's operator name (module doc), episode order; ``None``: no operators known.

    Raises:
        ValueError: An imported demo in two operators' masks.
    """
    if metadata.get("source") == MH_SOURCE:
        return [operator_of(int(seed)).name for seed in metadata["episode_seeds"]]
    masks, demos = metadata.get("masks") or {}, metadata.get("demo_names")
    if demos is None:
        return None
    return demo_operators(demos, masks)


def demo_operators(
    demos: Sequence[str], masks: Mapping[str, Sequence[str]]
) -> list[str | None] | None:
    """The operator of each demo by a file's operator masks; ``None`` if it has none.

    Args:
        demos: Demo names (``"demo_12"``).
        masks: Filter key -> demo names (other keys than the operators' are ignored).

    Raises:
        ValueError: A demo in two operators' masks (the message names both).
    """
    keys = [name for name in PROFICIENCY if name in masks]
    if not keys:
        return None
    operator: dict[str, str] = {}
    for key in keys:
        for demo in masks[key]:
            if operator.setdefault(demo, key) != key:
                raise ValueError(f"{demo} is in two operators' masks: {operator[demo]}, {key}")
    return [operator.get(demo) for demo in demos]


def operator_masks(demos: Sequence[str], operators: Sequence[str | None]) -> dict[str, list[str]]:
    """The MH files' operator and proficiency filter keys -> demo names (all nine, maybe empty).

    Args:
        demos: Demo names, one per episode.
        operators: Each demo's operator name (:func:`episode_operators`), ``None``: unknown.
    """
    masks: dict[str, list[str]] = {level: [] for level in PROFICIENCY_LEVELS}
    masks.update({name: [] for name in PROFICIENCY})
    for demo, operator in zip(demos, operators, strict=True):
        if operator is not None:
            masks[operator].append(demo)
            masks[PROFICIENCY[operator]].append(demo)
    return masks
