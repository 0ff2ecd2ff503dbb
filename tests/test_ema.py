import pytest
import torch
from torch import nn

from kan_policy.agents.ema import EMAModel, ema_decay


def dp_decay(optimization_step, power=0.75, inv_gamma=1.0, max_value=0.9999):
    """Diffusion Policy's EMAModel.get_decay, written out independently."""
    step = max(0, optimization_step - 1)
    if step <= 0:
        return 0.0
    return max(0.0, min(1 - (1 + step / inv_gamma) ** -power, max_value))


class Tracked(nn.Module):
    def __init__(self):
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(3))
        self.frozen = nn.Parameter(torch.zeros(2), requires_grad=False)
        self.norm = nn.BatchNorm1d(3)
        self.register_buffer("stat", torch.zeros(4))

    def forward(self, x):
        return self.norm(x * self.weight)


def test_decay_sequence_matches_formula():
    assert ema_decay(0) == 0.0 and ema_decay(1) == 0.0
    assert ema_decay(2) == pytest.approx(1 - 2**-0.75)
    for n in (3, 10, 1000):
        assert ema_decay(n) == pytest.approx(1 - n**-0.75)
    assert ema_decay(10**9) == 0.9999
    ema = EMAModel(Tracked())
    assert [ema.decay_at(n) for n in range(50)] == pytest.approx([dp_decay(n) for n in range(50)])


def test_average_equals_closed_form_recursion():
    model = Tracked()
    ema = EMAModel(model)
    values = torch.randn(30, 3, generator=torch.Generator().manual_seed(0))
    expected = torch.zeros(3, dtype=torch.float64)
    for k, value in enumerate(values):
        with torch.no_grad():
            model.weight.copy_(value)
        ema.update(model)
        decay = dp_decay(k)
        expected = decay * expected + (1 - decay) * value.double()
    assert ema.num_updates == 30
    assert torch.allclose(ema.module.weight.double(), expected, atol=1e-6)
    assert not torch.allclose(ema.module.weight, model.weight)


def test_buffers_frozen_and_batchnorm_parameters_are_copied():
    model = Tracked()
    ema = EMAModel(model)
    ema.update(model)
    for k in range(3):
        with torch.no_grad():
            model.stat.fill_(k + 1.0)
            model.frozen.fill_(-(k + 1.0))
            model.norm.weight.fill_(k + 2.0)
        model.norm(torch.randn(5, 3))  # running stats move
        ema.update(model)
        assert torch.equal(ema.module.stat, model.stat)
        assert torch.equal(ema.module.frozen, model.frozen)
        assert torch.equal(ema.module.norm.weight, model.norm.weight)
        assert torch.equal(ema.module.norm.running_mean, model.norm.running_mean)
    assert not any(p.requires_grad for p in ema.module.parameters())


def test_state_dict_round_trip_resumes_the_schedule():
    model = Tracked()
    ema = EMAModel(model)
    values = torch.randn(12, 3, generator=torch.Generator().manual_seed(1))
    for value in values[:6]:
        with torch.no_grad():
            model.weight.copy_(value)
        ema.update(model)
    resumed = EMAModel(Tracked())
    resumed.load_state_dict(ema.state_dict())
    assert resumed.num_updates == 6
    for value in values[6:]:
        with torch.no_grad():
            model.weight.copy_(value)
        ema.update(model)
        resumed.update(model)
    assert torch.equal(resumed.module.weight, ema.module.weight)
    x = torch.randn(4, 3)
    resumed.eval()
    ema.eval()
    assert torch.equal(resumed(x), ema(x))


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="power"):
        EMAModel(Tracked(), power=0)
    with pytest.raises(ValueError, match="max_value"):
        EMAModel(Tracked(), max_value=1.5)
    with pytest.raises(ValueError, match="parameters"):
        EMAModel(Tracked()).update(nn.Linear(3, 3))
