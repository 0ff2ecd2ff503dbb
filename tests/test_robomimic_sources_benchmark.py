"""recipes/benchmarks/robomimic_sources.py: closing commands counted on every arm's gripper."""

import importlib.util
from pathlib import Path

import numpy as np

from kan_policy.envs.task_registry import get_task

SCRIPT = Path(__file__).resolve().parents[1] / "recipes" / "benchmarks" / "robomimic_sources.py"


def _load_script():
    spec = importlib.util.spec_from_file_location("robomimic_sources", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_closes_count_both_arms_grippers_on_transport():
    script = _load_script()
    task = get_task("KP/Transport-v0")
    columns = script.gripper_columns(task)
    assert columns == [6, 13]  # each arm's 7th entry, from the action layout
    actions = -np.ones((6, task.action_dim))
    actions[1:3, 6] = 1.0  # arm 0 closes once
    actions[2:4, 13] = 1.0  # arm 1 closes, opens ...
    actions[5, 13] = 1.0  # ... and closes again (a re-grasp)
    assert script.closing_commands(actions, columns) == 3
    one_arm = script.gripper_columns(get_task("KP/Lift-v0"))
    assert one_arm == [6]
    assert script.closing_commands(actions[:, :7], one_arm) == 1
