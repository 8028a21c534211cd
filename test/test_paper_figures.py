"""Figs. 14/16 (cumulative IAE), eq. (53) actual wheel speeds, and case 2's inconsistent reference segment."""

from __future__ import annotations

import numpy as np
import pytest

from mwmr_control.model import MecanumParams, body_to_wheel_jacobian
from mwmr_control.reference import PiecewiseTwistReference, TwistSegment, wheel_speed_segments
from mwmr_sim.batch import run_closed_loop
from mwmr_sim.metrics import run_metrics
from mwmr_sim.paper_figures import (actual_wheel_speeds, cumulative_iae, cumulative_iae_disturbance,
                                    reference_coupling, reference_wheel_speeds, write_paper_figures)
from mwmr_sim.scenario import load_scenario


@pytest.fixture(scope="module")
def runs():
    scenario = load_scenario("s_shape", 15, {"duration_s": 100.0})
    return scenario, [run_closed_loop(scenario, c) for c in ("mpc", "avpsmo", "neso")]


def test_cumulative_curves_end_at_the_metrics(runs):
    scenario, logs = runs
    for log in logs:
        metrics = run_metrics(log, scenario)
        assert cumulative_iae(log, scenario.sample_time_s)[-1] == pytest.approx(metrics["iae"], rel=1e-12)
        curve = cumulative_iae_disturbance(log, scenario.sample_time_s)
        assert curve[-1] == pytest.approx(metrics["iae_disturbance"], rel=1e-12)
        assert np.all(np.diff(curve, axis=0) >= 0)


def test_actual_wheel_speeds_converge_to_the_reference_with_a_good_estimate(runs):
    scenario, logs = runs
    jv = body_to_wheel_jacobian(scenario.robot)
    late = logs[0].time_s > 20.0
    reference = reference_wheel_speeds(logs[0], scenario.robot)
    for log in logs:
        actual = actual_wheel_speeds(log, scenario.robot)
        assert actual == pytest.approx(log.wheel_command + log.disturbance @ jv.T)  # eq. (53)
    avpsmo, mpc = logs[1], logs[0]
    gap = {log.controller: np.mean(np.abs(actual_wheel_speeds(log, scenario.robot) - reference)[late])
           for log in (mpc, avpsmo)}
    assert gap["avpsmo"] < 0.1 * gap["mpc"]  # the compensated base's wheels roll as the reference's (Figs. 7-10)
    commanded = np.mean(np.abs(avpsmo.wheel_command - reference)[late])
    assert gap["avpsmo"] < 0.05 * commanded  # while its commands differ from them by the compensation


def test_case_2_second_segment_violates_the_coupling_but_not_the_path():
    params = MecanumParams()
    first, second = reference_coupling([[1.2, 1.3, 1.0, 1.5], [1.5, 1.0, 1.0, 1.2]], params)
    assert (first["w1_plus_w2"], first["w3_plus_w4"]) == pytest.approx((2.5, 2.5))
    assert (second["w1_plus_w2"], second["w3_plus_w4"]) == pytest.approx((2.5, 2.2))
    assert second["residual"] == pytest.approx(0.3)
    assert second["null_space_component"] == pytest.approx(0.075)
    assert second["twist_change"] < 1e-15  # the inconsistent part is in J_r's null space
    assert second["projected"] == pytest.approx([1.425, 0.925, 1.075, 1.275])
    # The reference path from the printed speeds equals the path from the projected ones.
    raw = PiecewiseTwistReference((5.0, 3.0, 0.0), wheel_speed_segments(params, [(80.0, first["projected"]),
                                                                                  (160.0, [1.5, 1.0, 1.0, 1.2])]))
    projected = PiecewiseTwistReference((5.0, 3.0, 0.0), wheel_speed_segments(params, [(80.0, first["projected"]),
                                                                                        (160.0, second["projected"])]))
    times = np.linspace(0.0, 160.0, 321)
    assert np.max(np.abs(np.array([raw.state(t) - projected.state(t) for t in times]))) < 1e-12
    assert isinstance(raw.segments[1], TwistSegment)


def test_figures_are_written(runs, tmp_path):
    scenario, logs = runs
    paths = write_paper_figures(logs, scenario.robot, scenario.sample_time_s, tmp_path, "s_shape")
    assert sorted(p.name for p in paths) == ["actual_wheel_speeds.png", "cumulative_iae.png",
                                             "cumulative_iae_disturbance.png"]
    assert all(p.stat().st_size > 20_000 for p in paths)
