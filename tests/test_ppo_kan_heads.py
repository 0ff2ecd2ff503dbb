"""KAN modules inside a TorchRL agent: PPO with a KANLinear actor and a GroupKAN value head,
advantages from TorchRL's default GAE (which calls the value network under ``torch.func.vmap``)."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs import GymEnv
from torchrl.modules import MLP, OneHotCategorical, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from kan_policy.modules import GroupKAN, KANLinear

pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")

OBS_DIM, NUM_ACTIONS = 4, 2  # CartPole-v1


def _value_head() -> ValueOperator:
    return ValueOperator(GroupKAN(OBS_DIM, hidden_features=16, out_features=1), ["observation"])


def _actor(action_spec) -> ProbabilisticActor:
    net = MLP(in_features=OBS_DIM, out_features=NUM_ACTIONS, num_cells=[16], layer_class=KANLinear)
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=["observation"], out_keys=["logits"]),
        in_keys=["logits"],
        spec=action_spec,
        distribution_class=OneHotCategorical,
        return_log_prob=True,
    )


def test_default_gae_over_a_group_kan_value_head():
    torch.manual_seed(0)
    value = _value_head()
    steps = 6
    done = torch.zeros(1, steps, 1, dtype=torch.bool)
    done[0, 3] = True
    data = TensorDict(
        {
            "observation": torch.randn(1, steps, OBS_DIM),
            "next": {
                "observation": torch.randn(1, steps, OBS_DIM),
                "reward": torch.ones(1, steps, 1),
                "done": done,
                "terminated": done.clone(),
            },
        },
        batch_size=[1, steps],
    )
    GAE(gamma=0.9, lmbda=0.95, value_network=value)(data)
    with torch.no_grad():
        expected = value(data.select("observation").clone())["state_value"]
    assert torch.allclose(data["state_value"], expected, atol=1e-6)
    assert torch.isfinite(data["advantage"]).all() and torch.isfinite(data["value_target"]).all()


@pytest.mark.slow
def test_ppo_on_cartpole_with_kan_actor_and_group_kan_value_head():
    torch.manual_seed(0)
    env = GymEnv("CartPole-v1")
    env.set_seed(0)
    actor, value = _actor(env.action_spec), _value_head()
    loss = ClipPPOLoss(actor, value, entropy_coeff=1e-3)
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)  # GAE, vmap on (TorchRL's default)
    optimizer = torch.optim.Adam(loss.parameters(), lr=3e-4)
    collector = Collector(env, actor, frames_per_batch=64, total_frames=4 * 64)
    before = [p.detach().clone() for p in value.parameters()]
    for batch in collector:
        for _ in range(2):
            loss.value_estimator(batch)
            terms = loss(batch)
            total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
            assert torch.isfinite(total)
            optimizer.zero_grad()
            total.backward()
            optimizer.step()
    collector.shutdown()
    assert all(not torch.equal(b, p) for b, p in zip(before, value.parameters()))
