import io

import pytest
import torch
from torch import nn

from kan_policy.agents.normalizer import LinearNormalizer


def toy_data():
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(200, 3, generator=g) * torch.tensor([1.0, 10.0, 0.1]) + 5.0
    obs[:, 2] = 3.0  # constant dimension
    action = torch.rand(200, 2, generator=g) * 4 - 1
    return {"observation": obs, "action": action}


def test_normalize_is_min_max_to_minus_one_one_per_dimension():
    data = toy_data()
    norm = LinearNormalizer().fit(data)
    act = data["action"]
    lo, hi = act.min(0).values, act.max(0).values
    expected = 2 * (act - lo) / (hi - lo) - 1
    out = norm.normalize("action", act)
    assert torch.allclose(out, expected, atol=1e-6)
    assert torch.allclose(out.min(0).values, torch.full((2,), -1.0), atol=1e-6)
    assert torch.allclose(out.max(0).values, torch.full((2,), 1.0), atol=1e-6)


def test_round_trip_restores_raw_values():
    data = toy_data()
    norm = LinearNormalizer().fit(data)
    x = torch.randn(7, 4, 3) * 5
    assert torch.allclose(
        norm.unnormalize("observation", norm.normalize("observation", x)), x, atol=1e-5
    )


def test_constant_dims_are_shifted_not_scaled():
    norm = LinearNormalizer().fit(toy_data())
    x = torch.tensor([[5.0, 5.0, 3.0], [5.0, 5.0, 3.5]])
    out = norm.normalize("observation", x)
    # constant value 3.0 maps to the range centre 0, and a 0.5 offset stays 0.5 (scale 1)
    assert torch.allclose(out[:, 2], torch.tensor([0.0, 0.5]))
    # a range just under range_eps counts as constant too
    near = torch.stack([torch.zeros(10), torch.linspace(0, 0.9e-4, 10)], dim=1)
    norm2 = LinearNormalizer(range_eps=1e-4).fit({"x": near + 2.0})
    assert torch.allclose(
        norm2.normalize("x", torch.tensor([[2.0, 2.0 + 0.9e-4]]))[0, 1],
        torch.tensor(0.9e-4),
        atol=1e-6,
    )


def test_last_n_dims_gives_per_element_limits():
    g = torch.Generator().manual_seed(1)
    keypoints = torch.rand(50, 9, 2, generator=g) * torch.arange(1, 19.0).view(9, 2)
    norm = LinearNormalizer().fit({"keypoint": keypoints}, last_n_dims=2)
    out = norm.normalize("keypoint", keypoints)
    assert torch.allclose(out.amin(0), torch.full((9, 2), -1.0), atol=1e-6)
    assert torch.allclose(out.amax(0), torch.full((9, 2), 1.0), atol=1e-6)
    with pytest.raises(ValueError, match="feature shape"):
        norm.normalize("keypoint", torch.zeros(3, 2, 9))


def test_fresh_instance_loads_state_dict_also_as_submodule(tmp_path):
    class Policy(nn.Module):
        def __init__(self):
            super().__init__()
            self.net = nn.Linear(2, 2)
            self.normalizer = LinearNormalizer()

    fitted = Policy()
    fitted.normalizer.fit(toy_data())
    fitted.normalizer.fit({"keypoint": torch.rand(10, 9, 2)}, last_n_dims=2)
    buffer = io.BytesIO()
    torch.save(fitted.state_dict(), buffer)
    buffer.seek(0)
    state = torch.load(buffer, weights_only=True)

    fresh = Policy()
    assert "action" not in fresh.normalizer
    fresh.load_state_dict(state)
    assert set(fresh.normalizer.keys()) == {"observation", "action", "keypoint"}
    x = torch.randn(4, 3)
    assert torch.equal(
        fresh.normalizer.normalize("observation", x), fitted.normalizer.normalize("observation", x)
    )
    stats = fresh.normalizer.input_stats("action")
    assert torch.equal(stats["max"], toy_data()["action"].max(0).values)

    standalone = LinearNormalizer()
    standalone.load_state_dict(fitted.normalizer.state_dict())
    assert "keypoint" in standalone and standalone.fields["keypoint"].scale.shape == (9, 2)


def test_fitted_instance_with_other_shapes_refuses_to_load():
    a = LinearNormalizer().fit({"action": torch.rand(10, 2)})
    b = LinearNormalizer().fit({"action": torch.rand(10, 3)})
    with pytest.raises(RuntimeError, match="size mismatch"):
        a.load_state_dict(b.state_dict())


def test_bad_input_raises():
    norm = LinearNormalizer()
    with pytest.raises(ValueError, match="NaN or inf"):
        norm.fit({"a": torch.tensor([[0.0], [float("nan")]])})
    with pytest.raises(ValueError, match="NaN or inf"):
        norm.fit({"a": torch.tensor([[0.0], [float("inf")]])})
    with pytest.raises(ValueError, match="no samples"):
        norm.fit({"a": torch.zeros(0, 2)})
    with pytest.raises(ValueError, match="at least 2 dims"):
        norm.fit({"a": torch.zeros(5)})
    with pytest.raises(ValueError, match="field names"):
        norm.fit({"a.b": torch.zeros(5, 1)})
    with pytest.raises(ValueError, match="last_n_dims"):
        norm.fit({"a": torch.zeros(5, 1)}, last_n_dims=0)
    norm.fit({"a": torch.rand(5, 2)})
    with pytest.raises(KeyError, match="not fitted"):
        norm.normalize("b", torch.zeros(1, 2))
    with pytest.raises(ValueError, match="feature shape"):
        norm.normalize("a", torch.zeros(4, 3))
    with pytest.raises(TypeError, match="floating"):
        norm.normalize("a", torch.zeros(4, 2, dtype=torch.long))
    # a failed fit leaves earlier fields untouched
    with pytest.raises(ValueError):
        norm.fit({"c": torch.rand(5, 2), "a": torch.tensor([[float("nan"), 0.0]])})
    assert "c" not in norm


def test_contains_and_dtype_follow_input():
    norm = LinearNormalizer().fit(toy_data()).to(torch.float64)
    assert "action" in norm and "missing" not in norm
    x = torch.rand(3, 2, dtype=torch.float64)
    assert norm.normalize("action", x).dtype == torch.float64
    assert norm.normalize("action", x.float()).dtype == torch.float32
