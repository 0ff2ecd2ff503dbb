"""What selects runs on the validation seeds; the test seeds only report."""

import pytest
from test_recipes import _write_synthetic_pusht_dataset

from kan_policy.agents.training import config_schema, offline_run
from kan_policy.agents.training.hydra_entry import compose_config
from kan_policy.envs import get_task


@pytest.fixture
def recipe():
    """The training run and the config schema (library modules)."""
    return offline_run, config_schema


def _config(config_schema, *overrides):
    return compose_config("kp_c", overrides)


def test_validation_seeds_default_apart_from_the_test_seeds(recipe):
    _, config_schema = recipe
    cfg = _config(config_schema)
    config_schema.validate(cfg)
    assert cfg.eval.start_seed is None  # the task's test seeds
    assert get_task(cfg.env).test_start_seed == 100000 and cfg.eval.validation_start_seed == 200000


def test_validation_seeds_overlapping_the_test_seeds_are_refused(recipe):
    _, config_schema = recipe
    cfg = _config(config_schema, "eval.validation_start_seed=100045")
    with pytest.raises(ValueError, match=r"eval.validation_start_seed=100045 .* overlap"):
        config_schema.validate(cfg)


def test_evaluation_during_training_runs_on_the_validation_seeds(
    recipe, monkeypatch, tmp_path, eager_kan, single_thread
):
    offline_recipe, config_schema = recipe
    _write_synthetic_pusht_dataset(tmp_path / "data")
    cfg = _config(
        config_schema,
        f"run_dir={tmp_path / 'run'}",
        f"data.root={tmp_path / 'data'}",
        "data.generate=false",
        "policy.horizon=8",
        "policy.n_action_steps=4",
        "policy.num_inference_steps=2",
        "train.steps=2",
        "train.batch_size=4",
        "train.eval_interval=1",
        "train.progress_bar=false",
        "logger.backend=",
        "optim.warmup_steps=1",
        "eval.episodes=1",
        "eval.max_steps=8",
        "eval.during_training_episodes=1",
        "model.preset=tiny",
    )
    first_seeds = []
    real_evaluate_policy = offline_recipe.evaluate_policy

    def spy(*args, start_seed, **kwargs):
        first_seeds.append(start_seed)
        return real_evaluate_policy(*args, start_seed=start_seed, **kwargs)

    monkeypatch.setattr(offline_recipe, "evaluate_policy", spy)
    assert offline_recipe.run(cfg) is not None
    # Two evaluations during training (steps 1 and 2), then the final test.
    assert first_seeds == [200000, 200000, 100000]
