"""One executor for campaigns: the same metrics in this process, in a local pool and on a Dask cluster.

The Dask test starts a LocalCluster of 2 worker processes with 1 thread
each and closes it; every run is short (20 s of the S-shape).
"""

from __future__ import annotations

import math

import pytest

from mwmr_control.validation import ConfigError
from mwmr_sim.campaign import RunTask, ScenarioSource, experiment_tasks, run_tasks, scenario_for, simulate
from mwmr_sim.executor import DaskExecutor, InlineExecutor, ProcessExecutor, make_executor

#: Wall-clock metrics differ between machines; everything else must not.
TIMING = {"solve_time_ms", "step_time_ms"}


def _tasks() -> list[RunTask]:
    source = ScenarioSource.load("s_shape", {"duration_s": 20.0})
    return experiment_tasks(source, ["mpc", "avpsmo", "neso"], [1, 2, 30])


def _deterministic(results) -> list[dict]:
    return [{k: v for k, v in r.metrics.items() if k not in TIMING} for r in results]


def _assert_same(a: list[dict], b: list[dict], tol: float = 1e-12) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        for key in x:
            u, v = x[key], y[key]
            if isinstance(u, list):
                assert all(math.isclose(p, q, rel_tol=tol, abs_tol=tol) for p, q in zip(u, v)), key
            elif isinstance(u, float):
                assert math.isclose(u, v, rel_tol=tol, abs_tol=tol), key
            else:
                assert u == v, key


@pytest.fixture(scope="module")
def inline_results():
    with InlineExecutor() as executor:
        return run_tasks(executor, _tasks())


def test_experiment_on_a_dask_local_cluster_equals_the_local_run(inline_results):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  silence_logs=40) as cluster, distributed.Client(cluster) as client:
        with DaskExecutor(client=client) as executor:
            assert executor.workers == 2
            dask_results = run_tasks(executor, _tasks())
    _assert_same(_deterministic(inline_results), _deterministic(dask_results))
    assert [r.task.controller for r in dask_results] == [t.controller for t in _tasks()]  # task order kept


def test_local_process_pool_equals_this_process(inline_results):
    with ProcessExecutor(2) as executor:
        pooled = run_tasks(executor, _tasks())
    _assert_same(_deterministic(inline_results), _deterministic(pooled))


def test_a_task_equals_a_direct_batch_run():
    from mwmr_sim.batch import run_closed_loop
    from mwmr_sim.metrics import run_metrics
    from mwmr_sim.scenario import load_scenario

    scenario = load_scenario("s_shape", 2, {"duration_s": 20.0})
    direct = run_metrics(run_closed_loop(scenario, "avpsmo"), scenario)
    via_task = simulate(_tasks()[4]).metrics  # run 2, avpsmo
    _assert_same([{k: v for k, v in direct.items() if k not in TIMING}],
                 [{k: v for k, v in via_task.items() if k not in TIMING}], tol=0.0)


def test_observer_and_mpc_changes_reach_the_run():
    source = ScenarioSource.load("rectangle", {"duration_s": 5.0})
    task = RunTask(source, 1, "avpsmo", {"k1_initial": (9.0, 9.0, 9.0)}, {"state_weights": (1.0,) * 6})
    scenario = scenario_for(task)
    assert scenario.observers["avpsmo"].k1_initial == (9.0, 9.0, 9.0)
    assert scenario.observers["avpsmo"].eta1 == 1.3  # the scenario's other values stay
    assert scenario.mpc.state_weights == (1.0,) * 6
    with pytest.raises(ConfigError, match="eta2"):
        scenario_for(RunTask(source, 1, "avpsmo", {"eta2": 1.5}))


def test_make_executor_choices():
    assert isinstance(make_executor(1), InlineExecutor)
    with make_executor(2) as pool:
        assert isinstance(pool, ProcessExecutor) and pool.workers == 2
    with pytest.raises(ConfigError, match="--jobs = 0"):
        make_executor(0)


def test_no_scheduler_is_one_clear_error(monkeypatch):
    pytest.importorskip("distributed")
    import mwmr_sim.executor as executor_module

    monkeypatch.setattr(executor_module, "CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(ConfigError, match="no Dask scheduler answers there"):
        DaskExecutor("tcp://127.0.0.1:9")
