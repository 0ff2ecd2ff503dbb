"""The valid range of the `KP/*` envs' reset seeds: one definition, checked where seeds enter."""

from __future__ import annotations

#: Reset seeds lie in ``[0, SEED_LIMIT)``: Push-T draws its initial state with Diffusion Policy's
#: ``np.random.RandomState(seed)``, which takes 32-bit seeds.
SEED_LIMIT = 2**32


def check_seed_range(first: int, count: int = 1, *, name: str = "seed") -> None:
    """Raises ValueError unless the reset seeds ``first .. first + count - 1`` are all valid.

    Args:
        first: The first reset seed.
        count: How many consecutive seeds from ``first`` will be used (>= 1).
        name: What the user set (an option or config key), for the message.
    """
    if isinstance(first, bool) or not isinstance(first, int):
        raise ValueError(f"{name} must be an int, got {first!r}")
    last = first + max(count, 1) - 1
    if first < 0 or last >= SEED_LIMIT:
        span = f"{first}" if last == first else f"{first}..{last}"
        raise ValueError(
            f"{name}: reset seed(s) {span} outside the valid range 0..{SEED_LIMIT - 1} (2**32 - 1)"
        )
