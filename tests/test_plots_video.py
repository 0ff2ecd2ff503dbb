"""Report figures and MP4 export produce real, decodable files."""

import dataclasses

import cv2
import numpy as np
import pytest
from test_records import two_arm_record

from kan_policy.agents.evaluation.plots import plot_metric_bars, plot_trajectories
from kan_policy.agents.evaluation.protocol import evaluate_protocol
from kan_policy.agents.evaluation.records import build_task_episode_record
from kan_policy.agents.evaluation.video import write_mp4
from kan_policy.envs import get_task


def episode(variant, seed, wiggle, training_seed=0, step=50):
    t = np.linspace(0.0, 1.0, 80)
    positions = np.stack(
        [100 + 300 * t, 200 + 100 * np.sin(2 * np.pi * t) + wiggle * np.sin(40 * t)], axis=1
    )
    return build_task_episode_record(
        get_task("KP/PushT-v0"),
        positions=positions,
        steps=79,
        info={"coverage": np.linspace(0.0, 0.9 + 0.01 * seed % 10, 79)},
        seed=seed,
        inference_latency_ms=5.0,
        checkpoint_id=f"step={step}",
        checkpoint_step=step,
        training_seed=training_seed,
        variant=variant,
        task="PushT",
    )


def read_png(path):
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, f"{path} is not a decodable image"
    return image


def test_a_two_arm_record_draws_both_paths(tmp_path):
    record = two_arm_record()
    image = read_png(plot_trajectories({"KP-C": [record]}, tmp_path / "two.png"))
    assert image.std() > 10


def test_trajectory_figure_side_by_side(tmp_path):
    records = {
        "KP-C": [episode("KP-C", 100000 + i, wiggle=1.0) for i in range(6)],
        "DP-C": [episode("DP-C", 100000 + i, wiggle=10.0) for i in range(6)],
    }
    drawn_goal = []
    path = plot_trajectories(
        records, tmp_path / "figs" / "trajectories.png", goal=lambda ax: drawn_goal.append(ax)
    )
    image = read_png(path)
    assert image.shape[1] > image.shape[0] > 200  # two panels side by side
    assert image.std() > 10
    assert len(drawn_goal) == 2  # the goal is drawn on every panel

    goal = np.array([[200.0, 200.0], [300.0, 200.0], [250.0, 300.0]])
    background = np.full((64, 64, 3), 230, dtype=np.uint8)
    single = plot_trajectories(
        {"KP-C": records["KP-C"]},
        tmp_path / "one.png",
        background=background,
        max_episodes=2,
        goal=goal,
        invert_y=True,
    )
    assert read_png(single).shape[1] < image.shape[1]


def test_trajectory_figure_rejects_bad_input(tmp_path):
    record = episode("KP-C", 100000, wiggle=1.0)
    with pytest.raises(ValueError, match="positions"):
        plot_trajectories(
            {"KP-C": [dataclasses.replace(record, positions=None)]}, tmp_path / "a.png"
        )
    with pytest.raises(ValueError, match="max_episodes"):
        plot_trajectories({"KP-C": [record]}, tmp_path / "a.png", max_episodes=0)
    with pytest.raises(ValueError, match="no records"):
        plot_trajectories({"KP-C": []}, tmp_path / "a.png")
    with pytest.raises(ValueError, match="goal polygon"):
        plot_trajectories({"KP-C": [record]}, tmp_path / "a.png", goal=np.zeros((2, 2)))
    robot = dataclasses.replace(record, length_unit="m")
    with pytest.raises(ValueError, match="length unit"):
        plot_trajectories({"KP-C": [record], "DP-C": [robot]}, tmp_path / "a.png")


def test_metric_bars(tmp_path):
    records = [
        episode(variant, 100000 + i, wiggle=w, training_seed=s)
        for variant, w in (("KP-C", 1.0), ("DP-C", 10.0))
        for s in range(3)
        for i in range(3)
    ]
    results = evaluate_protocol(records)
    path = plot_metric_bars(results, tmp_path / "bars.png")
    image = read_png(path)
    assert image.std() > 10
    by_method = {variant: result for (_, variant), result in results.items()}
    three = plot_metric_bars(
        by_method, tmp_path / "bars3.png", metrics=("curvature_gated", "dsj", "success")
    )
    assert read_png(three).size > 0
    with pytest.raises(ValueError, match="metric"):
        plot_metric_bars(by_method, tmp_path / "x.png", metrics=("speed",))
    with pytest.raises(TypeError, match="ProtocolResult"):
        plot_metric_bars({"KP-C": {"curvature": 1.0}}, tmp_path / "x.png")


class TestWriteMp4:
    def test_round_trip(self, tmp_path):
        n_frames, height, width = 7, 48, 64
        frames = np.zeros((n_frames, height, width, 3), dtype=np.uint8)
        for t in range(n_frames):
            frames[t, :, : (t + 1) * 8, 0] = 255  # a red bar growing to the right
        path = write_mp4(frames, tmp_path / "videos" / "episode.mp4", fps=10)
        capture = cv2.VideoCapture(str(path))
        assert capture.isOpened()
        decoded = []
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            decoded.append(frame)
        capture.release()
        assert len(decoded) == n_frames
        assert decoded[0].shape == (height, width, 3)
        # Frames were RGB: red must come back in OpenCV's BGR channel 2, at the right place.
        last = decoded[-1].astype(int)
        assert last[:, :48, 2].mean() > 200 and last[:, :48, 0].mean() < 60

    def test_bad_input(self, tmp_path):
        frames = np.zeros((3, 16, 16, 3), dtype=np.uint8)
        with pytest.raises(TypeError, match="uint8"):
            write_mp4(frames.astype(np.float32), tmp_path / "a.mp4")
        with pytest.raises(ValueError, match="shape"):
            write_mp4(frames[..., :2], tmp_path / "a.mp4")
        with pytest.raises(ValueError, match="shape"):
            write_mp4(frames[:0], tmp_path / "a.mp4")
        with pytest.raises(ValueError, match="fps"):
            write_mp4(frames, tmp_path / "a.mp4", fps=0)
        with pytest.raises(ValueError, match=r"\.mp4"):
            write_mp4(frames, tmp_path / "a.avi")

    def test_writer_that_cannot_open(self, tmp_path):
        blocker = tmp_path / "taken.mp4"
        blocker.mkdir()  # a directory where the file should go
        with pytest.raises(RuntimeError, match=r"taken\.mp4"):
            write_mp4(np.zeros((2, 16, 16, 3), dtype=np.uint8), blocker)
