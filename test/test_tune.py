"""mwmr tune: search bounds from the paper, resumable studies, the log objective, the fair comparison.

Studies here are a few trials on 20-s versions of the scenarios, in this
process (--jobs 1), so the file runs in well under a minute.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from mwmr_control.observers import OBSERVERS, observer_config
from mwmr_control.schema import schema
from mwmr_control.share import load_yaml_mapping, resolve_scenario_path
from mwmr_control.validation import ConfigError
from mwmr_sim.campaign import ScenarioSource
from mwmr_sim.executor import InlineExecutor
from mwmr_sim.ros_yaml import parameters_for_node
from mwmr_sim.tuning import (ScenarioObjective, evaluate_log_task, one_step_prediction_errors, replay_observer,
                             run_study)
from mwmr_sim.tuning_space import SPACES, check_space, config_values, default_params
from synthetic_logs import write_log

optuna = pytest.importorskip("optuna")


def short_scenario(tmp_path: Path, name: str, duration: float = 20.0) -> str:
    """A copy of a shipped scenario with a shorter duration (same everything else)."""
    data = load_yaml_mapping(resolve_scenario_path(name), "scenario")
    data["duration_s"] = duration
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


# ---------------------------------------------------------------- search space
@pytest.mark.parametrize("observer", sorted(SPACES))
def test_search_bounds_lie_inside_the_schema_and_hold_the_defaults(observer):
    check_space(observer)
    config = OBSERVERS[observer][1]()
    params = default_params(observer, config)
    for dim in SPACES[observer]:
        if dim.choices is None:
            assert dim.low <= params[dim.name] <= dim.high, dim.name
            assert params[dim.name] == pytest.approx(np.ravel(getattr(config, dim.field))[0]), dim.name  # not clipped
    # The defaults round-trip into a config equal to the default one.
    assert observer_config(observer, config_values(observer, params)) == config


def test_the_papers_constraints_are_the_bounds():
    dims = {(obs, d.name): d for obs, space in SPACES.items() for d in space}
    assert dims["avpsmo", "eta1"].low > 1 and dims["avpsmo", "eta3"].low > 1
    assert 0 < dims["avpsmo", "eta2"].low and dims["avpsmo", "eta2"].high < 1
    assert 0 < dims["neso", "epsilon"].low and dims["neso", "epsilon"].high < 1
    assert dims["dpsmo", "epsilon1"].low > 1 and dims["dpsmo", "epsilon2"].high < 1  # one power above 1, one below
    for ratio in dims["atsmdo", "m_over_n"].choices:
        m, n = (int(v) for v in ratio.split("/"))
        assert n < m <= 2 * n
        observer_config("atsmdo", {"m": m, "n": n})  # accepted by the config's own check
    assert all(d.low > 0 for d in dims.values() if d.choices is None)  # every gain and rate positive
    specs = {name: spec for name, spec, _ in schema(OBSERVERS["avpsmo"][1])}
    assert "delta" not in {d.field for d in SPACES["avpsmo"]} and "delta" in specs  # not a free parameter


# --------------------------------------------------------------------- studies
def test_a_study_starts_from_the_defaults_never_gets_worse_and_resumes(tmp_path):
    source = ScenarioSource.load(short_scenario(tmp_path, "rectangle"))
    base = source.scenario(1)
    objective = ScenarioObjective(source, (1,), "iae")
    with InlineExecutor() as executor:
        first = run_study("smdo", objective, 5, tmp_path / "study", executor, base.observers["smdo"], base.mpc)
        assert first.trials == 5 and len(first.values) == 5
        assert first.best_value <= first.default_value
        assert first.values[0][1] == pytest.approx(first.default_value)
        resumed = run_study("smdo", objective, 8, tmp_path / "study", executor, base.observers["smdo"], base.mpc)
    assert resumed.trials == 8
    assert resumed.values[:5] == first.values  # the first session's trials are kept, not redone
    assert resumed.best_value <= first.best_value
    # A study made for other settings is refused, in one line.
    with pytest.raises(ConfigError, match="made with other settings"):
        run_study("smdo", ScenarioObjective(source, (1,), "iae_disturbance"), 9, tmp_path / "study",
                  InlineExecutor(), base.observers["smdo"], base.mpc)


def test_interrupted_trials_are_failed_and_do_not_count(tmp_path):
    source = ScenarioSource.load(short_scenario(tmp_path, "rectangle", 5.0))
    base = source.scenario(1)
    objective = ScenarioObjective(source, (1,), "iae")
    with InlineExecutor() as executor:
        run_study("neso", objective, 2, tmp_path / "s", executor, base.observers["neso"], base.mpc)
    storage = optuna.storages.RDBStorage(f"sqlite:///{(tmp_path / 's' / 'study.db').resolve()}")
    optuna.load_study(study_name="neso", storage=storage).ask()  # a trial left RUNNING, as by a killed session
    with InlineExecutor() as executor:
        result = run_study("neso", objective, 3, tmp_path / "s", executor, base.observers["neso"], base.mpc)
    assert result.trials == 3 and len(result.values) == 3


def test_tune_command_writes_an_observer_node_block_and_the_figure(tmp_path, capsys):
    from mwmr_sim.tools.tune import main

    out = tmp_path / "out"
    assert main(["avpsmo", "--scenario", short_scenario(tmp_path, "rectangle"), "--trials", "3", "--jobs", "1",
                 "--out", str(out), "--quiet", "--tune-mpc"]) == 0
    printed = capsys.readouterr().out
    assert "starting gains:" in printed and "best:" in printed
    params = parameters_for_node(yaml.safe_load((out / "observer_node.yaml").read_text()), "observer_node")
    assert params["observer"] == "avpsmo"
    observer_config("avpsmo", params["avpsmo"])  # a valid, complete block
    mpc = yaml.safe_load((out / "mpc_node.yaml").read_text())["/**"]["ros__parameters"]["mpc"]
    assert len(mpc["state_weights"]) == 6 and len(mpc["input_rate_weights"]) == 4
    assert (out / "objective.png").stat().st_size > 10_000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials"] == 3 and summary["best_value"] <= summary["default_value"]


def test_tune_command_refuses_bad_input_in_one_line(tmp_path, capsys):
    from mwmr_sim.tools.tune import main

    assert main(["--trials", "3"]) == 2
    assert main(["neso", "--runs", "0", "--out", str(tmp_path)]) == 2
    assert main(["neso", "--log", str(tmp_path / "missing.mcap"), "--out", str(tmp_path)]) == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 3 and all(e.startswith("mwmr tune: ") for e in errors)
    assert "name an observer" in errors[0] and "--runs = '0'" in errors[1] and "no such file" in errors[2]


# -------------------------------------------------------------- log objective
@pytest.fixture(scope="module")
def sim_log():
    from mwmr_sim.batch import run_closed_loop
    from mwmr_sim.scenario import load_scenario

    scenario = load_scenario("s_shape", 15, {"duration_s": 30.0})
    return scenario, run_closed_loop(scenario, "avpsmo")


def test_replay_equals_report_rerun_observer(sim_log, tmp_path):
    from mwmr_sim.tools.report import rerun_observer

    scenario, log = sim_log
    config = tmp_path / "observer.yaml"
    config.write_text(yaml.safe_dump({"observer": "dpsmo", "dpsmo": {"k1": [5.0, 5.0, 5.0]}}))
    name, reference = rerun_observer(log, config, scenario)
    from mwmr_control.observers import make_observer

    observer = make_observer("dpsmo", scenario.robot, observer_config("dpsmo", {"k1": [5.0, 5.0, 5.0]}))
    ours = replay_observer(observer, scenario.robot, scenario.limits, log.time_s, log.pose, log.wheel_command)
    assert np.array_equal(ours, reference)


def test_one_step_prediction_error_is_small_with_the_true_disturbance(sim_log):
    scenario, log = sim_log
    with_truth = one_step_prediction_errors(log.time_s, log.pose, log.wheel_command, log.disturbance, scenario.robot)
    without = one_step_prediction_errors(log.time_s, log.pose, log.wheel_command, np.zeros_like(log.estimate),
                                         scenario.robot)
    assert np.mean(np.abs(with_truth)) < 0.1 * np.mean(np.abs(without))


def test_tuning_on_a_log_does_not_worsen_the_prediction_error(sim_log, tmp_path, capsys):
    from mwmr_sim.tools.tune import main

    scenario, log = sim_log
    path = write_log(tmp_path / "run.mcap", log.time_s, log.pose, log.wheel_command)
    out = tmp_path / "tuned"
    assert main(["neso", "--log", str(path), "--scenario", "s_shape", "--trials", "6", "--jobs", "1", "--out",
                 str(out), "--quiet", "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["objective"].startswith("one-step pose prediction error on run.mcap")
    assert summary["best_value"] <= summary["default_value"]
    # The written gains reproduce the best value.
    from mwmr_sim.tuning import LogTask

    params = parameters_for_node(yaml.safe_load((out / "observer_node.yaml").read_text()), "observer_node")
    again = evaluate_log_task(LogTask("neso", {}, observer_config("neso", params["neso"]), scenario.robot,
                                      scenario.limits, log.time_s, log.pose, log.wheel_command))
    assert again["objective"] == pytest.approx(summary["best_value"], rel=1e-9)


# ------------------------------------------------------------ fair comparison
def test_fair_comparison_tables_and_verdict(tmp_path):
    from mwmr_sim.fair_comparison import fair_comparison

    with InlineExecutor() as executor:
        result = fair_comparison(tmp_path / "fair", executor, trials=2, tuned_on=short_scenario(tmp_path, "rectangle"),
                                 evaluate_on=short_scenario(tmp_path, "s_shape"), runs=2,
                                 observers=("avpsmo", "neso"), quiet=True)
    assert set(result["shipped"]) == {"mpc", "avpsmo", "neso"} and set(result["tuned"]) == {"mpc", "avpsmo", "neso"}
    assert result["tuned"]["mpc"] == result["shipped"]["mpc"]  # plain MPC has nothing to tune
    for key in ("verdict_shipped", "verdict_tuned"):
        assert isinstance(result[key]["claim_holds"], bool)
        assert result[key]["tracking_order"][0] in ("mpc", "avpsmo", "neso")
    text = (tmp_path / "fair" / "fair_comparison.md").read_text()
    assert "gains as shipped" in text and "tuned on" in text and "claim" in text
    for name in ("avpsmo", "neso"):
        assert (tmp_path / "fair" / "tuning" / name / "study.db").exists()
    figures = [Path(p).name for p in result["figures"]]
    assert {"tuning_objective.png", "cumulative_iae.png", "actual_wheel_speeds.png"} <= set(figures)


def test_experiment_command_runs_the_fair_comparison(tmp_path):
    """`mwmr experiment s_shape --tuned-on rectangle --trials N`: the issue's command, at a tiny budget."""
    from conftest import mwmr

    result = mwmr("experiment", "s_shape", "--runs", "1", "--tuned-on", "rectangle", "--trials", "2", "--jobs", "1",
                  "--duration", "10", "--quiet", "--no-plots", "--out", str(tmp_path), timeout=600)
    assert result.returncode == 0, result.stderr
    assert "Equal-budget tuning" in result.stdout and (tmp_path / "fair_comparison.md").exists()
