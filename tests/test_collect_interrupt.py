"""Ctrl-C during ``collect_demos.py`` stops it with one line and keeps the finished episodes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2])
def test_sigint_stops_collection_with_one_line_and_keeps_episodes(tmp_path, workers):
    command = [sys.executable, str(RECIPES / "collect_demos.py"), "--episodes", "100"]
    command += ["--workers", str(workers), "--out", str(tmp_path), "--name", "demos"]
    process = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ)
    )
    staging = tmp_path / "demos.staging"
    deadline = time.monotonic() + 300
    while not list(staging.glob("attempt_*.npz")) and time.monotonic() < deadline:
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr[-2000:]
    assert "stopped:" in stderr and "rerun the same command to resume" in stderr
    assert "Traceback" not in stderr and "Exception ignored" not in stderr, stderr[-2000:]
    assert not (tmp_path / "demos").exists()  # not run to completion
    assert list(staging.glob("attempt_*.npz"))  # finished attempts are kept
