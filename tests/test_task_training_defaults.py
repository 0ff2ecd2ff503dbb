"""A task's own training defaults (``TaskSpec.training_defaults``) and who wins over them."""

import dataclasses
import subprocess
import sys

import pytest

from kan_policy.agents.training.config_schema import (
    DataConfig,
    OptimConfig,
    PolicyConfig,
    TrainConfig,
    config_file_keys,
    task_demo_count,
)
from kan_policy.agents.training.hydra_entry import compose_config
from kan_policy.envs.task_registry import get_task, register_task, unregister_task

PUSH_CUP, LIFT = "KP/RM65PushCup-v0", "KP/Lift-v0"


def test_the_task_default_replaces_the_schema_default():
    assert get_task(PUSH_CUP).training_defaults["data.episodes"] != DataConfig.episodes
    assert compose_config("kp_c", [f"env={PUSH_CUP}"]).data.episodes == 410
    lift = compose_config("dp_c", [f"env={LIFT}"])
    assert lift.policy.n_action_steps == 8 != PolicyConfig.n_action_steps
    assert lift.data.episodes == 200


def test_the_user_and_the_variant_config_win_over_the_task():
    assert compose_config("kp_c", [f"env={PUSH_CUP}", "data.episodes=7"]).data.episodes == 7
    # BET's config file executes one action per chunk; Lift's 8 must not replace it.
    assert compose_config("bet", [f"env={LIFT}"]).policy.n_action_steps == 1
    # The default task (Push-T) sets its lr schedule, horizon and batch: the schema's other
    # values stay.
    push_t = compose_config("kp_c")
    assert push_t.data.episodes == DataConfig.episodes
    assert push_t.optim.schedule == "constant" != OptimConfig.schedule
    assert push_t.policy.horizon == 8 != PolicyConfig.horizon
    assert push_t.train.batch_size == 512 != TrainConfig.batch_size
    # A key the variant's file sets stays, even at the schema's value (BET and IBC: batch 256).
    assert compose_config("ibc").train.batch_size == TrainConfig.batch_size
    assert compose_config("bet").train.batch_size == TrainConfig.batch_size
    assert compose_config("kp_c", ["optim.schedule=cosine"]).optim.schedule == "cosine"


def test_config_file_keys_are_the_dotted_keys_a_file_sets(tmp_path):
    path = tmp_path / "variant.yaml"
    path.write_text(
        "defaults:\n  - offline_schema\nmodel:\n  name: kp_c\noptim:\n  betas: [0.9, 0.95]\n"
        "train:\n  batch_size: 256\nhydra:\n  run:\n    dir: .\n"
    )
    assert config_file_keys(path) == {"model.name", "optim.betas", "train.batch_size"}


def test_collect_defaults_to_the_recipes_count():
    assert task_demo_count(PUSH_CUP) == 410
    assert task_demo_count("KP/PushT-v0") == DataConfig.episodes


def test_a_default_the_schema_lacks_fails_when_composing():
    spec = dataclasses.replace(
        get_task("KP/PushT-v0"),
        env_id="KP/TypoDefaults-v0",
        dataset_name="typo_defaults",
        training_defaults={"data.epsiodes": 3},
    )
    register_task(spec)
    try:
        with pytest.raises(ValueError, match=r"'data\.epsiodes' is not a recipe key"):
            compose_config("kp_c", ["env=KP/TypoDefaults-v0"])
    finally:
        unregister_task(spec.env_id)


def test_the_hydra_recipe_applies_them_too(tmp_path):
    """``python recipes/<variant>_offline.py env=...`` (Hydra's own entry) reads the task too."""
    code = (
        "import sys; from kan_policy.agents.training import hydra_entry as h\n"
        "h.train = lambda cfg: print('EPISODES', cfg.data.episodes, cfg.policy.n_action_steps)\n"
        "h.hydra_main('dp_c_offline')()\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code, f"env={LIFT}", "policy.n_action_steps=2"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "EPISODES 200 2" in result.stdout
