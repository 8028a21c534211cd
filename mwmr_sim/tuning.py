"""Tuning studies with optuna: ask a trial, run its simulations on the executor, tell the result.

The study lives in an SQLite file in the output folder (``study.db``), so it
is resumable: run the same command again and it continues to the trial
budget. The simulations of each trial are tasks for
:mod:`mwmr_sim.executor` -- local processes or a Dask cluster's workers --
while the study itself stays with the caller (ask-and-tell; no worker ever
opens the database, so a cluster needs no shared file system). Trials are
asynchronous: as soon as one finishes, the next is asked, TPE's "constant
liar" keeping parallel trials apart. With ``--jobs 1`` a seeded study is
reproducible.

Objectives (lower is better):

* :class:`ScenarioObjective`: tracking IAE (x + y + phi, [m s + m s + rad s])
  averaged over a scenario's runs, optionally plus the estimation IAE;
* :class:`LogObjective`: on a recorded log, the observer's one-step pose
  prediction error, replayed offline in the node's call order (a real log
  has no true disturbance to compare with).

The first trial of a new study is the starting configuration (the
scenario's gains), so the result is never worse than it on the objective.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from mwmr_control.compensation import WheelLimits
from mwmr_control.frames import NS_PER_S, wrap_angle
from mwmr_control.input_gate import GateConfig, InputGate
from mwmr_control.model import MecanumParams, wheel_to_body_jacobian
from mwmr_control.observers import make_observer
from mwmr_control.stepping import ObserverRunner, ObserverStepper
from mwmr_control.validation import ConfigError
from mwmr_sim.campaign import RunResult, RunTask, ScenarioSource, simulate
from mwmr_sim.executor import CampaignExecutor
from mwmr_sim.ros_yaml import config_parameters, dump_parameters
from mwmr_sim.tuning_space import SPACES, config_values, default_params, describe, mpc_values, suggest

#: Objective of a trial whose runs diverged (non-finite IAE): worse than any real one.
PENALTY = 1e6
#: Metrics a scenario objective can minimise.
SCENARIO_METRICS = ("iae", "iae_disturbance", "iae+iae_disturbance")


# ------------------------------------------------------------------ objectives
@dataclass(frozen=True)
class ScenarioObjective:
    """Mean over a scenario's runs of a tracking (and/or estimation) IAE sum.

    Attributes
    ----------
    source : ScenarioSource
    runs : tuple of int
        Run indices ``n_e`` every trial simulates.
    metric : str
        One of :data:`SCENARIO_METRICS`: ``iae`` = IAE x + y + phi [m s + m s + rad s].
    """

    source: ScenarioSource
    runs: tuple[int, ...] = (1,)
    metric: str = "iae"

    def __post_init__(self) -> None:
        if self.metric not in SCENARIO_METRICS:
            raise ConfigError(f"--objective = {self.metric!r} is invalid: allowed {', '.join(SCENARIO_METRICS)}")

    @property
    def description(self) -> str:
        scenario = self.source.mapping.get("name", self.source.path)
        what = {"iae": "tracking IAE x + y + phi", "iae_disturbance": "estimation IAE x + y + w",
                "iae+iae_disturbance": "tracking + estimation IAE"}[self.metric]
        return f"mean {what} over {scenario} runs {list(self.runs)}"

    unit = "m s + m s + rad s"

    @property
    def fingerprint(self) -> str:
        """Changes with any value of the scenario (a study resumes only on the same one)."""
        text = json.dumps(self.source.mapping, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def tasks(self, observer: str, values: dict[str, Any], mpc: dict[str, Any]) -> list[RunTask]:
        controller = observer  # the observer names are the controller names of the comparison
        return [RunTask(self.source, n, controller, values, mpc or None) for n in self.runs]

    #: The module-level function that runs one of :meth:`tasks` (on any executor).
    worker = staticmethod(simulate)

    def combine(self, results: Sequence[RunResult]) -> float:
        values = []
        for r in results:
            value = 0.0
            if self.metric in ("iae", "iae+iae_disturbance"):
                value += sum(r.metrics["iae"])
            if self.metric in ("iae_disturbance", "iae+iae_disturbance"):
                value += sum(r.metrics["iae_disturbance"])
            values.append(value)
        return float(np.mean(values))


@dataclass(frozen=True)
class LogTask:
    """One offline replay of an observer over a log (plain arrays: picklable)."""

    observer: str
    values: dict[str, Any]
    base_config: Any
    robot: MecanumParams
    limits: WheelLimits
    time_s: np.ndarray
    pose: np.ndarray
    wheel_speeds: np.ndarray


def replay_observer(observer: Any, robot: MecanumParams, limits: WheelLimits, time_s: np.ndarray, pose: np.ndarray,
                    wheel_speeds: np.ndarray) -> np.ndarray:
    """``f_hat`` (N, 3) of an observer run over a log, as ``mwmr report --rerun-observer`` runs it.

    The same core as ``observer_node``: the observer behind
    :class:`~mwmr_control.stepping.ObserverRunner` (the stepping rule and the
    estimate check); at sample k it gets the pose ``z_k`` and the wheel speeds
    of sample k - 1 (the command applied over ``[t_k-1, t_k]``). A refused
    estimate (the node publishes nothing) counts as zero.
    """
    runner = ObserverRunner(observer, ObserverStepper(), InputGate(GateConfig(), robot, limits))
    estimates = np.zeros((len(time_s), 3))
    applied = np.zeros(4)
    for k, t in enumerate(time_s):
        _, estimate = runner.update(int(round(t * NS_PER_S)), pose[k], applied)
        estimates[k] = estimate if estimate is not None else 0.0
        applied = wheel_speeds[k]
    return estimates


def one_step_prediction_errors(time_s: np.ndarray, pose: np.ndarray, wheel_speeds: np.ndarray,
                               estimates: np.ndarray, robot: MecanumParams) -> np.ndarray:
    """``z_k+1 - z_hat_k+1|k`` (N - 1, 3) [m, m, rad] of the disturbance-aware kinematic prediction.

    ``z_hat_k+1|k = z_k + dt D(phi) (J_r v_k + f_hat_k)`` with ``v_k`` the
    wheel speeds applied over the sample and ``phi`` the predicted mid
    heading: what the MPC's compensation assumes the next sample brings. A
    good estimate of the lumped disturbance makes it small; the pose noise
    is its floor.
    """
    jr = wheel_to_body_jacobian(robot)
    dt = np.diff(time_s)
    twist = wheel_speeds[:-1] @ jr.T + estimates[:-1]
    mid = pose[:-1, 2] + 0.5 * dt * twist[:, 2]
    c, s = np.cos(mid), np.sin(mid)
    step = dt[:, None] * np.column_stack([c * twist[:, 0] - s * twist[:, 1], s * twist[:, 0] + c * twist[:, 1],
                                         twist[:, 2]])
    error = pose[1:] - pose[:-1] - step
    error[:, 2] = wrap_angle(error[:, 2])
    return error


def evaluate_log_task(task: LogTask) -> dict[str, Any]:
    """Replay one trial's observer over the log; mean |error| per axis and their sum (the objective)."""
    config = dataclasses.replace(task.base_config, **task.values) if task.values else task.base_config
    observer = make_observer(task.observer, task.robot, config)
    estimates = replay_observer(observer, task.robot, task.limits, task.time_s, task.pose, task.wheel_speeds)
    error = one_step_prediction_errors(task.time_s, task.pose, task.wheel_speeds, estimates, task.robot)
    mean_abs = np.mean(np.abs(error), axis=0)
    return {"mean_abs_error": mean_abs.tolist(), "rms_error": np.sqrt(np.mean(error**2, axis=0)).tolist(),
            "objective": float(np.sum(mean_abs))}


