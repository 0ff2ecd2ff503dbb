"""Fixed-length window sampling with Diffusion Policy's edge padding, as a TorchRL ``Sampler``.

Diffusion Policy's ``SequenceSampler`` enumerates, for every episode of length ``L``, the window
starts ``-pad_before .. L - horizon + pad_after`` (``L - horizon + pad_before + pad_after + 1``
windows), fills steps outside the episode by repeating its first/last frame, and samples uniformly
over all windows of all episodes.

Why not TorchRL's own units: ``Sequence(length=H - pad_before, burn_in=pad_before,
episode_boundary="pad")`` pads both ends the same way but anchors a window at *every* step, so it
also yields windows with more than ``pad_after`` trailing pads (up to ``H - 1``), i.e. a different
window set and distribution. ``SliceSampler`` is episode-uniform (short episodes over-sampled) and
re-bases left-overhanging windows at the episode start instead of repeating the first frame. The
sampler below emits exactly DP's window set, as a 2-D ``[B, H]`` storage index, so the buffer
returns ``[B, H]`` tensordicts with an ``is_pad`` ``[B, H]`` entry.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage, TensorStorage
from torchrl.data.replay_buffers.writers import ImmutableDatasetWriter

_STATE_FILE = "padded_window_sampler.pt"


def _check_non_negative_int(value: Any, name: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return value


def episode_bounds(episode_ids: Tensor) -> tuple[Tensor, Tensor]:
    """Contiguous runs of equal episode ids.

    Args:
        episode_ids: Integer ids of shape ``(N,)`` (or ``(N, 1)``), one per stored step, each
            episode stored contiguously and in time order.

    Returns:
        ``(first, last)`` int64 tensors of shape ``(E,)``: inclusive storage rows of each episode.

    Raises:
        ValueError: If the ids are not integers of shape ``(N,)``/``(N, 1)`` or an id occurs in two
            separate runs.
    """
    if episode_ids.ndim == 2 and episode_ids.shape[1] == 1:
        episode_ids = episode_ids[:, 0]
    if episode_ids.ndim != 1 or episode_ids.is_floating_point() or episode_ids.dtype == torch.bool:
        raise ValueError(
            f"episode ids must be an integer tensor of shape (N,) or (N, 1), got "
            f"{episode_ids.dtype} {tuple(episode_ids.shape)}"
        )
    episode_ids = episode_ids.cpu()
    if episode_ids.numel() == 0:
        empty = torch.zeros(0, dtype=torch.long)
        return empty, empty
    change = torch.nonzero(episode_ids[1:] != episode_ids[:-1]).flatten() + 1
    first = torch.cat([torch.zeros(1, dtype=torch.long), change])
    last = torch.cat([change - 1, torch.tensor([episode_ids.numel() - 1])])
    if torch.unique(episode_ids).numel() != first.numel():
        raise ValueError("each episode id must occupy one contiguous run of storage rows")
    return first, last


def enumerate_windows(
    first: Tensor, last: Tensor, horizon: int, pad_before: int, pad_after: int
) -> tuple[Tensor, Tensor, Tensor]:
    """All of Diffusion Policy's window starts over episodes given by inclusive row bounds.

    Args:
        first: First storage row of each episode, int64 ``(E,)``.
        last: Last storage row of each episode, int64 ``(E,)``.
        horizon: Window length ``H``.
        pad_before: Maximum number of repeated first frames.
        pad_after: Maximum number of repeated last frames.

    Returns:
        ``(start, episode_first, episode_last)``, int64 ``(W,)`` each: the (possibly out-of-episode)
        storage row where a window starts and the bounds of its episode, in storage order.
    """
    lengths = last - first + 1
    counts = (lengths - horizon + pad_before + pad_after + 1).clamp(min=0)
    episode = torch.repeat_interleave(torch.arange(first.numel()), counts)
    offsets = torch.arange(int(counts.sum())) - torch.repeat_interleave(
        torch.cumsum(counts, 0) - counts, counts
    )
    start = first[episode] - pad_before + offsets
    return start, first[episode], last[episode]


class PaddedWindowSampler(Sampler):
    """Uniform sampler over Diffusion Policy's padded windows of a 1-D ``TensorStorage``.

    ``sample`` returns a ``[B, H]`` int64 storage index (out-of-episode steps clamped to the
    episode's first/last row, i.e. edge repetition) and ``{"is_pad": [B, H] bool}``. The RNG is
    the replay buffer's: pass ``generator=`` to the ``ReplayBuffer`` (it overwrites ``_rng`` of
    its sampler, so a generator kept on the sampler alone would be discarded).

    Args:
        horizon: Window length ``H``.
        pad_before: Maximum repeated first frames, in ``[0, H - 1]`` (DP: ``n_obs_steps - 1``).
        pad_after: Maximum repeated last frames, in ``[0, H - 1]`` (DP: ``n_action_steps - 1``).
        episode_key: Storage key of the per-step episode id.
        without_replacement: ``False`` draws windows i.i.d. uniformly; ``True`` walks a fresh
            random permutation of all windows per epoch (``ran_out`` flags each epoch's end).
            (Not named ``replacement``: TorchRL's sampler metaclass intercepts that keyword.)
        drop_last: Without replacement, skip an epoch's final short batch.
    """

    def __init__(
        self,
        horizon: int,
        pad_before: int = 0,
        pad_after: int = 0,
        *,
        episode_key: NestedKey = "episode",
        without_replacement: bool = False,
        drop_last: bool = False,
    ) -> None:
        self.horizon = _check_non_negative_int(horizon, "horizon", 1)
        self.pad_before = _check_non_negative_int(pad_before, "pad_before")
        self.pad_after = _check_non_negative_int(pad_after, "pad_after")
        if pad_before > horizon - 1 or pad_after > horizon - 1:
            raise ValueError(
                f"pad_before and pad_after must be <= horizon - 1 = {horizon - 1}, got "
                f"{pad_before} and {pad_after}"
            )
        self.episode_key = episode_key
        self.without_replacement = bool(without_replacement)
        self.drop_last = bool(drop_last)
        self._windows: tuple[Tensor, Tensor, Tensor] | None = None
        self._windows_storage_len = -1
        self._epoch_order: Tensor | None = None
        self._epoch_num_windows = -1
        self._ran_out = False

    @property
    def requires_shared_state(self) -> bool:  # type: ignore[override]
        """Without replacement the epoch order is state that data-loader workers cannot copy."""
        return self.without_replacement

    # ------------------------------------------------------------------------ window table

    def windows(self, storage: Storage) -> tuple[Tensor, Tensor, Tensor]:
        """The cached window table of ``storage``, see :func:`enumerate_windows`."""
        if self._windows is None or self._windows_storage_len != len(storage):
            if not isinstance(storage, TensorStorage):
                raise TypeError(
                    f"{type(self).__name__} needs a TensorStorage, got {type(storage).__name__}"
                )
            if storage.ndim != 1:
                raise ValueError(
                    f"{type(self).__name__} needs a 1-D storage, got ndim={storage.ndim}"
                )
            if len(storage) == 0:
                raise RuntimeError("Cannot sample from an empty storage.")
            rows = storage.get(slice(0, len(storage)))
            if not isinstance(rows, TensorDictBase) or self.episode_key not in rows.keys(True):
                raise KeyError(f"storage rows have no episode key {self.episode_key!r}")
            first, last = episode_bounds(rows.get(self.episode_key))
            self._windows = enumerate_windows(
                first, last, self.horizon, self.pad_before, self.pad_after
            )
            if self._windows[0].numel() == 0:
                raise ValueError(
                    f"no episode is long enough for a window (horizon={self.horizon}, "
                    f"pad_before={self.pad_before}, pad_after={self.pad_after})"
                )
            self._windows_storage_len = len(storage)
        return self._windows

    def num_windows(self, storage: Storage) -> int:
        """Number of distinct windows ``W`` in ``storage``."""
        return int(self.windows(storage)[0].numel())

    # ----------------------------------------------------------------------------- sampling

    def _draw_window_ids(self, num_windows: int, batch_size: int) -> Tensor:
        device = None if self._rng is None else self._rng.device
        if not self.without_replacement:
            self._ran_out = False
            return torch.randint(
                0, num_windows, (batch_size,), generator=self._rng, device=device
            ).cpu()
        if (
            self._epoch_order is None
            or self._epoch_order.numel() == 0
            or self._epoch_num_windows != num_windows
        ):
            self._epoch_num_windows = num_windows
            self._epoch_order = torch.randperm(
                num_windows, generator=self._rng, device=device
            ).cpu()
        if self.drop_last and self._epoch_order.numel() < batch_size:
            raise ValueError(
                f"batch_size={batch_size} exceeds the {num_windows} windows; use drop_last=False"
            )
        ids, self._epoch_order = self._epoch_order[:batch_size], self._epoch_order[batch_size:]
        remaining = self._epoch_order.numel()
        self._ran_out = remaining == 0 or (self.drop_last and remaining < batch_size)
        if self._ran_out:
            self._epoch_order = None
        self._remaining_batches = (
            remaining // batch_size if self.drop_last else -(-remaining // batch_size)
        )
        return ids

    def sample(self, storage: Storage, batch_size: int) -> tuple[Tensor, dict]:
        """Draw ``batch_size`` windows.

        Args:
            storage: 1-D ``TensorStorage`` whose rows hold ``episode_key``.
            batch_size: Number of windows ``B``.

        Returns:
            ``(index [B, H] int64, {"is_pad": [B, H] bool})``; fewer than ``B`` rows only for the
            last batch of an epoch without replacement and ``drop_last=False``.
        """
        _check_non_negative_int(batch_size, "batch_size", 1)
        start, ep_first, ep_last = self.windows(storage)
        ids = self._draw_window_ids(start.numel(), batch_size)
        steps = start[ids, None] + torch.arange(self.horizon)
        first, last = ep_first[ids, None], ep_last[ids, None]
        is_pad = (steps < first) | (steps > last)
        return torch.minimum(torch.maximum(steps, first), last), {"is_pad": is_pad}

    @property
    def ran_out(self) -> bool:
        """Whether the last batch ended an epoch (always ``False`` with replacement)."""
        return self._ran_out

    @ran_out.setter
    def ran_out(self, value: bool) -> None:
        self._ran_out = bool(value)

    # --------------------------------------------------------------- storage hooks and state

    def add(self, index: int) -> None:
        """Storage write hook: the window table is rebuilt at the next sample."""
        self._windows = None

    def extend(self, index: Tensor) -> None:
        """Storage write hook: the window table is rebuilt at the next sample."""
        self._windows = None

    def _empty(self) -> None:
        self._windows = None
        self._epoch_order = None
        self._ran_out = False

    def state_dict(self) -> dict[str, Any]:
        """Epoch position (remaining window order) and flags; the window table is derived."""
        return OrderedDict(
            # An empty order (not None) keeps the state tensor-only for memmap checkpoints.
            epoch_order=(
                torch.zeros(0, dtype=torch.long)
                if self._epoch_order is None
                else self._epoch_order.clone()
            ),
            epoch_num_windows=self._epoch_num_windows,
            ran_out=self._ran_out,
        )

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned."""
        order = state_dict["epoch_order"]
        order = torch.as_tensor(order, dtype=torch.long).clone()
        self._epoch_order = order if order.numel() else None
        # A permutation of another window count is discarded at the next sample.
        self._epoch_num_windows = int(state_dict["epoch_num_windows"])
        self._ran_out = bool(state_dict["ran_out"])

    def dumps(self, path: str | Path) -> None:
        """Write :meth:`state_dict` to ``path/padded_window_sampler.pt``."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        torch.save(dict(self.state_dict()), path / _STATE_FILE)

    def loads(self, path: str | Path) -> None:
        """Read what :meth:`dumps` wrote (``weights_only`` load)."""
        self.load_state_dict(torch.load(Path(path) / _STATE_FILE, weights_only=True))

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(horizon={self.horizon}, pad_before={self.pad_before}, "
            f"pad_after={self.pad_after}, without_replacement={self.without_replacement})"
        )


def make_window_buffer(
    data: TensorDictBase,
    *,
    horizon: int,
    n_obs_steps: int,
    n_action_steps: int,
    batch_size: int,
    generator: torch.Generator | None = None,
    episode_key: NestedKey = "episode",
    without_replacement: bool = False,
    drop_last: bool = False,
) -> TensorDictReplayBuffer:
    """Read-only replay buffer over ``data`` that samples DP-padded ``[B, H]`` windows.

    Args:
        data: Per-step demonstrations with batch shape ``(N,)`` and an integer ``episode_key``
            entry; episodes stored contiguously in time order (used in place, not copied).
        horizon: Window length ``H``.
        n_obs_steps: Observation history ``To``; ``pad_before = To - 1``.
        n_action_steps: Executed actions ``Ta``; ``pad_after = Ta - 1``.
        batch_size: Windows per ``sample()``.
        generator: RNG of the sampler (seed it per rank for distinct data-parallel streams).
        episode_key: Key of the per-step episode id.
        without_replacement: ``True`` for epochs without replacement (iterate the buffer once
            per epoch).
        drop_last: Without replacement, skip each epoch's final short batch.

    Returns:
        A ``TensorDictReplayBuffer`` whose ``sample()`` gives ``[B, H]`` tensordicts with an
        ``is_pad`` entry.
    """
    if not isinstance(data, TensorDictBase) or data.batch_dims != 1:
        raise ValueError(f"data must be a TensorDict with batch shape (N,), got {data!r}")
    _check_non_negative_int(batch_size, "batch_size", 1)
    _check_non_negative_int(horizon, "horizon", 1)
    _check_non_negative_int(n_obs_steps, "n_obs_steps", 1)
    _check_non_negative_int(n_action_steps, "n_action_steps", 1)
    if n_obs_steps - 1 + n_action_steps > horizon:
        raise ValueError(
            f"n_action_steps must be <= horizon - n_obs_steps + 1 = {horizon - n_obs_steps + 1}, "
            f"got horizon={horizon}, n_obs_steps={n_obs_steps}, n_action_steps={n_action_steps}"
        )
    sampler = PaddedWindowSampler(
        horizon,
        n_obs_steps - 1,
        n_action_steps - 1,
        episode_key=episode_key,
        without_replacement=without_replacement,
        drop_last=drop_last,
    )
    buffer = TensorDictReplayBuffer(
        storage=TensorStorage(data),
        sampler=sampler,
        writer=ImmutableDatasetWriter(),
        batch_size=batch_size,
        generator=generator,
    )
    sampler.windows(buffer.storage)  # fail on bad episode data now, not at the first sample
    return buffer
