from collections import Counter

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from kan_policy.agents.window_sampler import PaddedWindowSampler, make_window_buffer

LENGTHS = (5, 9)
HORIZON, N_OBS, N_ACT = 4, 2, 3  # pad_before = 1, pad_after = 2


def toy_dataset(lengths=LENGTHS):
    """Episodes whose step value encodes (episode, time): 100 * episode + time."""
    steps = torch.cat([100 * e + torch.arange(n) for e, n in enumerate(lengths)])
    episode = torch.cat([torch.full((n,), e) for e, n in enumerate(lengths)])
    obs = torch.stack([steps.float(), -steps.float()], dim=-1)
    return TensorDict(
        {"episode": episode, "step": steps, "observation": obs}, batch_size=[len(steps)]
    )


def expected_windows(lengths=LENGTHS, horizon=HORIZON, pad_before=N_OBS - 1, pad_after=N_ACT - 1):
    """DP's SequenceSampler enumeration, written out with plain loops."""
    windows = []
    for e, length in enumerate(lengths):
        for start in range(-pad_before, length - horizon + pad_after + 1):
            values, pads = [], []
            for k in range(horizon):
                time = start + k
                pads.append(time < 0 or time >= length)
                values.append(100 * e + min(max(time, 0), length - 1))
            windows.append((tuple(values), tuple(pads)))
    return windows


def one_epoch(buffer):
    out = []
    for batch in buffer:
        out += list(zip(map(tuple, batch["step"].tolist()), map(tuple, batch["is_pad"].tolist())))
    return out


def test_one_epoch_yields_exactly_dp_windows_with_padding():
    expected = expected_windows()
    assert len(expected) == sum(n - HORIZON + (N_OBS - 1) + (N_ACT - 1) + 1 for n in LENGTHS)
    buffer = make_window_buffer(
        toy_dataset(),
        horizon=HORIZON,
        n_obs_steps=N_OBS,
        n_action_steps=N_ACT,
        batch_size=4,
        generator=torch.Generator().manual_seed(0),
        without_replacement=True,
    )
    assert buffer.sampler.num_windows(buffer.storage) == len(expected)
    assert sorted(one_epoch(buffer)) == sorted(expected)
    # the next epoch covers them again, in another order
    second = one_epoch(buffer)
    assert sorted(second) == sorted(expected)


def test_sample_shape_and_edge_repetition_of_all_keys():
    buffer = make_window_buffer(
        toy_dataset(),
        horizon=HORIZON,
        n_obs_steps=N_OBS,
        n_action_steps=N_ACT,
        batch_size=64,
        generator=torch.Generator().manual_seed(1),
    )
    batch = buffer.sample()
    assert batch.batch_size == (64, HORIZON)
    assert batch["is_pad"].dtype == torch.bool and batch["observation"].shape == (64, HORIZON, 2)
    assert torch.equal(batch["observation"][..., 0], batch["step"].float())
    # padded steps repeat the nearest real frame of the same episode
    episode = batch["episode"]
    assert (episode == episode[:, :1]).all()
    assert batch["is_pad"].any()


def test_uniform_over_windows_not_over_episodes():
    lengths = (5, 30)
    data = toy_dataset(lengths)
    sampler = PaddedWindowSampler(HORIZON, N_OBS - 1, N_ACT - 1)
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(len(data)),
        sampler=sampler,
        batch_size=1,
        generator=torch.Generator().manual_seed(2),
    )
    buffer.extend(data)
    expected = expected_windows(lengths)
    per_window = 200
    index, info = sampler.sample(buffer.storage, per_window * len(expected))
    steps = data["step"][index]
    drawn = list(zip(map(tuple, steps.tolist()), map(tuple, info["is_pad"].tolist())))
    counts = Counter(drawn)
    assert set(counts) == set(expected)
    # binomial std is about sqrt(200) = 14: allow 5 std
    assert all(abs(counts[w] - per_window) < 70 for w in expected)
    # episode-uniform sampling would give each episode half of the draws
    short_share = sum(1 for w, _ in drawn if w[0] < 100) / len(drawn)
    assert abs(short_share - 5 / len(expected)) < 0.03


