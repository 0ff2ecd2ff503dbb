"""Seeds and devices are validated where they enter (env, factory, collection, configs, CLIs).

The valid reset seeds are ``[0, 2**32)`` (``kan_policy.envs.seeding.SEED_LIMIT``); a seed outside
fails with a ValueError naming the option before any work starts, not deep inside a worker or
after training.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
import torch
from omegaconf import OmegaConf

import kan_policy.envs  # noqa: F401  (registers the ids)
from kan_policy.agents.evaluation.snapshot_evaluation import EvaluationSettings
from kan_policy.agents.training.config_schema import OfflineConfig, validate
from kan_policy.envs.demo_collection import collect_demos
from kan_policy.envs.seeding import SEED_LIMIT
from kan_policy.envs.torchrl_env import make_env

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def _run_recipe(script, *args, cwd):
    env = {**os.environ, "KAN_POLICY_COMPILE": "0"}
    return subprocess.run(
        [sys.executable, str(RECIPES / script), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_largest_seed_works_and_the_next_one_is_refused_at_reset():
    env = gym.make("KP/PushT-v0")
    obs, _ = env.reset(seed=SEED_LIMIT - 1)
    assert obs in env.observation_space
    with pytest.raises(ValueError, match=r"reset seed.*2\*\*32 - 1"):
        env.reset(seed=SEED_LIMIT)


@pytest.mark.parametrize(("seed", "num_envs"), [(2**40, None), (SEED_LIMIT - 2, 4)])
def test_make_env_refuses_out_of_range_seeds_when_built(seed, num_envs):
    with pytest.raises(ValueError, match=r"num_envs.*outside the valid range"):
        make_env("KP/PushT-v0", seed=seed, num_envs=num_envs)


def test_collect_demos_refuses_a_large_seed_before_any_episode(tmp_path):
    with pytest.raises(ValueError, match="largest valid collection seed is 4294"):
        collect_demos("KP/PushT-v0", 2, seed=5000, root=tmp_path, workers=1, progress=False)
    assert not any(tmp_path.iterdir())  # nothing was written


def test_collect_demos_cli_reports_a_large_seed_in_one_line(tmp_path):
    result = _run_recipe("collect_demos.py", "--seed", "5000", "--out", str(tmp_path), cwd=tmp_path)
    assert result.returncode == 2
    assert "largest valid collection seed" in result.stderr and "Traceback" not in result.stderr
    assert not any(tmp_path.iterdir())


def _config(**overrides):
    cfg = OmegaConf.structured(OfflineConfig)
    for key, value in overrides.items():
        OmegaConf.update(cfg, key, value)
    return cfg


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("eval.start_seed", SEED_LIMIT - 1, r"eval\.start_seed.*4294967295\.\.4294967344"),
        ("data.collect_seed", 5000, r"data\.collect_seed.*largest valid collection seed"),
        ("device", "cuda:7", r"device='cuda:7'.*use device=cpu"),
        ("device", "gpu", r"device='gpu' is not a torch device"),
    ],
)
def test_config_validation_refuses_bad_seeds_and_devices(key, value, message):
    if key == "device" and value.startswith("cuda") and torch.cuda.device_count() > 7:
        pytest.skip("this machine has that device")
    validate(_config())  # the defaults are valid
    with pytest.raises(ValueError, match=message):
        validate(_config(**{key: value}))


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_cuda_device_without_cuda_is_a_config_error():
    with pytest.raises(ValueError, match=r"device='cuda', but this machine has no such device"):
        validate(_config(device="cuda"))


def test_evaluation_settings_refuse_seeds_past_the_range():
    EvaluationSettings(start_seed=SEED_LIMIT - 50, episodes=50)
    with pytest.raises(ValueError, match="start_seed"):
        EvaluationSettings(start_seed=SEED_LIMIT - 49, episodes=50)


def test_evaluate_cli_reports_a_bad_start_seed_without_a_traceback(tmp_path):
    result = _run_recipe(
        "evaluate.py", "missing.ckpt", "--start-seed", str(SEED_LIMIT), cwd=tmp_path
    )
    assert result.returncode == 2
    assert "start_seed" in result.stderr and "2**32 - 1" in result.stderr
    assert "Traceback" not in result.stderr
