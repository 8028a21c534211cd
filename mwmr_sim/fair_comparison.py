"""A fair comparison of the observers: the same tuning budget for each, tested on runs no tuning saw.

1. Tune each of the five observers (AVPSMO, DPSMO, SMDO, ATSMDO, NESO)
   with the same number of optuna trials on the tuning scenario (case 1,
   ``rectangle``), minimising the tracking IAE (:mod:`mwmr_sim.tuning`).
2. Evaluate every controller on the evaluation scenario's Monte Carlo
   (case 2, ``s_shape``, 30 runs) twice: with the gains as shipped (our
   K_i(0), the paper's values elsewhere) and with the tuned gains. Plain MPC
   has nothing to tune and appears in both tables.
3. State, from the medians, whether the paper's claim holds: AVPSMO-MPC
   best in tracking (IAE x + y + phi) and in estimation (IAE of f_hat).

Equal budget is equal *trials*, not equal thoroughness: AVPSMO searches
12 numbers, NESO one; that is the point of a budget.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from mwmr_sim.campaign import RunResult, ScenarioSource, experiment_tasks, run_tasks
from mwmr_sim.executor import CampaignExecutor
from mwmr_sim.plots import LABELS
from mwmr_sim.tuning import ScenarioObjective, StudyResult, observer_parameter_file, plot_study, run_study
from mwmr_sim.tuning_space import config_values

OBSERVERS_COMPARED = ("avpsmo", "dpsmo", "smdo", "atsmdo", "neso")


@dataclass
class ComparisonTables:
    """Per-controller medians over the evaluation runs of one configuration (shipped or tuned)."""

    label: str
    rows: dict[str, dict[str, Any]]

    def best(self, key: str, candidates: Sequence[str]) -> str:
        """The controller with the smallest median ``key`` among ``candidates``."""
        return min(candidates, key=lambda c: self.rows[c][key])


def medians(results: Sequence[RunResult], controllers: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Median IAE per axis and summed (tracking and estimation), worst convergence, violations."""
    rows: dict[str, dict[str, Any]] = {}
    for c in controllers:
        runs = [r.metrics for r in results if r.task.controller == c]
        iae = np.array([m["iae"] for m in runs])
        est = np.array([m["iae_disturbance"] for m in runs])
        conv = [m["observer_convergence_s"] for m in runs]
        rows[c] = {
            "runs": len(runs),
            "iae": np.median(iae, axis=0).tolist(),
            "iae_sum": float(np.median(iae.sum(axis=1))),
            "iae_disturbance": np.median(est, axis=0).tolist(),
            "iae_disturbance_sum": float(np.median(est.sum(axis=1))),
            "worst_convergence_s": None if c == "mpc" or any(v is None for v in conv) else float(max(conv)),
            "constraint_violations": int(sum(m["constraint_violations"] for m in runs)),
        }
    return rows


