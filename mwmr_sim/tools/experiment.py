"""``mwmr experiment``: batch runs of a scenario for several controllers, no ROS.

Writes ``metrics.json``, one CSV per run under ``csv/`` and figures under
``figures/`` in ``--out``, and prints a table. ``--set plant.odom_delay_s=0.1``
changes one scenario value; ``--sweep`` runs the robustness campaign of
:mod:`mwmr_sim.robustness` instead; ``--compare-odometry-sources`` adds a
figure of one controller fed each odometry source.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from mwmr_control.share import load_yaml_mapping, resolve_scenario_path
from mwmr_control.validation import ConfigError
from mwmr_sim.batch import CONTROLLERS, RunLog, run_closed_loop
from mwmr_sim.campaign import ScenarioSource, experiment_tasks, simulate
from mwmr_sim.executor import add_executor_arguments, make_executor
from mwmr_sim.metrics import format_table, run_metrics, summarize, write_run_csv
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
    parser.add_argument("scenario", nargs="?", default=None,
                        help="scenario name in config/scenarios (rectangle, s_shape, realistic) or a YAML path "
                             "(default: rectangle; with --sweep: realistic)")
    parser.add_argument("--controllers", default="all",
                        help=f"'all' or comma-separated from: {', '.join(CONTROLLERS)} (mpc = plain MPC)")
    parser.add_argument("--runs", type=int, default=None,
                        help="Monte Carlo runs n_e = 1..N (default: the scenario's monte_carlo.runs, 1 for case 1)")
    parser.add_argument("--duration", type=float, default=None, help="override the scenario duration [s]")
    parser.add_argument("--out", type=Path, default=Path("runs/experiment"), help="output folder")
    add_executor_arguments(parser)
    parser.add_argument("--plot-run", type=int, default=None,
                        help="run whose time series are plotted (default: the middle run)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="settings",
                        help="change one scenario value, e.g. plant.odom_delay_s=0.1 or "
                             "observers.avpsmo.estimate_filter_time_constant_s=0 (VALUE is YAML; repeatable)")
    parser.add_argument("--compare-odometry-sources", action="store_true",
                        help="also run AVPSMO-MPC on the plot run with each odometry source (measured_pose, "
                             "wheel_odometry) and plot what its observer sees with each")
    fair = parser.add_argument_group("fair comparison")
    fair.add_argument("--tuned-on", default=None, metavar="SCENARIO",
                      help="tune the five observers on SCENARIO with --trials optuna trials each (tracking IAE), "
                           "then evaluate every controller on this scenario's runs, as shipped and tuned")
    fair.add_argument("--trials", type=int, default=100, help="with --tuned-on: optuna trials per observer")
    sweep = parser.add_argument_group("robustness campaign")
    sweep.add_argument("--sweep", nargs="?", const="default", default=None, metavar="SWEEP.yaml",
                       help="run the robustness campaign (all six controllers, one factor at a time around the "
                            "scenario: noise, delay, wheel radius, drive lag, odometry rate); a YAML file may set "
                            "base_scenario, design, seeds, levels")
    sweep.add_argument("--seeds", type=int, default=None, help="Monte Carlo runs per sweep point (default 10)")
    sweep.add_argument("--sweep-design", choices=("one_at_a_time", "full"), default=None,
                       help="one factor at a time around the scenario (default) or the full grid")
    return parser


def apply_settings(scenario_path: str, settings: list[str]) -> dict[str, Any]:
    """Top-level scenario overrides from ``KEY=VALUE`` settings (dotted keys reach into blocks).

    Raises
    ------
    ConfigError
        For a setting without ``=`` or a key path through a non-mapping.
    """
    source = load_yaml_mapping(Path(scenario_path), "scenario")
    overrides: dict[str, Any] = {}
    for setting in settings:
        key, sep, text = setting.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {setting!r} is invalid: allowed KEY=VALUE, e.g. plant.odom_delay_s=0.1")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ConfigError(f"--set {setting!r} is invalid: VALUE is not YAML") from None
        path = key.strip().split(".")
        top = path[0]
        if len(path) == 1:
            overrides[top] = value
            continue
        block = overrides.setdefault(top, _copy_mapping(source.get(top)))
        node = block
        for part in path[1:-1]:
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                raise ConfigError(f"--set {setting!r} is invalid: {part} is not a mapping in the scenario")
            node = child
        node[path[-1]] = value
    return overrides


def _copy_mapping(value: Any) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(f"scenario block {value!r} is not a mapping")
    return {k: _copy_mapping(v) if isinstance(v, dict) else v for k, v in value.items()}


def run_experiment(args: argparse.Namespace) -> dict[str, Any]:
    """Run the experiment described by parsed arguments; return metrics.json's content."""
    started = time.perf_counter()
    scenario_path = str(resolve_scenario_path(args.scenario or "rectangle"))
    overrides: dict[str, Any] = apply_settings(scenario_path, args.settings)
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
    source = ScenarioSource.load(scenario_path, overrides)
    # Every log comes back (its CSV is written here: workers never write files); only the plot run's is kept.
    tasks = [dataclasses.replace(t, keep_log=True) for t in experiment_tasks(source, controllers, range(1, runs + 1))]
    per_run: list[dict[str, Any]] = []
    plot_logs: dict[str, RunLog] = {}
    progress = _progress(len(tasks), args.quiet)
    with make_executor(max(1, min(args.jobs, len(tasks))), args.dask) as executor:
        for _, result in executor.imap_unordered(simulate, tasks):
            log = result.log
            write_run_csv(log, csv_dir / f"{log.controller}_run{log.run_index:02d}.csv")
            _collect(result.metrics, log, plot_run, per_run, plot_logs)
            progress.update(1)
    progress.close()
    order = {c: i for i, c in enumerate(controllers)}
    per_run.sort(key=lambda r: (r["run_index"], order[r["controller"]]))
    summary = summarize(sorted(per_run, key=lambda r: order[r["controller"]]))
    figures: list[str] = []
    if not args.no_plots:
        from mwmr_sim.plots import write_all_figures

        logs = [plot_logs[c] for c in controllers if c in plot_logs]
        figures = [str(p) for p in write_all_figures(logs, per_run, out / "figures", first.name, first.robot,
                                                     first.sample_time_s)]
    odometry_sources = None
    if args.compare_odometry_sources:
        odometry_sources, figure = compare_odometry_sources(scenario_path, overrides, plot_run, out, args.no_plots)
        if figure is not None:
            figures.append(str(figure))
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
    if odometry_sources is not None:
        result["odometry_sources"] = odometry_sources
    (out / "metrics.json").write_text(json.dumps(result, indent=2))
    return result