@dataclass(frozen=True)
class LogObjective:
    """The observer's one-step pose prediction error on a recorded run (sum over x, y, phi of mean |e|)."""

    name: str
    robot: MecanumParams
    limits: WheelLimits
    time_s: np.ndarray
    pose: np.ndarray
    wheel_speeds: np.ndarray
    base_configs: dict[str, Any]

    unit = "m + m + rad per sample"

    @property
    def fingerprint(self) -> str:
        """Changes with the log's data (a study resumes only on the same log)."""
        digest = hashlib.sha256()
        for array in (self.time_s, self.pose, self.wheel_speeds):
            digest.update(np.ascontiguousarray(array, dtype=float).tobytes())
        return digest.hexdigest()[:16]

    @property
    def description(self) -> str:
        return f"one-step pose prediction error on {self.name} (mean |e| x + y + phi per sample)"

    def tasks(self, observer: str, values: dict[str, Any], mpc: dict[str, Any]) -> list[LogTask]:
        return [LogTask(observer, values, self.base_configs[observer], self.robot, self.limits, self.time_s,
                        self.pose, self.wheel_speeds)]

    worker = staticmethod(evaluate_log_task)

    def combine(self, results: Sequence[dict[str, Any]]) -> float:
        return float(results[0]["objective"])


