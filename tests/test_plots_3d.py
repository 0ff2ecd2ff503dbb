"""The 3-D trajectory figure: panels, paths, curvature colours, bad input and its report file."""

import dataclasses

import numpy as np
import pytest
from matplotlib.colors import to_rgba
from mpl_toolkits.mplot3d.art3d import Line3DCollection
from test_plots_video import episode, read_png
from test_records import two_arm_record

from kan_policy.agents.evaluation.plots import CURVATURE_COLOUR_MAP
from kan_policy.agents.evaluation.plots_3d import plot_trajectories_3d, trajectory_figure_3d
from kan_policy.agents.evaluation.reports import write_trajectory_figure
from kan_policy.envs import get_task

RADII = (0.1, 0.05)  # m, arm 0 and arm 1
PITCH = 0.02  # m of height per radian


def helix_record():
    """Both arms on one helix turn each (radii ``RADII``), 40 steps of 0.05 s."""
    theta = np.linspace(0.0, 2.0 * np.pi, 41)[:, None]
    arms = [np.hstack([r * np.cos(theta), r * np.sin(theta), 1.0 + PITCH * theta]) for r in RADII]
    return two_arm_record(positions=np.stack(arms, axis=1))


def helix_curvature(radius):
    return radius / (radius**2 + PITCH**2)  # 1/m, the same at every point


def panels(figure):
    return [ax for ax in figure.axes if ax.name == "3d"]  # the colourbar is a 2-D axes


def paths(ax):
    return [c for c in ax.collections if isinstance(c, Line3DCollection)]


def test_one_and_two_methods_write_pngs(tmp_path):
    one = read_png(plot_trajectories_3d({"KP-C": [helix_record()]}, tmp_path / "one_3d.png"))
    two = read_png(
        plot_trajectories_3d(
            {"KP-C": [helix_record()], "DP-C": [two_arm_record()]}, tmp_path / "sub" / "two_3d.png"
        )
    )
    assert one.std() > 10 and two.std() > 10
    assert two.shape[1] > one.shape[1]  # side by side


def test_one_panel_per_method_and_one_path_per_arm():
    figure = trajectory_figure_3d(
        {"KP-C": [helix_record()] * 3, "DP-C": [two_arm_record()]}, max_episodes=2
    )
    axes = panels(figure)
    assert [ax.get_title() for ax in axes] == ["KP-C", "DP-C"]
    assert [len(paths(ax)) for ax in axes] == [4, 2]  # 2 episodes x 2 arms, 1 episode x 2 arms
    assert all(len(c.get_array()) == 40 for ax in axes for c in paths(ax))  # N - 1 segments
    assert [axes[0].get_xlabel(), axes[0].get_zlabel()] == ["x (m)", "z (m)"]
    (colourbar,) = [ax for ax in figure.axes if ax.name != "3d"]
    assert "1/m" in colourbar.get_ylabel()
    assert axes[0].get_w_lims() == axes[1].get_w_lims()  # one extent for all panels


def box_and_limits(records):
    (ax,) = panels(trajectory_figure_3d({"KP-C": records}))
    limits = np.array([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()])
    box = np.asarray(ax.get_box_aspect())
    return box / box.max(), np.ptp(limits, axis=1) / np.ptp(limits, axis=1).max()


def test_box_aspect_follows_the_data_ranges_with_a_floor():
    box, ranges = box_and_limits([helix_record()])  # x, y 0.2 m, z 0.13 m (+ margins)
    np.testing.assert_allclose(box, ranges)
    box, ranges = box_and_limits([two_arm_record()])  # z spans 0.02 m only
    assert ranges[2] < 0.25
    np.testing.assert_allclose(box, [ranges[0], ranges[1], 0.25])


def test_segment_colour_is_the_helix_curvature_through_the_shared_norm():
    figure = trajectory_figure_3d({"KP-C": [helix_record()], "DP-C": [helix_record()]})
    figure.draw_without_rendering()  # colours are mapped at draw time
    collections = [c for ax in panels(figure) for c in paths(ax)]
    norm = collections[0].norm
    assert all(c.norm is norm for c in collections)  # one colour scale for all panels
    colours = []
    for collection, radius in zip(collections, RADII * 2, strict=True):
        expected = helix_curvature(radius)
        np.testing.assert_allclose(collection.get_array(), expected, rtol=0.02)
        rgba = collection.get_color()
        np.testing.assert_allclose(rgba, [CURVATURE_COLOUR_MAP(norm(expected))] * 40, atol=0.03)
        colours.append(rgba[0])
    assert not np.allclose(colours[0], colours[1])  # the two radii are told apart


def test_undefined_curvature_is_grey():
    # v_eps = 0: the exact curvature, undefined (0/0) on the resting arm.
    record = dataclasses.replace(two_arm_record(still_arm=1), speed_epsilon=0.0)
    figure = trajectory_figure_3d({"KP-C": [record]})
    figure.draw_without_rendering()
    moving, still = paths(panels(figure)[0])
    grey = to_rgba("lightgrey")
    assert np.allclose(still.get_color(), grey)
    assert not np.allclose(moving.get_color()[0], grey)


def test_bad_input_is_refused(tmp_path):
    record = helix_record()
    with pytest.raises(ValueError, match="at least one method"):
        plot_trajectories_3d({}, tmp_path / "a.png")
    with pytest.raises(ValueError, match="no records"):
        plot_trajectories_3d({"KP-C": []}, tmp_path / "a.png")
    with pytest.raises(ValueError, match="max_episodes"):
        plot_trajectories_3d({"KP-C": [record]}, tmp_path / "a.png", max_episodes=0)
    with pytest.raises(ValueError, match="positions"):
        plot_trajectories_3d(
            {"KP-C": [dataclasses.replace(record, positions=None)]}, tmp_path / "a.png"
        )
    planar = dataclasses.replace(record, positions=record.positions[..., :2])
    with pytest.raises(ValueError, match="3-D positions"):
        plot_trajectories_3d({"KP-C": [record], "DP-C": [planar]}, tmp_path / "a.png")
    with pytest.raises(ValueError, match="6 finite values"):
        plot_trajectories_3d({"KP-C": [record]}, tmp_path / "a.png", extent=(0, 1, 0, 1))
    with pytest.raises(ValueError, match="max > min"):
        plot_trajectories_3d({"KP-C": [record]}, tmp_path / "a.png", extent=(0, 1, 0, 1, 1, 1))
    assert not (tmp_path / "a.png").exists()


def test_report_writes_the_3d_figure_for_3d_positions_only(tmp_path):
    robot = write_trajectory_figure(
        {"KP-C": [helix_record()]},
        tmp_path / "robot" / "trajectories.png",
        get_task("KP/Transport-v0"),
    )
    assert robot == [
        tmp_path / "robot" / "trajectories.png",
        tmp_path / "robot" / "trajectories_3d.png",
    ]
    assert all(read_png(path).std() > 10 for path in robot)
    planar = write_trajectory_figure(
        {"KP-C": [episode("KP-C", 0, 1.0)]},
        tmp_path / "pusht" / "trajectories.png",
        get_task("KP/PushT-v0"),
    )
    assert planar == [tmp_path / "pusht" / "trajectories.png"]
    assert sorted(p.name for p in (tmp_path / "pusht").iterdir()) == ["trajectories.png"]
