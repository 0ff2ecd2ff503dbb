"""Corruption matrix: damaged resume checkpoints, policy snapshots and datasets are refused clearly.

Each case damages a copy of a good file (truncate, flip a byte, drop a key, change a dtype, write
NaN values) and asserts a ``ValueError`` naming what is wrong, with every file left as it was.
"""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from tiny_training import make_tiny_run, synthetic_demonstrations, tiny_policy_config

from kan_policy.agents.checkpoint_integrity import (
    CorruptCheckpointError,
    newest_checkpoint,
    verify_checkpoint,
)
from kan_policy.agents.diffusion_policy import DiffusionPolicy
from kan_policy.agents.policy_checkpoint import load_policy_snapshot, save_policy_snapshot

pytestmark = pytest.mark.usefixtures("eager_kan", "single_thread")

ROWS = synthetic_demonstrations()


def _tree_digest(path: Path) -> dict[str, bytes]:
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(p): p.read_bytes() for p in files}


def _largest_tensor(folder: Path) -> Path:
    return max(folder.rglob("*.memmap"), key=lambda p: p.stat().st_size)


# Each damage changes one tensor file (or its meta.json entry) and returns the file it changed.
def _truncate(file: Path) -> Path:
    file.write_bytes(file.read_bytes()[: file.stat().st_size // 2])
    return file


def _flip_byte(file: Path) -> Path:
    data = bytearray(file.read_bytes())
    data[len(data) // 2] ^= 0x40
    file.write_bytes(bytes(data))
    return file


def _nan_values(file: Path) -> Path:
    data = bytearray(file.read_bytes())
    data[:8] = np.full(2, np.nan, dtype=np.float32).tobytes()
    file.write_bytes(bytes(data))
    return file


def _meta_of(tensor_file: Path) -> tuple[Path, str]:
    return tensor_file.parent / "meta.json", tensor_file.name.removesuffix(".memmap")


def _drop_key(tensor_file: Path) -> Path:
    tensor_file.unlink()  # meta.json still describes it
    return tensor_file


def _change_dtype(tensor_file: Path) -> Path:
    meta_file, key = _meta_of(tensor_file)
    meta = json.loads(meta_file.read_text())
    meta[key]["dtype"] = "torch.float64" if meta[key]["dtype"] != "torch.float64" else "torch.int8"
    meta_file.write_text(json.dumps(meta))
    return meta_file


DAMAGE = {
    "truncate": _truncate,
    "flip_byte": _flip_byte,
    "nan_values": _nan_values,
    "drop_key": _drop_key,
    "change_dtype": _change_dtype,
}


# --- resume checkpoints (directory format) -------------------------------------------------------
@pytest.fixture(scope="module")
def trained_run_dir(tmp_path_factory):
    """A tiny dp_c run with resume checkpoints at steps 2 and 4 and snapshots."""
    run_dir = tmp_path_factory.mktemp("run")
    run = make_tiny_run("dp_c", ROWS, steps=4, run_dir=run_dir, checkpoint_interval=2)
    run.trainer.train()
    return run_dir


@pytest.fixture
def run_copy(trained_run_dir, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(trained_run_dir, copy)
    return copy


def _checkpoints(run_dir: Path) -> list[Path]:
    return sorted((run_dir / "checkpoints").iterdir())


def test_intact_checkpoints_verify(trained_run_dir):
    older, newest = _checkpoints(trained_run_dir)
    for path in (older, newest):
        verify_checkpoint(path)
    assert newest_checkpoint(trained_run_dir / "checkpoints") == newest


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_damaged_resume_checkpoint_is_refused_and_left_as_is(run_copy, tmp_path, damage):
    older, newest = _checkpoints(run_copy)
    damaged = DAMAGE[damage](_largest_tensor(newest / "components"))
    before = _tree_digest(run_copy)
    with pytest.raises(CorruptCheckpointError, match=str(damaged)) as error:
        newest_checkpoint(run_copy / "checkpoints")
    # Not skipped silently for the older one: the error names both.
    assert str(newest) in str(error.value) and older.name in str(error.value)
    # The trainer refuses to load it too (before, a truncated file resumed as zeros).
    resumed = make_tiny_run("dp_c", ROWS, steps=4, run_dir=tmp_path / "other")
    with pytest.raises(Exception, match=str(damaged)):
        resumed.trainer.load_from_file(newest)
    assert _tree_digest(run_copy) == before


def test_damaged_older_checkpoint_does_not_block_resuming_the_newest(run_copy):
    older, newest = _checkpoints(run_copy)
    _truncate(_largest_tensor(older / "components"))
    assert newest_checkpoint(run_copy / "checkpoints") == newest


def test_unreadable_newest_manifest_is_an_error_not_a_fallback(run_copy):
    older, newest = _checkpoints(run_copy)
    (newest / "manifest.json").write_text("{")
    with pytest.raises(CorruptCheckpointError, match="manifest") as error:
        newest_checkpoint(run_copy / "checkpoints")
    assert older.name in str(error.value)


def test_recipe_resume_point_refuses_a_corrupt_newest_checkpoint(run_copy):
    from kan_policy.agents.training.offline_run import _resume_point

    _, newest = _checkpoints(run_copy)
    _truncate(_largest_tensor(newest / "components"))
    with pytest.raises(ValueError, match="is corrupt"):
        _resume_point(run_copy / "checkpoints", identity={}, resume=True)


# --- policy snapshots (archive format) -----------------------------------------------------------
def _rewrite_archive(source: Path, dest: Path, damage) -> str:
    """Copies the archive member by member, damaging its largest tensor file; returns the member.

    The result is a valid ZIP (fresh CRCs): only the integrity checks can tell.
    """
    with zipfile.ZipFile(source) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    target = max((m for m in members if m.endswith(".memmap")), key=lambda m: len(members[m]))
    scratch = dest.parent / "scratch"
    for name, data in members.items():
        (scratch / name).parent.mkdir(parents=True, exist_ok=True)
        (scratch / name).write_bytes(data)
    damaged = damage(scratch / target).relative_to(scratch).as_posix()
    with zipfile.ZipFile(dest, "w") as archive:
        for name in members:
            if (scratch / name).exists():
                archive.write(scratch / name, name)
    return damaged


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_damaged_snapshot_inside_a_valid_archive_is_refused(trained_run_dir, tmp_path, damage):
    source = trained_run_dir / "snapshots" / "last.ckpt"
    damaged = tmp_path / "damaged.ckpt"
    member = _rewrite_archive(source, damaged, DAMAGE[damage])
    before = _tree_digest(tmp_path)
    with pytest.raises(ValueError, match=r"damaged\.ckpt") as error:
        load_policy_snapshot(damaged)
    assert Path(member).name in str(error.value)
    assert _tree_digest(tmp_path) == before


def test_snapshot_with_a_flipped_archive_byte_raises_value_error(trained_run_dir, tmp_path):
    data = bytearray((trained_run_dir / "snapshots" / "last.ckpt").read_bytes())
    data[len(data) // 3] ^= 0x01  # inside a stored tensor member: the ZIP CRC no longer matches
    flipped = tmp_path / "flipped.ckpt"
    flipped.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"flipped\.ckpt"):
        load_policy_snapshot(flipped)


def test_snapshot_with_nan_weights_is_refused_at_load(tmp_path):
    policy = DiffusionPolicy(tiny_policy_config("dp_c"))
    policy.fit_normalizer(ROWS["observation"], ROWS["action"])
    with torch.no_grad():
        next(policy.denoiser.parameters()).fill_(float("nan"))
    path = save_policy_snapshot(policy, tmp_path / "nan.ckpt")
    with pytest.raises(ValueError, match=r"nan\.ckpt.*non-finite"):
        load_policy_snapshot(path)


def test_intact_snapshot_still_loads(trained_run_dir):
    policy, metadata = load_policy_snapshot(trained_run_dir / "snapshots" / "last.ckpt")
    assert metadata["info"]["step"] == 4 and not policy.training


# --- demonstration datasets ----------------------------------------------------------------------
@pytest.fixture
def dataset(tmp_path):
    from test_recipes import _write_synthetic_pusht_dataset

    _write_synthetic_pusht_dataset(tmp_path / "data", n_episodes=2, length=12)
    (path,) = (tmp_path / "data").iterdir()
    return path


def _edit_meta(dataset: Path, column: str, field: str, value) -> Path:
    meta_file = dataset.joinpath(*column.split(".")[:-1]) / "meta.json"
    meta = json.loads(meta_file.read_text())
    meta[column.split(".")[-1]][field] = value(meta[column.split(".")[-1]][field])
    meta_file.write_text(json.dumps(meta))
    return meta_file


DATASET_DAMAGE = {
    "truncate": lambda d: _truncate(d / "observation.memmap"),
    "flip_byte": lambda d: _flip_byte(d / "action.memmap"),
    "nan_values": lambda d: _nan_values(d / "next" / "observation.memmap"),
    "drop_key": lambda d: _drop_key(d / "state.memmap"),
    "relabel_dtype": lambda d: _edit_meta(d, "action", "dtype", lambda _: "torch.int32"),
    "bogus_dtype": lambda d: _edit_meta(d, "action", "dtype", lambda _: "torch.float99"),
    "swap_shape": lambda d: _edit_meta(d, "observation", "shape", lambda s: s[::-1]),
    "drop_meta_entry": lambda d: _edit_meta(d, "step", "shape", lambda _: None),
}


@pytest.mark.parametrize("damage", sorted(DATASET_DAMAGE))
def test_damaged_dataset_is_refused_naming_file_and_key(dataset, damage):
    from kan_policy.envs.demo_dataset import read_dataset

    damaged = DATASET_DAMAGE[damage](dataset)
    before = _tree_digest(dataset)
    with pytest.raises((ValueError, FileNotFoundError), match=str(damaged.parent)) as error:
        read_dataset(dataset)
    assert damaged.name.split(".")[0] in str(error.value) or "meta.json" in str(error.value)
    assert _tree_digest(dataset) == before


def test_dataset_written_with_nan_values_is_refused_on_load(tmp_path):
    from kan_policy.envs.demo_dataset import CorruptDatasetError, DatasetLayout, read_dataset
    from kan_policy.envs.demo_dataset import write_dataset as write
    from kan_policy.envs.task_registry import get_task

    n = 4
    layout = DatasetLayout.of_task(get_task("KP/PushTKeypoints-v0"))
    columns = {
        key: np.zeros((n, *shape), dtype=dtype) for key, (dtype, shape) in layout.columns().items()
    }
    columns["step"] = np.arange(n)
    columns["next.done"][-1] = True
    columns["next.coverage"][2] = np.nan
    path = write(columns, {"env_id": "KP/PushTKeypoints-v0", "source": "expert"}, tmp_path / "d")
    with pytest.raises(CorruptDatasetError, match=r"coverage\.memmap.*'next\.coverage'.*NaN"):
        read_dataset(path)