# ------------------------------------------------------------------- the study
@dataclass
class StudyResult:
    """Outcome of :func:`run_study` (``summary.json``).

    Attributes
    ----------
    observer : str
    objective : str
        What was minimised, in words.
    default_value, best_value : float
        The starting configuration's objective and the best found.
    best_params : dict
        The best trial's parameters (optuna names).
    best_config : config dataclass
        The observer config they give (the starting config with them applied).
    best_mpc_values : dict
        MPC fields they give (empty unless the MPC was tuned).
    trials : int
        Finished trials in the study (this and earlier sessions).
    values : list of (int, float)
        ``(trial number, objective)`` of every complete trial.
    wall_time_s : float
        This session's wall time.
    study_path : Path
    """

    observer: str
    objective: str
    default_value: float | None
    best_value: float
    best_params: dict[str, Any]
    best_config: Any
    best_mpc_values: dict[str, Any]
    trials: int
    values: list[tuple[int, float]]
    wall_time_s: float
    study_path: Path

    def summary(self) -> dict[str, Any]:
        improvement = None
        if self.default_value:
            improvement = 100.0 * (self.default_value - self.best_value) / self.default_value
        return {"observer": self.observer, "objective": self.objective, "default_value": self.default_value,
                "best_value": self.best_value, "improvement_percent": improvement, "best_params": self.best_params,
                "best_config": config_parameters(self.best_config), "best_mpc": {k: list(v) for k, v in
                                                                                self.best_mpc_values.items()},
                "trials": self.trials, "wall_time_s": self.wall_time_s, "study": str(self.study_path)}


def _optuna():
    try:
        import optuna
    except ImportError:
        raise ConfigError("mwmr tune needs optuna: pip install optuna (the package's 'tune' extra)") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def open_study(path: Path, name: str, identity: dict[str, Any], seed: int) -> Any:
    """Create or resume the study ``name`` in SQLite file ``path``; refuse one made for something else."""
    optuna = _optuna()
    path.parent.mkdir(parents=True, exist_ok=True)
    storage = optuna.storages.RDBStorage(f"sqlite:///{path.resolve()}")
    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True, n_startup_trials=10)
    study = optuna.create_study(study_name=name, storage=storage, load_if_exists=True, direction="minimize",
                                sampler=sampler)
    stored = study.user_attrs.get("identity")
    if stored is None:
        study.set_user_attr("identity", identity)
    elif stored != identity:
        changed = sorted(k for k in set(stored) | set(identity) if stored.get(k) != identity.get(k))
        raise ConfigError(f"{path} holds study {name!r} made with other settings ({', '.join(changed)} differ); "
                          "use another --out, or the same settings to resume it")
    # Trials of an interrupted session never finished: mark them failed (they do not count).
    for trial in study.get_trials(deepcopy=False):
        if trial.state == optuna.trial.TrialState.RUNNING:
            # FrozenTrial keeps its storage id private; Trial(study, id) is how optuna itself reopens one.
            optuna.trial.Trial(study, trial._trial_id).set_user_attr("interrupted", True)
            study.tell(trial.number, state=optuna.trial.TrialState.FAIL)
    return study


def _finished(study: Any) -> int:
    optuna = _optuna()
    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL)
    return sum(1 for t in study.get_trials(deepcopy=False) if t.state in states and not t.user_attrs.get("interrupted"))


