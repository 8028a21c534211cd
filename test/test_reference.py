"""Reference trajectories: the paper's virtual robot, segments, CSV poses."""

import numpy as np
import pytest

from mwmr_control.model import MecanumParams
from mwmr_control.reference import CsvPoseReference, PiecewiseTwistReference, TwistSegment
from mwmr_control.validation import ConfigError
from mwmr_sim.scenario import load_scenario

P = MecanumParams()


def test_rectangle_reference_closes_and_has_the_paper_corners():
    ref = load_scenario("rectangle").reference
    np.testing.assert_allclose(ref.state(0.0)[:3], [5.0, 3.0, 0.0])
    np.testing.assert_allclose(ref.state(40.0)[:3], [9.0, 3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ref.state(80.0)[:3], [9.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ref.state(120.0)[:3], [5.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ref.state(160.0)[:3], [5.0, 3.0, 0.0], atol=1e-12)


def test_velocity_is_the_derivative_of_the_pose():
    ref = load_scenario("s_shape").reference
    for t in (10.0, 79.0, 120.0):
        h = 1e-5
        numeric = (ref.state(t + h)[:3] - ref.state(t - h)[:3]) / (2 * h)
        np.testing.assert_allclose(ref.state(t)[3:], numeric, atol=1e-8)


def test_constant_twist_with_rotation_is_integrated_exactly():
    # A circle: v_x = 0.1 m/s, omega = 0.1 rad/s -> radius 1 m, back at the start after 2 pi / 0.1 s.
    ref = PiecewiseTwistReference((0.0, 0.0, 0.0), [TwistSegment(100.0, (0.1, 0.0, 0.1))])
    period = 2 * np.pi / 0.1
    np.testing.assert_allclose(ref.state(period)[:2], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ref.state(period / 2)[:2], [0.0, 2.0], atol=1e-12)


def test_horizon_shape_and_spacing():
    ref = load_scenario("rectangle").reference
    h = ref.horizon(10.0, 5, 0.1)
    assert h.shape == (6, 6)
    np.testing.assert_allclose(np.diff(h[:, 0]), 0.01, atol=1e-12)


def test_reference_stands_still_after_the_last_segment():
    ref = load_scenario("rectangle").reference
    np.testing.assert_allclose(ref.state(170.0), [5.0, 3.0, 0.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_csv_reference_interpolates_and_differentiates(tmp_path):
    path = tmp_path / "path.csv"
    path.write_text("t,x,y,phi\n0,0,0,0\n10,1,0,0\n20,1,2,1.0\n")
    ref = CsvPoseReference(path)
    np.testing.assert_allclose(ref.state(5.0), [0.5, 0.0, 0.0, 0.1, 0.0, 0.0])
    np.testing.assert_allclose(ref.state(15.0), [1.0, 1.0, 0.5, 0.0, 0.2, 0.1])
    assert ref.duration_s == 20.0


def test_bad_csv_gets_a_clear_error(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("t,x,y\n0,0,0\n")
    with pytest.raises(ConfigError, match="t,x,y,phi"):
        CsvPoseReference(path)
    with pytest.raises(ConfigError, match="cannot read"):
        CsvPoseReference(tmp_path / "missing.csv")


def test_corner_is_robust_to_how_the_sample_time_was_computed():
    """399 * 0.1 + 0.1 and 40.0 differ by 7e-15 s; both must see the same (first) segment."""
    ref = load_scenario("rectangle").reference
    a = ref.horizon(399 * 0.1, 5, 0.1)
    b = ref.horizon(39_900_000_000 / 1e9, 5, 0.1)
    np.testing.assert_allclose(a, b, atol=1e-12)
    np.testing.assert_allclose(ref.state(40.0 + 1e-14)[3:], ref.state(40.0)[3:])
