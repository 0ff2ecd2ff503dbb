"""Trajectory metrics against analytic answers (style-and-metrics B.4-B.6)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kan_policy.agents.evaluation import metrics as m
from kan_policy.envs import get_task
from kan_policy.envs.pusht.task import episode_success, pusht_score


def circle(radius: float, n: int, turns: float = 1.0) -> np.ndarray:
    theta = np.linspace(0.0, 2 * np.pi * turns, n)
    return radius * np.stack([np.cos(theta), np.sin(theta)], axis=1)


def min_jerk_reach(n: int, direction=(3.0, 4.0)) -> np.ndarray:
    tau = np.linspace(0.0, 1.0, n)
    profile = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    return profile[:, None] * np.asarray(direction)[None, :]


class TestCurvature:
    def test_circle_matches_exact_discrete_and_continuous_answer(self):
        radius, n = 0.2, 2001
        positions = circle(radius, n)
        step = 2 * np.pi / (n - 1)
        # Central differences on a circle give |a|/|v|^2 = 2 / (R (1 + cos(step))) exactly.
        exact_discrete = 2.0 / (radius * (1.0 + np.cos(step)))
        result = m.mean_curvature(positions, 0.01, length_unit="m")
        assert result.value == pytest.approx(exact_discrete, rel=1e-9)
        assert result.value == pytest.approx(1.0 / radius, rel=1e-5)
        assert result.unit == "1/m"
        assert result.n_samples == n - 2 and result.n_excluded == 0

    def test_helix(self):
        a, b = 2.0, 0.5
        t = np.linspace(0.0, 4 * np.pi, 4001)
        helix = np.stack([a * np.cos(t), a * np.sin(t), b * t], axis=1)
        result = m.mean_curvature(helix, 0.01, length_unit="m")
        assert result.value == pytest.approx(a / (a**2 + b**2), rel=1e-5)

    def test_straight_line_with_varying_speed_is_zero(self):
        s = np.linspace(0.0, 1.0, 50) ** 2
        line = np.stack([1.0 + 3 * s, 2.0 - 4 * s], axis=1)
        curvature, _ = m.local_curvature(line[1:], 0.1)  # drop the zero-speed first sample
        np.testing.assert_allclose(curvature, 0.0, atol=1e-9)
        assert m.arc_length_weighted_curvature(line, 0.1, length_unit="px").value == pytest.approx(
            0.0, abs=1e-9
        )

    def test_gamma_is_a_soft_speed_gate(self):
        # Continuous circle at speed s with gamma = v_eps^3: kappa = (1/R) s^3 / (s^3 + v_eps^3).
        radius, n, dt = 5.0, 4001, 0.001
        positions = circle(radius, n)
        speed = 2 * np.pi * radius / ((n - 1) * dt)
        half = m.mean_curvature(positions, dt, length_unit="px", speed_epsilon=speed)
        assert half.value == pytest.approx(0.5 / radius, rel=1e-4)
        assert half.settings["gamma"] == pytest.approx(speed**3)
        assert half.settings["gamma_unit"] == "(px/s)^3"

    def test_scaling_positions(self):
        positions = circle(1.0, 300, turns=0.7) + np.linspace(0, 1, 300)[:, None] ** 2
        base = m.mean_curvature(positions, 0.1, length_unit="m").value
        scaled = m.mean_curvature(1000 * positions, 0.1, length_unit="mm").value
        assert scaled == pytest.approx(base / 1000, rel=1e-9)
        # gamma scales with speed^3, so v_eps must scale with the unit as well.
        base_g = m.mean_curvature(positions, 0.1, length_unit="m", speed_epsilon=0.3).value
        scaled_g = m.mean_curvature(1000 * positions, 0.1, length_unit="mm", speed_epsilon=300.0)
        assert scaled_g.value == pytest.approx(base_g / 1000, rel=1e-9)

    def test_two_d_embeds_as_z_zero(self):
        rng = np.random.default_rng(0)
        xy = np.cumsum(rng.normal(size=(40, 2)), axis=0)
        xyz = np.concatenate([xy, np.zeros((40, 1))], axis=1)
        for function in (m.mean_curvature, m.arc_length_weighted_curvature):
            assert function(xy, 0.1, length_unit="px") == function(xyz, 0.1, length_unit="px")
        assert m.dimensionless_squared_jerk(xy, 0.1) == m.dimensionless_squared_jerk(xyz, 0.1)

    def test_arc_length_weighting_differs_from_time_average(self):
        # Arc of radius 1 (length pi) at speed 1, then radius 4 (length 4 pi) at speed 8.
        dt = 1e-3
        t = np.arange(0.0, 1.5 * np.pi, dt)
        phi = np.where(t < np.pi, t, np.pi + 2 * (t - np.pi))  # 2 rad/s on the second arc
        first = np.stack([np.cos(phi), np.sin(phi)], axis=1)
        second = np.stack([3 + 4 * np.cos(phi), 4 * np.sin(phi)], axis=1)  # tangent at (-1, 0)
        positions = np.where((t < np.pi)[:, None], first, second)
        arc = m.arc_length_weighted_curvature(positions, dt, length_unit="m").value
        mean = m.mean_curvature(positions, dt, length_unit="m").value
        expected_arc = (np.pi * 1.0 + 4 * np.pi * 0.25) / (5 * np.pi)
        time_1, time_2 = np.pi, 4 * np.pi / 8
        expected_mean = (time_1 * 1.0 + time_2 * 0.25) / (time_1 + time_2)
        assert arc == pytest.approx(expected_arc, rel=1e-2)
        assert mean == pytest.approx(expected_mean, rel=1e-2)

    def test_speed_gate_excludes_and_counts_slow_samples(self):
        dt = 0.1
        resting = np.zeros((10, 2))
        moving = circle(10.0, 61, turns=0.5)[1:] - [10.0, 0.0]
        positions = np.concatenate([resting, moving])
        gated = m.speed_gated_curvature(positions, dt, length_unit="px", min_speed=1.0)
        _, speed = m.local_curvature(positions, dt)
        assert gated.n_excluded == int((speed < 1.0).sum()) >= 8
        assert gated.n_samples + gated.n_excluded == len(positions) - 2
        assert gated.excluded_fraction == pytest.approx(gated.n_excluded / (len(positions) - 2))
        assert gated.value == pytest.approx(0.1, rel=0.05)
        assert gated.settings["min_speed_unit"] == "px/s"
        # Ungated with gamma = 0: the zero-speed samples are undefined, so they are excluded too.
        ungated = m.mean_curvature(positions, dt, length_unit="px")
        assert ungated.n_excluded == int((speed == 0).sum())
        assert math.isfinite(ungated.value)

    def test_stationary_and_short_inputs_give_nan(self):
        still = np.full((20, 3), 4.0)
        for kwargs in ({}, {"speed_epsilon": 1.0}):
            assert m.mean_curvature(still, 0.1, length_unit="m", **kwargs).is_nan
            assert m.arc_length_weighted_curvature(still, 0.1, length_unit="m", **kwargs).is_nan
        assert m.speed_gated_curvature(still, 0.1, length_unit="m", min_speed=0.1).is_nan
        assert m.mean_curvature(np.array([[0.0, 0.0], [1.0, 1.0]]), 0.1, length_unit="m").is_nan
        fast_line = np.stack([np.arange(10.0), np.zeros(10)], axis=1)
        assert m.speed_gated_curvature(fast_line, 0.1, length_unit="m", min_speed=1e3).is_nan


class TestDimensionlessSquaredJerk:
    @pytest.mark.parametrize("normalisation", ["path_length", "amplitude"])
    def test_min_jerk_reach_converges_to_720(self, normalisation):
        values = [
            m.dimensionless_squared_jerk(
                min_jerk_reach(n), 1.0 / (n - 1), normalisation=normalisation
            )
            for n in (201, 2001)
        ]
        values = [result.value for result in values]
        assert values[0] < values[1] < 720.0
        assert values[1] == pytest.approx(720.0, rel=5e-3)

    def test_min_jerk_reach_peak_speed_converges_to_204_8(self):
        # 720 / (15/8)^2: the min-jerk peak speed is 1.875 A / T.
        result = m.dimensionless_squared_jerk(
            min_jerk_reach(2001), 1e-3, normalisation="peak_speed"
        )
        assert result.value == pytest.approx(720.0 / 1.875**2, rel=1e-2)
        assert result.unit == "1"

    @settings(max_examples=25, deadline=None)
    @given(
        scale=st.floats(1e-3, 1e3),
        dt=st.floats(1e-3, 1.0),
        normalisation=st.sampled_from(m.DSJ_NORMALISATIONS),
    )
    def test_invariant_to_scale_and_dt(self, scale, dt, normalisation):
        positions = np.cumsum(np.random.default_rng(1).normal(size=(30, 3)), axis=0)
        reference = m.dimensionless_squared_jerk(positions, 0.1, normalisation=normalisation).value
        changed = m.dimensionless_squared_jerk(scale * positions, dt, normalisation=normalisation)
        assert changed.value == pytest.approx(reference, rel=1e-9)

    def test_path_length_and_amplitude_differ_on_curved_paths(self):
        half_circle = circle(1.0, 101, turns=0.5)
        by_path = m.dimensionless_squared_jerk(half_circle, 0.1).value
        by_amplitude = m.dimensionless_squared_jerk(half_circle, 0.1, normalisation="amplitude")
        # Same jerk and duration: the ratio is (L / A)^2 = (pi / 2)^2 up to polyline error.
        assert by_path / by_amplitude.value == pytest.approx((2 / np.pi) ** 2, rel=1e-3)

    def test_degenerate_inputs_give_nan(self):
        assert m.dimensionless_squared_jerk(np.ones((30, 2)), 0.1).is_nan
        assert m.dimensionless_squared_jerk(
            np.ones((30, 2)), 0.1, normalisation="peak_speed"
        ).is_nan
        assert m.dimensionless_squared_jerk(np.arange(6.0).reshape(3, 2), 0.1).is_nan
        loop = circle(1.0, 50)  # closed: zero amplitude
        assert m.dimensionless_squared_jerk(loop, 0.1, normalisation="amplitude").is_nan
        assert math.isfinite(m.dimensionless_squared_jerk(loop, 0.1).value)

    def test_stationary_tail_inflates_dsj(self):
        reach = min_jerk_reach(21)
        with_tail = np.concatenate([reach, np.repeat(reach[-1:], 200, axis=0)])
        assert m.dimensionless_squared_jerk(with_tail, 0.1).value > 1e4 * (
            m.dimensionless_squared_jerk(reach, 0.1).value
        )


class TestSmoothing:
    def test_matches_scipy_gaussian_filter(self):
        ndimage = pytest.importorskip("scipy.ndimage")
        rng = np.random.default_rng(2)
        for n in (5, 40):
            positions = rng.normal(size=(n, 3))
            expected = ndimage.gaussian_filter1d(positions, 3.0, axis=0)
            np.testing.assert_allclose(m.gaussian_smooth(positions, 3.0), expected, atol=1e-12)

    def test_smoothing_option_changes_the_metrics(self):
        rng = np.random.default_rng(3)
        noisy = min_jerk_reach(200) + rng.normal(scale=0.01, size=(200, 2))
        raw = m.dimensionless_squared_jerk(noisy, 0.1).value
        smooth = m.dimensionless_squared_jerk(noisy, 0.1, smoothing_sigma=3).value
        assert smooth < raw / 100
        raw_cur = m.mean_curvature(noisy, 0.1, length_unit="m").value
        smooth_cur = m.mean_curvature(noisy, 0.1, length_unit="m", smoothing_sigma=3).value
        assert smooth_cur < raw_cur


class TestTimeSuccessScore:
    def test_steps_until_success(self):
        assert m.steps_until_success([0, 0, 1, 1], max_steps=300) == 3
        assert m.steps_until_success([False] * 10, max_steps=300) == 300
        with pytest.raises(ValueError, match="max_steps"):
            m.steps_until_success([0] * 5, max_steps=4)

    def test_execution_time(self):
        result = m.execution_time(37, 0.1)
        assert result.value == pytest.approx(3.7) and result.unit == "s"
        with pytest.raises(ValueError, match="n_steps"):
            m.execution_time(-1, 0.1)

    def test_success_and_score(self):
        assert not episode_success([0.1, 0.95, 0.9])
        assert episode_success([0.1, 0.951])
        assert pusht_score([0.2, 0.76, 0.5]) == pytest.approx(0.8)
        assert pusht_score([0.99]) == 1.0
        assert m.mean_score([[0.1, 0.5], [1.0], [0.0, 0.3]]) == pytest.approx(0.6)
        with pytest.raises(ValueError, match="coverage"):
            pusht_score([1.5])

    def test_trajectory_metrics_uses_the_settings(self):
        positions = circle(100.0, 200, turns=0.5)
        pusht_settings = m.task_metric_settings(get_task("KP/PushT-v0"))
        results = m.trajectory_metrics(positions, 0.1, pusht_settings)
        assert set(results) == {"curvature", "curvature_gated", "curvature_arc_weighted", "dsj"}
        assert results["curvature"].unit == "1/px"
        assert results["curvature"].settings["speed_epsilon"] == pusht_settings.speed_epsilon == 2.0
        assert results["curvature_gated"].settings["min_speed"] == pusht_settings.min_speed == 10.0


class TestBadInput:
    @pytest.mark.parametrize(
        "positions", [np.zeros((10, 4)), np.zeros(10), np.zeros((2, 10, 3)), [[0.0, np.nan]] * 5]
    )
    def test_bad_positions(self, positions):
        with pytest.raises(ValueError, match="positions"):
            m.mean_curvature(positions, 0.1, length_unit="px")
        with pytest.raises(ValueError, match="positions"):
            m.dimensionless_squared_jerk(positions, 0.1)

    def test_bad_arguments(self):
        positions = circle(1.0, 20)
        with pytest.raises(ValueError, match="dt"):
            m.mean_curvature(positions, 0.0, length_unit="px")
        with pytest.raises(TypeError, match="dt"):
            m.dimensionless_squared_jerk(positions, "0.1")
        with pytest.raises(ValueError, match="speed_epsilon"):
            m.mean_curvature(positions, 0.1, length_unit="px", speed_epsilon=-1.0)
        with pytest.raises(TypeError, match="speed_epsilon"):
            m.arc_length_weighted_curvature(positions, 0.1, length_unit="px", speed_epsilon="1")
        with pytest.raises(TypeError, match="length_unit"):
            m.mean_curvature(positions, 0.1, length_unit="")
        with pytest.raises(ValueError, match="normalisation"):
            m.dimensionless_squared_jerk(positions, 0.1, normalisation="amplitudes")
        with pytest.raises(ValueError, match="smoothing_sigma"):
            m.dimensionless_squared_jerk(positions, 0.1, smoothing_sigma=0)
        with pytest.raises(ValueError, match="min_speed"):
            m.TrajectoryMetricSettings("px", speed_epsilon=1.0, min_speed=-2.0)