def run_study(
    observer: str,
    objective: Any,
    trials: int,
    out_dir: Path,
    executor: CampaignExecutor,
    base_config: Any,
    base_mpc: Any = None,
    tune_mpc: bool = False,
    seed: int = 0,
    progress: Any = None,
    study_name: str | None = None,
) -> StudyResult:
    """Run (or resume) a study to ``trials`` finished trials; returns the best.

    Parameters
    ----------
    observer : str
        ``avpsmo``, ``dpsmo``, ``smdo``, ``atsmdo`` or ``neso``.
    objective : ScenarioObjective or LogObjective
    trials : int
        Trial budget of the whole study (earlier sessions count).
    out_dir : Path
        Holds ``study.db``.
    executor : CampaignExecutor
    base_config : config dataclass
        The starting gains (first trial); the fields not searched keep its values.
    base_mpc : MpcConfig, optional
        The starting MPC (needed with ``tune_mpc``).
    progress : tqdm-like, optional
        ``update(1)`` per finished trial.
    """
    if observer not in SPACES:
        raise ConfigError(f"observer = {observer!r} is invalid: allowed {', '.join(SPACES)} (plain MPC has no gains)")
    optuna = _optuna()
    started = time.perf_counter()
    identity = {"observer": observer, "objective": objective.description, "data": objective.fingerprint,
                "tune_mpc": tune_mpc, "space": describe(observer, tune_mpc)}
    path = Path(out_dir) / "study.db"
    study = open_study(path, study_name or f"{observer}", identity, seed)
    live = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.WAITING)
    if not any(t.user_attrs.get("default") and t.state in live for t in study.get_trials(deepcopy=False)):
        # The starting configuration is the first trial (again, if a killed session lost it).
        study.enqueue_trial(default_params(observer, base_config, base_mpc if tune_mpc else None),
                            user_attrs={"default": True})
    done = _finished(study)
    if progress is not None:
        progress.update(done)
    running: dict[Any, tuple[Any, int]] = {}  # future -> (trial, slot)
    partial: dict[int, list[Any]] = {}  # trial number -> results so far (None where missing)
    failed: dict[int, str] = {}

    def launch() -> None:
        trial = study.ask()
        params = suggest(trial, observer, tune_mpc)
        values, mpc = config_values(observer, params), mpc_values(params)
        tasks = objective.tasks(observer, values, mpc)
        partial[trial.number] = [None] * len(tasks)
        for slot, task in enumerate(tasks):
            running[executor.submit(objective.worker, task)] = (trial, slot)

    while True:
        in_flight = len({t.number for t, _ in running.values()})
        while len(running) < executor.workers and done + in_flight < trials:
            launch()
            in_flight += 1
        if not running:
            break
        finished, _ = executor.wait_first(set(running))
        for future in finished:
            trial, slot = running.pop(future)
            try:
                partial[trial.number][slot] = future.result()
            except Exception as exc:  # noqa: BLE001 - a trial's invalid combination or a crash: the trial fails
                failed[trial.number] = f"{type(exc).__name__}: {exc}"
                partial[trial.number][slot] = exc
            results = partial[trial.number]
            if any(r is None for r in results):
                continue
            if trial.number in failed:
                trial.set_user_attr("error", failed.pop(trial.number))
                study.tell(trial, state=optuna.trial.TrialState.FAIL)
            else:
                value = objective.combine(results)
                if not math.isfinite(value):
                    trial.set_user_attr("diverged", True)
                    value = PENALTY
                study.tell(trial, min(value, PENALTY))
            del partial[trial.number]
            done += 1
            if progress is not None:
                progress.update(1)
    complete = [t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.COMPLETE]
    if not complete:
        raise ConfigError(f"every trial of study {study.study_name!r} failed; see the trials' 'error' in {path}")
    best = min(complete, key=lambda t: t.value)
    default = next((t.value for t in complete if t.user_attrs.get("default")), None)
    best_config = dataclasses.replace(base_config, **config_values(observer, best.params))
    return StudyResult(observer, objective.description, default, float(best.value), dict(best.params), best_config,
                       mpc_values(best.params), _finished(study), [(t.number, float(t.value)) for t in complete],
                       time.perf_counter() - started, path)


# ------------------------------------------------------------------ the outputs
def observer_parameter_file(result: StudyResult) -> str:
    """The best gains as an ``observer_node.yaml`` block (``/**: ros__parameters: {observer, <name>: ...}``)."""
    header = "\n".join([
        f"Tuned by `mwmr tune` ({result.trials} trials, study {result.study_path}).",
        f"Objective: {result.objective}.",
        f"Starting gains: {result.default_value:.6g}; best: {result.best_value:.6g}." if result.default_value
        else f"Best: {result.best_value:.6g}.",
        "Pass with --params-file, or merge into config/observer_node.yaml.",
    ])
    return dump_parameters({"observer": result.observer, result.observer: config_parameters(result.best_config)},
                           header)


def mpc_parameter_file(result: StudyResult) -> str:
    """The best MPC weights as an ``mpc_node.yaml`` block (only with ``--tune-mpc``)."""
    values = {"mpc": {k: [float(x) for x in v] for k, v in result.best_mpc_values.items()}}
    return dump_parameters(values, f"MPC weights tuned by `mwmr tune` with the {result.observer} observer "
                                   f"({result.trials} trials). Objective: {result.objective}.")


def plot_study(results: Sequence[StudyResult], path: Path, title: str, ylabel: str) -> Path:
    """Objective of every trial and the best so far, one colour per study (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mwmr_sim.plots import COLORS, LABELS

    fig, ax = plt.subplots(figsize=(9, 5.5))
    for result in results:
        numbers = np.array([n for n, _ in result.values])
        values = np.array([v for _, v in result.values])
        order = np.argsort(numbers)
        numbers, values = numbers[order], values[order]
        color = COLORS.get(result.observer)
        label = LABELS.get(result.observer, result.observer).replace("-MPC", "")
        ax.plot(numbers, values, ".", ms=4, alpha=0.45, color=color, label=f"{label}: trials")
        ax.step(numbers, np.minimum.accumulate(values), where="post", lw=1.8, color=color,
                label=f"{label}: best so far ({result.best_value:.4g})")
        if result.default_value is not None:
            ax.axhline(result.default_value, ls=":", lw=1.0, color=color)
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(loc="upper right", fontsize=8, ncol=2 if len(results) > 2 else 1)
    ax.text(0.01, 0.01, "dotted: the starting gains (trial 0)", transform=ax.transAxes, fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