def compare_odometry_sources(scenario_path: str, overrides: dict[str, Any], run_index: int, out: Path,
                             no_plots: bool) -> tuple[dict[str, Any], Path | None]:
    """AVPSMO-MPC on one run with each odometry source; metrics per source and the figure."""
    from mwmr_sim.plant import ODOMETRY_SOURCES

    base = load_scenario(scenario_path, run_index, overrides)
    runs: dict[str, RunLog] = {}
    metrics: dict[str, Any] = {}
    for source in ODOMETRY_SOURCES:
        plant = {**_copy_mapping(base.source.get("plant")), "odometry_source": source}
        scenario = load_scenario(scenario_path, run_index, {**overrides, "plant": plant})
        runs[source] = run_closed_loop(scenario, "avpsmo")
        m = run_metrics(runs[source], scenario)
        drift = runs[source].measured_pose - runs[source].pose
        metrics[source] = {
            "steady_max_abs_error": m["steady_max_abs_error"], "iae": m["iae"],
            "iae_disturbance": m["iae_disturbance"],
            "final_published_minus_true_pose": drift[-1].tolist(),
        }
    figure = None
    if not no_plots:
        from mwmr_sim.plots import plot_odometry_sources

        figure = plot_odometry_sources(runs, out / "figures" / "odometry_sources.png",
                                       f"AVPSMO-MPC, {base.name} run {run_index}: odometry source")
    return metrics, figure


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


def run_sweep_command(args: argparse.Namespace) -> dict[str, Any]:
    """``--sweep``: the robustness campaign; writes robustness.json/.md and figures in ``--out``."""
    from mwmr_sim.robustness import SweepSpec, run_sweep, spec_from_file, sweep_points, seed_runs, write_outputs

    extra = {"seeds": args.seeds, "design": args.sweep_design, "duration_s": args.duration}
    if args.scenario is not None:
        extra["base_scenario"] = args.scenario
    if args.controllers != "all":
        extra["controllers"] = tuple(parse_controllers(args.controllers))
    if args.sweep == "default":
        spec = SweepSpec(**{k: v for k, v in extra.items() if v is not None})
    else:
        spec = spec_from_file(Path(args.sweep), **extra)
    total = len(sweep_points(spec)) * len(seed_runs(spec)) * len(spec.controllers)
    progress = _progress(total, args.quiet)
    result = run_sweep(spec, jobs=max(1, args.jobs), progress=progress, dask=args.dask)
    write_outputs(result, args.out, plots=not args.no_plots)
    return result


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.tuned_on is not None:
        from mwmr_sim.fair_comparison import fair_comparison

        try:
            with make_executor(args.jobs, args.dask) as executor:
                fair_comparison(args.out, executor, args.trials, args.tuned_on, args.scenario or "s_shape",
                                args.runs or 30, quiet=args.quiet, figures=not args.no_plots)
        except ConfigError as exc:
            print(f"mwmr experiment: {exc}", file=sys.stderr)
            return 2
        print((args.out / "fair_comparison.md").read_text())
        return 0
    if args.sweep is not None:
        try:
            result = run_sweep_command(args)
        except ConfigError as exc:
            print(f"mwmr experiment: {exc}", file=sys.stderr)
            return 2
        from mwmr_sim.robustness import markdown_tables

        print(markdown_tables(result))
        print(f"\nrobustness: {args.out / 'robustness.json'}, {args.out / 'robustness.md'}")
        return 0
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
    for source, m in (result.get("odometry_sources") or {}).items():
        print(f"AVPSMO-MPC with {source}: steady max |error| x, y = {1e3 * m['steady_max_abs_error'][0]:.1f}, "
              f"{1e3 * m['steady_max_abs_error'][1]:.1f} mm (true pose); estimation IAE "
              f"{sum(m['iae_disturbance']):.2f}; published - true pose at the end "
              f"{', '.join(f'{v:+.3f}' for v in m['final_published_minus_true_pose'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
