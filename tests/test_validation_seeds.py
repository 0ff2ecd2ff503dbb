"""What selects runs on the validation seeds; the test seeds only report."""

import pytest
from hydra import compose, initialize_config_dir
from test_recipes import RECIPES, TINY_MODEL_OVERRIDES, _write_synthetic_pusht_dataset


@pytest.fixture
def recipe(monkeypatch):
    """``offline_recipe`` and ``config_schema``, imported in this process."""
    monkeypatch.syspath_prepend(str(RECIPES))
    import config_schema
    import offline_recipe

    return offline_recipe, config_schema


def _config(config_schema, *overrides):
    config_schema.register_schema()
    with initialize_config_dir(config_dir=str(RECIPES / "configs"), version_base="1.3"):
        return compose(config_name="kp_c_offline", overrides=list(overrides))


def test_validation_seeds_default_apart_from_the_test_seeds(recipe):
    _, config_schema = recipe
    cfg = _config(config_schema)
    assert cfg.eval.start_seed == 100000 and cfg.eval.validation_start_seed == 200000
    config_schema.validate(cfg)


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
        *(f"+model.overrides.{item}" for item in TINY_MODEL_OVERRIDES["kp_c"]),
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