def test_seeded_generator_is_deterministic_and_ranks_differ():
    def stream(seed):
        buffer = make_window_buffer(
            toy_dataset(),
            horizon=HORIZON,
            n_obs_steps=N_OBS,
            n_action_steps=N_ACT,
            batch_size=8,
            generator=torch.Generator().manual_seed(seed),
        )
        return torch.stack([buffer.sample()["step"] for _ in range(3)])

    torch.manual_seed(0)
    global_state = torch.get_rng_state()
    first = stream(10)
    # the buffer's generator is used, not the global RNG (TorchRL's set_rng pitfall)
    assert torch.equal(torch.get_rng_state(), global_state)
    assert torch.equal(first, stream(10))
    assert not torch.equal(first, stream(11))


def test_extending_the_storage_rebuilds_the_window_table():
    data = toy_dataset((5, 9, 6))
    sampler = PaddedWindowSampler(HORIZON, N_OBS - 1, N_ACT - 1)
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(len(data)), sampler=sampler, batch_size=2
    )
    buffer.extend(data[:14])
    assert sampler.num_windows(buffer.storage) == len(expected_windows((5, 9)))
    buffer.extend(data[14:])
    assert sampler.num_windows(buffer.storage) == len(expected_windows((5, 9, 6)))


def test_without_replacement_state_dict_resumes_the_epoch(tmp_path):
    def make():
        return make_window_buffer(
            toy_dataset(),
            horizon=HORIZON,
            n_obs_steps=N_OBS,
            n_action_steps=N_ACT,
            batch_size=3,
            generator=torch.Generator().manual_seed(5),
            without_replacement=True,
        )

    reference = make()
    reference.sample()
    # through a memmapped TensorDict, as TorchRL checkpoints store hook state
    TensorDict(reference.sampler.state_dict()).memmap(tmp_path / "sampler")
    state = TensorDict.load_memmap(tmp_path / "sampler").to_dict()
    expected_next = reference.sample()["step"]
    resumed = make()
    resumed.sampler.load_state_dict(state)
    resumed.set_rng(torch.Generator().manual_seed(99))  # the stored order, not the RNG, decides
    assert torch.equal(resumed.sample()["step"], expected_next)


def test_drop_last_skips_the_short_batch():
    buffer = make_window_buffer(
        toy_dataset(),
        horizon=HORIZON,
        n_obs_steps=N_OBS,
        n_action_steps=N_ACT,
        batch_size=4,
        generator=torch.Generator().manual_seed(0),
        without_replacement=True,
        drop_last=True,
    )
    sizes = [len(b) for b in buffer]
    assert sizes == [4] * (len(expected_windows()) // 4)


def test_bad_data_and_arguments_raise():
    data = toy_dataset()
    kwargs = {"horizon": HORIZON, "n_obs_steps": N_OBS, "n_action_steps": N_ACT, "batch_size": 2}
    with pytest.raises(ValueError, match="n_action_steps"):
        make_window_buffer(data, **{**kwargs, "n_action_steps": HORIZON})
    with pytest.raises(ValueError, match="no episode is long enough"):
        make_window_buffer(data, **{**kwargs, "horizon": 12, "n_action_steps": 1, "n_obs_steps": 1})
    shuffled = data.clone()
    shuffled["episode"] = torch.tensor([0, 1] * 7)
    with pytest.raises(ValueError, match="contiguous"):
        make_window_buffer(shuffled, **kwargs)
    with pytest.raises(KeyError, match="episode"):
        make_window_buffer(data.exclude("episode"), **kwargs)
    float_ids = data.clone()
    float_ids["episode"] = float_ids["episode"].float()
    with pytest.raises(ValueError, match="integer"):
        make_window_buffer(float_ids, **kwargs)
    with pytest.raises(ValueError, match="pad_before"):
        PaddedWindowSampler(4, pad_before=4)
    with pytest.raises(ValueError, match="batch_size"):
        make_window_buffer(data, **{**kwargs, "batch_size": 0})