def markdown_table(tables: ComparisonTables) -> str:
    """The README's case-2 table layout: medians over runs."""
    lines = [f"**{tables.label}**", "",
             "| controller | IAE x [m s] | IAE y [m s] | IAE φ [rad s] | IAE x+y+φ | IAE f̂ x | IAE f̂ y | IAE f̂ ω | "
             "IAE f̂ sum | worst convergence [s] | violations |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    best_track = tables.best("iae_sum", list(tables.rows))
    observers = [c for c in tables.rows if c != "mpc"]
    best_est = tables.best("iae_disturbance_sum", observers) if observers else None
    for c, r in tables.rows.items():
        name = LABELS.get(c, c)
        track = f"**{r['iae_sum']:.3f}**" if c == best_track else f"{r['iae_sum']:.3f}"
        if c == "mpc":
            est_cells = [f"{v:.3f}" for v in r["iae_disturbance"]] + [f"{r['iae_disturbance_sum']:.3f}"]
        else:
            est_cells = [f"{v:.4f}" for v in r["iae_disturbance"]]
            total = f"{r['iae_disturbance_sum']:.4f}"
            est_cells.append(f"**{total}**" if c == best_est else total)
        conv = "–" if r["worst_convergence_s"] is None else f"{r['worst_convergence_s']:.1f}"
        lines.append(f"| {name} | {r['iae'][0]:.3f} | {r['iae'][1]:.3f} | {r['iae'][2]:.3f} | {track} | "
                     + " | ".join(est_cells) + f" | {conv} | {r['constraint_violations']} |")
    return "\n".join(lines)


def verdict(tables: ComparisonTables) -> dict[str, Any]:
    """Does AVPSMO-MPC have the smallest median tracking and estimation IAE?"""
    observers = [c for c in tables.rows if c != "mpc"]
    track_order = sorted(tables.rows, key=lambda c: tables.rows[c]["iae_sum"])
    est_order = sorted(observers, key=lambda c: tables.rows[c]["iae_disturbance_sum"])
    holds_track, holds_est = track_order[0] == "avpsmo", est_order[0] == "avpsmo"

    def line(kind: str, order: list[str], key: str) -> str:
        best, av = order[0], tables.rows["avpsmo"][key]
        if best == "avpsmo":
            runner = order[1]
            return (f"{kind}: AVPSMO-MPC best ({av:.4g} vs {LABELS[runner]} {tables.rows[runner][key]:.4g}, "
                    f"{100 * (tables.rows[runner][key] - av) / tables.rows[runner][key]:.1f} % lower)")
        return (f"{kind}: {LABELS[best]} best ({tables.rows[best][key]:.4g}); AVPSMO-MPC ranks "
                f"{order.index('avpsmo') + 1} of {len(order)} ({av:.4g}, {100 * (av - tables.rows[best][key]) / tables.rows[best][key]:.1f} % higher)")

    return {"tracking_holds": holds_track, "estimation_holds": holds_est, "claim_holds": holds_track and holds_est,
            "tracking": line("tracking (median IAE x+y+φ)", track_order, "iae_sum"),
            "estimation": line("estimation (median IAE f̂ sum)", est_order, "iae_disturbance_sum"),
            "tracking_order": track_order, "estimation_order": est_order}


def _progress(total: int, desc: str, unit: str, quiet: bool) -> Any:
    if quiet:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True)


