"""``mwmr experiment``: batch runs of a scenario for several controllers, no ROS.

Writes ``metrics.json``, one CSV per run under ``csv/`` and figures under
``figures/`` in ``--out``, and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from mwmr_control.validation import ConfigError
from mwmr_sim.batch import CONTROLLERS, RunLog, run_closed_loop
from mwmr_sim.metrics import format_table, run_metrics, summarize, write_run_csv
from mwmr_control.share import resolve_scenario_path
from mwmr_sim.scenario import load_scenario


def parse_controllers(text: str) -> list[str]:
    """``all`` or a comma-separated list of controller names."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    if names == ["all"]:
        return list(CONTROLLERS)
    for name in names:
        if name not in CONTROLLERS:
            raise ConfigError(f"--controllers {name!r} is invalid: allowed all or a list of {', '.join(CONTROLLERS)}")
    return names


def _one_run(task: tuple[str, dict[str, Any], str, int, str]) -> tuple[dict[str, Any], RunLog]:
    scenario_path, overrides, controller, run_index, csv_dir = task
    scenario = load_scenario(scenario_path, run_index, overrides)
    log = run_closed_loop(scenario, controller)
    write_run_csv(log, Path(csv_dir) / f"{controller}_run{run_index:02d}.csv")
    return run_metrics(log, scenario), log


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mwmr experiment",
        description=(
            "Run a scenario without ROS for several controllers (plain MPC and MPC with each observer) and "
            "write metrics.json, per-run CSVs and paper-style figures. Case 1: 'rectangle'; case 2 with its "
            "30-run Monte Carlo: 's_shape --runs 30'."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("scenario", nargs="?", default="rectangle",
                        help="scenario name in config/scenarios (rectangle, s_shape) or a YAML path")
    parser.add_argument("--controllers", default="all",
                        help=f"'all' or comma-separated from: {', '.join(CONTROLLERS)} (mpc = plain MPC)")
    parser.add_argument("--runs", type=int, default=None,
                        help="Monte Carlo runs n_e = 1..N (default: the scenario's monte_carlo.runs, 1 for case 1)")
    parser.add_argument("--duration", type=float, default=None, help="override the scenario duration [s]")
    parser.add_argument("--out", type=Path, default=Path("runs/experiment"), help="output folder")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    parser.add_argument("--plot-run", type=int, default=None,
                        help="run whose time series are plotted (default: the middle run)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def run_experiment(args: argparse.Namespace) -> dict[str, Any]:
    """Run the experiment described by parsed arguments; return metrics.json's content."""
    started = time.perf_counter()
    scenario_path = str(resolve_scenario_path(args.scenario))
    overrides: dict[str, Any] = {}
    if args.duration is not None:
        overrides["duration_s"] = args.duration
    first = load_scenario(scenario_path, 1, overrides)
    runs = first.runs if args.runs is None else args.runs
    if runs < 1 or runs > 10000:
        raise ConfigError(f"--runs = {runs} is invalid: allowed 1 .. 10000")
    controllers = parse_controllers(args.controllers)
    out: Path = args.out
    csv_dir = out / "csv"
    csv_dir.mkdir(parents=True, exist_ok=True)
    plot_run = args.plot_run if args.plot_run is not None else (runs + 1) // 2
    tasks = [(scenario_path, overrides, c, n, str(csv_dir)) for n in range(1, runs + 1) for c in controllers]
    per_run: list[dict[str, Any]] = []
    plot_logs: dict[str, RunLog] = {}
    progress = _progress(len(tasks), args.quiet)
    jobs = max(1, min(args.jobs, len(tasks)))
    if jobs == 1:
        results = (_one_run(task) for task in tasks)
        for metrics, log in results:
            _collect(metrics, log, plot_run, per_run, plot_logs)
            progress.update(1)
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(_one_run, task) for task in tasks]
            for future in as_completed(futures):
                metrics, log = future.result()
                _collect(metrics, log, plot_run, per_run, plot_logs)
                progress.update(1)
    progress.close()
    order = {c: i for i, c in enumerate(controllers)}
    per_run.sort(key=lambda r: (r["run_index"], order[r["controller"]]))
    summary = summarize(sorted(per_run, key=lambda r: order[r["controller"]]))
    figures: list[str] = []
    if not args.no_plots:
        from mwmr_sim.plots import write_all_figures

        logs = [plot_logs[c] for c in controllers if c in plot_logs]
        figures = [str(p) for p in write_all_figures(logs, per_run, out / "figures", first.name)]
    result = {
        "scenario": first.name,
        "scenario_file": scenario_path,
        "controllers": controllers,
        "runs": runs,
        "duration_s": first.duration_s,
        "sample_time_s": first.sample_time_s,
        "wall_time_s": time.perf_counter() - started,
        "summary": summary,
        "per_run": per_run,
        "figures": figures,
        "csv_dir": str(csv_dir),
    }
    (out / "metrics.json").write_text(json.dumps(result, indent=2))
    return result


def _collect(metrics: dict, log: RunLog, plot_run: int, per_run: list, plot_logs: dict) -> None:
    per_run.append(metrics)
    if log.run_index == plot_run:
        plot_logs[log.controller] = log


class _NoProgress:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, quiet: bool) -> Any:
    if quiet:
        return _NoProgress()
    from tqdm import tqdm

    return tqdm(total=total, unit="run", desc="simulating", file=sys.stderr, dynamic_ncols=True)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        result = run_experiment(args)
    except ConfigError as exc:
        print(f"mwmr experiment: {exc}", file=sys.stderr)
        return 2
    print(f"\nScenario {result['scenario']}: {result['runs']} run(s) x {len(result['controllers'])} controller(s), "
          f"wall time {result['wall_time_s']:.1f} s")
    print(format_table(result["summary"]))
    print(f"\nmetrics: {args.out / 'metrics.json'}\nCSV:     {result['csv_dir']}")
    if result["figures"]:
        print(f"figures: {Path(result['figures'][0]).parent}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
