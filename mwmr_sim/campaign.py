"""Batch runs as tasks for :mod:`mwmr_sim.executor`: one scenario run of one controller, from plain data.

A :class:`RunTask` carries the scenario's YAML mapping (not a path, so a
remote worker needs no copy of the file) plus what a campaign changes: the
controller's observer gains, the MPC weights. :func:`simulate` rebuilds the
scenario exactly as ``load_scenario`` does, swaps the configs in with
``dataclasses.replace`` (validated again by each config's ``__post_init__``)
and runs ``run_closed_loop``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from mwmr_control.share import load_yaml_mapping, resolve_scenario_path
from mwmr_sim.batch import CONTROLLER_TO_OBSERVER, RunLog, run_closed_loop
from mwmr_sim.executor import CampaignExecutor
from mwmr_sim.metrics import run_metrics
from mwmr_sim.scenario import Scenario, scenario_from_mapping


@dataclass(frozen=True)
class ScenarioSource:
    """A scenario as data: its YAML mapping (overrides applied) and where relative paths resolve."""

    mapping: dict[str, Any]
    path: str | None = None

    @classmethod
    def load(cls, name_or_path: str | Path, overrides: Mapping[str, Any] | None = None) -> "ScenarioSource":
        """Read a named scenario (``rectangle``) or a YAML path, top-level keys replaced by ``overrides``."""
        path = resolve_scenario_path(name_or_path)
        mapping = load_yaml_mapping(path, "scenario")
        mapping.update(dict(overrides or {}))
        return cls(mapping, str(path))

    def scenario(self, run_index: int = 1) -> Scenario:
        """The validated scenario of run ``n_e = run_index``, as ``load_scenario`` builds it."""
        path = Path(self.path) if self.path else None
        return scenario_from_mapping(self.mapping, run_index, base_dir=path.parent if path else None, path=path)


@dataclass(frozen=True)
class RunTask:
    """One closed-loop run.

    Attributes
    ----------
    source : ScenarioSource
    run_index : int
        ``n_e`` (1-based).
    controller : str
        ``mpc`` or an observer name.
    observer_values : dict, optional
        Fields replacing the controller's observer config (e.g. ``{"k1_initial": (9, 9, 9)}``).
    mpc_values : dict, optional
        Fields replacing the MPC config (e.g. ``{"state_weights": (...)}``).
    keep_log : bool
        Return the run's :class:`~mwmr_sim.batch.RunLog` (figures, CSV); else only its metrics.
    """

    source: ScenarioSource
    run_index: int
    controller: str
    observer_values: dict[str, Any] | None = None
    mpc_values: dict[str, Any] | None = None
    keep_log: bool = False


@dataclass
class RunResult:
    """What a worker sends back: the run's metrics and, when asked, its log."""

    task: RunTask
    metrics: dict[str, Any]
    log: RunLog | None = field(default=None, repr=False)


def scenario_for(task: RunTask) -> Scenario:
    """The task's scenario with its observer and MPC changes applied (each validated again)."""
    scenario = task.source.scenario(task.run_index)
    changes: dict[str, Any] = {}
    if task.observer_values:
        name = CONTROLLER_TO_OBSERVER[task.controller]
        observers = dict(scenario.observers)
        observers[name] = dataclasses.replace(observers[name], **task.observer_values)
        changes["observers"] = observers
    if task.mpc_values:
        changes["mpc"] = dataclasses.replace(scenario.mpc, **task.mpc_values)
    return dataclasses.replace(scenario, **changes) if changes else scenario


def simulate(task: RunTask) -> RunResult:
    """Run one task (module-level, so any executor can pickle it)."""
    scenario = scenario_for(task)
    log = run_closed_loop(scenario, task.controller)
    return RunResult(task, run_metrics(log, scenario), log if task.keep_log else None)


def experiment_tasks(source: ScenarioSource, controllers: Sequence[str], runs: Sequence[int],
                     observer_values: Mapping[str, dict[str, Any]] | None = None,
                     keep_log_run: int | None = None) -> list[RunTask]:
    """Every (run, controller) pair of an experiment, run-major as ``mwmr experiment`` orders them.

    ``observer_values`` maps a controller to its observer changes (tuned
    gains); ``keep_log_run`` is the run whose logs come back for the figures.
    """
    values = dict(observer_values or {})
    return [RunTask(source, n, c, values.get(c), None, n == keep_log_run) for n in runs for c in controllers]


def run_tasks(executor: CampaignExecutor, tasks: Sequence[RunTask], progress: Any = None) -> list[RunResult]:
    """Every task's result, in task order (``progress.update(1)`` as each finishes)."""
    return executor.map(simulate, tasks, progress)