def fair_comparison(
    out_dir: Path,
    executor: CampaignExecutor,
    trials: int,
    tuned_on: str = "rectangle",
    evaluate_on: str = "s_shape",
    runs: int = 30,
    observers: Sequence[str] = OBSERVERS_COMPARED,
    metric: str = "iae",
    seed: int = 0,
    plot_run: int | None = None,
    quiet: bool = False,
    figures: bool = True,
) -> dict[str, Any]:
    """Tune every observer on ``tuned_on`` with ``trials`` trials, evaluate on ``evaluate_on``'s ``runs`` runs.

    Writes into ``out_dir``: ``tuning/<observer>/study.db`` (resumable) and
    ``observer_node.yaml``, ``fair_comparison.json``, ``fair_comparison.md``
    (both tables and the verdict) and figures. Returns the JSON's content.
    """
    out_dir = Path(out_dir)
    started = time.perf_counter()
    tune_source = ScenarioSource.load(tuned_on)
    tune_scenario = tune_source.scenario(1)
    tune_runs = tuple(range(1, tune_scenario.runs + 1))
    objective = ScenarioObjective(tune_source, tune_runs, metric)
    studies: dict[str, StudyResult] = {}
    tune_started = time.perf_counter()
    for name in observers:
        progress = _progress(trials, f"tuning {name}", "trial", quiet)
        studies[name] = run_study(name, objective, trials, out_dir / "tuning" / name, executor,
                                  tune_scenario.observers[name], tune_scenario.mpc, seed=seed, progress=progress)
        if progress is not None:
            progress.close()
        (out_dir / "tuning" / name / "observer_node.yaml").write_text(observer_parameter_file(studies[name]))
    tune_wall = time.perf_counter() - tune_started
    eval_source = ScenarioSource.load(evaluate_on)
    run_list = list(range(1, runs + 1))
    plot_run = plot_run if plot_run is not None else (runs + 1) // 2
    controllers = ["mpc", *observers]
    tuned_values = {name: config_values(name, s.best_params) for name, s in studies.items()}
    tasks = experiment_tasks(eval_source, controllers, run_list, keep_log_run=plot_run) + \
        experiment_tasks(eval_source, list(observers), run_list, tuned_values, keep_log_run=plot_run)
    eval_started = time.perf_counter()
    progress = _progress(len(tasks), f"evaluating on {evaluate_on}", "run", quiet)
    results = run_tasks(executor, tasks, progress)
    if progress is not None:
        progress.close()
    eval_wall = time.perf_counter() - eval_started
    n_default = len(run_list) * len(controllers)
    default_results, tuned_results = results[:n_default], results[n_default:]
    default = ComparisonTables(f"{evaluate_on}, {runs} runs, gains as shipped (our K_i(0))",
                               medians(default_results, controllers))
    tuned_rows = medians(tuned_results, list(observers))
    tuned = ComparisonTables(f"{evaluate_on}, {runs} runs, every observer tuned on {tuned_on} with {trials} trials",
                             {"mpc": default.rows["mpc"], **tuned_rows})
    figure_paths: list[str] = []
    if figures:
        from mwmr_sim.paper_figures import write_paper_figures
        from mwmr_sim.plots import plot_iae_boxplots

        figure_paths.append(str(plot_study(list(studies.values()), out_dir / "figures" / "tuning_objective.png",
                                           f"Tuning on {tuned_on}: {objective.description}, {trials} trials each",
                                           f"objective [{objective.unit}]")))
        tuned_per_run = [r.metrics for r in default_results if r.task.controller == "mpc"] + \
            [r.metrics for r in tuned_results]
        figure_paths.append(str(plot_iae_boxplots(tuned_per_run, out_dir / "figures" / "iae_boxplot_tuned.png", "iae",
                                                  f"Tracking IAE over {runs} runs ({evaluate_on}), tuned on {tuned_on}",
                                                  "IAE [m s] / [rad s]")))
        figure_paths.append(str(plot_iae_boxplots(tuned_per_run, out_dir / "figures" /
                                                  "iae_disturbance_boxplot_tuned.png", "iae_disturbance",
                                                  f"Estimation IAE over {runs} runs ({evaluate_on}), tuned on "
                                                  f"{tuned_on}", "IAE [m] / [rad]")))
        scenario = eval_source.scenario(plot_run)
        shipped_logs = [r.log for r in default_results if r.log is not None]
        tuned_logs = [log for log in shipped_logs if log.controller == "mpc"] + \
            [r.log for r in tuned_results if r.log is not None]
        for label, logs in (("shipped", shipped_logs), ("tuned", tuned_logs)):
            figure_paths += [str(p) for p in write_paper_figures(logs, scenario.robot, scenario.sample_time_s,
                                                                 out_dir / "figures" / label, evaluate_on)]
    result = {
        "tuned_on": tuned_on, "evaluated_on": evaluate_on, "runs": runs, "trials_per_observer": trials,
        "objective": objective.description, "executor": executor.description,
        "wall_time_s": {"tuning": tune_wall, "evaluation": eval_wall, "total": time.perf_counter() - started},
        "studies": {name: s.summary() for name, s in studies.items()},
        "shipped": default.rows, "tuned": tuned.rows,
        "verdict_shipped": verdict(default), "verdict_tuned": verdict(tuned),
        "figures": figure_paths,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "fair_comparison.json").write_text(json.dumps(result, indent=2))
    (out_dir / "fair_comparison.md").write_text(report_markdown(result, default, tuned))
    return result


def report_markdown(result: dict[str, Any], default: ComparisonTables, tuned: ComparisonTables) -> str:
    """Both tables, the budget, the wall times and the verdicts."""
    wall = result["wall_time_s"]
    lines = [f"# Fair comparison: tuned on {result['tuned_on']}, evaluated on {result['evaluated_on']} "
             f"({result['runs']} runs)", "",
             f"Budget: {result['trials_per_observer']} optuna trials per observer (TPE), objective: "
             f"{result['objective']}. Executor: {result['executor']}. Wall time: tuning {wall['tuning']:.0f} s, "
             f"evaluation {wall['evaluation']:.0f} s, total {wall['total']:.0f} s.", "",
             markdown_table(default), "", markdown_table(tuned), "", "Tuning (objective on the tuning scenario):", ""]
    for name, s in result["studies"].items():
        gain = "" if s["improvement_percent"] is None else f" ({s['improvement_percent']:.1f} % better)"
        lines.append(f"- {LABELS[name]}: shipped {s['default_value']:.4g} -> tuned {s['best_value']:.4g}{gain}")
    for key, title in (("verdict_shipped", "Gains as shipped"), ("verdict_tuned", "Equal-budget tuning")):
        v = result[key]
        lines += ["", f"{title}: the paper's claim (AVPSMO-MPC best in tracking and estimation) "
                  f"{'holds' if v['claim_holds'] else 'does not hold'}.", f"- {v['tracking']}", f"- {v['estimation']}"]
    return "\n".join(lines) + "\n"
