"""``mwmr tune``: tune an observer's gains (and optionally the MPC weights) with optuna.

Three uses:

* ``mwmr tune avpsmo --scenario rectangle`` -- minimise the tracking IAE
  over a scenario's runs (batch simulations);
* ``mwmr tune avpsmo --log run.mcap`` -- minimise the observer's one-step
  pose prediction error replayed over a recorded run (a real log has no
  true disturbance);
* ``mwmr tune --fair --tuned-on rectangle --evaluate-on s_shape --runs 30
  --trials N`` -- tune all five observers with the same budget on one case
  and compare them on another that no tuning saw.

The study is stored in ``<out>/study.db`` (SQLite) and resumes when the
command is run again; the best gains are written as ``observer_node.yaml``
(and ``mpc_node.yaml`` with ``--tune-mpc``), with a figure of the objective
over the trials. Simulations run on local processes (``--jobs``) or a Dask
cluster (``--dask``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from mwmr_control.validation import ConfigError
from mwmr_sim.campaign import ScenarioSource
from mwmr_sim.executor import add_executor_arguments, make_executor
from mwmr_sim.tuning import (SCENARIO_METRICS, ScenarioObjective, StudyResult, mpc_parameter_file,
                             observer_parameter_file, plot_study, run_study)
from mwmr_sim.tuning_space import SPACES, describe


def parse_runs(text: str, default: int) -> tuple[int, ...]:
    """``all`` (the scenario's runs), ``N`` (1..N), ``a-b`` or ``1,5,9``."""
    text = text.strip()
    try:
        if text == "all":
            runs = tuple(range(1, default + 1))
        elif "-" in text:
            a, b = (int(v) for v in text.split("-", 1))
            runs = tuple(range(a, b + 1))
        elif "," in text:
            runs = tuple(int(v) for v in text.split(",") if v.strip())
        else:
            runs = tuple(range(1, int(text) + 1))
    except ValueError:
        runs = ()
    if not runs or min(runs) < 1 or max(runs) > 10000:
        raise ConfigError(f"--runs = {text!r} is invalid: allowed all, N, a-b or a comma list of run indices 1..10000")
    return runs


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mwmr tune",
        description=(
            "Tune an observer's free parameters (AVPSMO K_i(0), adaptation rates, eta, chi; DPSMO/SMDO/ATSMDO "
            "gains; NESO epsilon) and optionally the MPC weights with optuna (TPE), within the paper's "
            "constraints (eta1 > 1, 0 < eta2 < 1, eta3 > 1, 0 < epsilon < 1, n < m <= 2n, gains > 0). The "
            "objective is the tracking IAE over a scenario's runs, or with --log the one-step pose prediction "
            "error on a recorded run. The study (SQLite) resumes when run again with the same --out."),
        epilog=("examples:  mwmr tune avpsmo --scenario rectangle --trials 100  |  "
                "mwmr tune neso --log runs/sim/run.mcap  |  "
                "mwmr tune --fair --tuned-on rectangle --evaluate-on s_shape --runs 30 --trials 100"),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("observer", nargs="?", choices=sorted(SPACES), help="observer to tune (not with --fair)")
    parser.add_argument("--scenario", default=None,
                        help="scenario of the runs (default: rectangle); with --log: supplies the robot, limits and "
                             "starting gains (default: the log's own scenario, else rectangle)")
    parser.add_argument("--runs", default="all", help="runs n_e of the scenario per trial: all, N, a-b or 1,5,9 "
                                                      "(with --fair: the evaluation scenario's runs, default 30)")
    parser.add_argument("--duration", type=float, default=None, help="override the scenario duration [s]")
    parser.add_argument("--objective", default="iae", choices=SCENARIO_METRICS,
                        help="iae: tracking IAE x + y + phi; iae_disturbance: estimation IAE (simulation only)")
    parser.add_argument("--log", type=Path, default=None, metavar="LOG.mcap",
                        help="tune on a recorded run: minimise the one-step pose prediction error")
    parser.add_argument("--params", type=Path, default=None, metavar="MPC_NODE.yaml",
                        help="with --log: the robot the log was driven with (default: the log's scenario)")
    parser.add_argument("--wheels", default="commanded", choices=("commanded", "measured"),
                        help="with --log: the observer's wheel speeds, wheel_commands or joint_states velocities")
    parser.add_argument("--tune-mpc", action="store_true",
                        help="also tune the MPC weights (Q position, Q velocity, P): simulation objectives only")
    parser.add_argument("--trials", type=int, default=100, help="trial budget of the study (earlier sessions count)")
    parser.add_argument("--seed", type=int, default=0, help="sampler seed (reproducible with --jobs 1)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder holding study.db (default: runs/tune/<observer>, runs/fair)")
    parser.add_argument("--fair", action="store_true",
                        help="tune all five observers with the same budget on --tuned-on, compare on --evaluate-on")
    parser.add_argument("--tuned-on", default="rectangle", help="with --fair: the tuning scenario (case 1)")
    parser.add_argument("--evaluate-on", default="s_shape", help="with --fair: the evaluation scenario (case 2)")
    add_executor_arguments(parser)
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def _progress(total: int, desc: str, quiet: bool) -> Any:
    if quiet:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="trial", file=sys.stderr, dynamic_ncols=True)


def _tune_one(args: argparse.Namespace, executor: Any) -> tuple[StudyResult, str]:
    overrides = {"duration_s": args.duration} if args.duration is not None else {}
    if args.log is not None:
        if args.tune_mpc:
            raise ConfigError("--tune-mpc needs a simulation objective (a log cannot replay other MPC weights)")
        from mwmr_sim.tuning_log import load_log_objective

        objective, base = load_log_objective(args.log, args.scenario, args.params, args.wheels)
    else:
        source = ScenarioSource.load(args.scenario or "rectangle", overrides)
        base = source.scenario(1)
        objective = ScenarioObjective(source, parse_runs(args.runs, base.runs), args.objective)
    out = args.out or Path("runs/tune") / args.observer
    progress = _progress(args.trials, f"tuning {args.observer}", args.quiet)
    try:
        result = run_study(args.observer, objective, args.trials, out, executor, base.observers[args.observer],
                           base.mpc, args.tune_mpc, args.seed, progress)
    finally:
        if progress is not None:
            progress.close()
    (out / "observer_node.yaml").write_text(observer_parameter_file(result))
    if args.tune_mpc:
        (out / "mpc_node.yaml").write_text(mpc_parameter_file(result))
    if not args.no_plots:
        plot_study([result], out / "objective.png", f"mwmr tune {args.observer}: {objective.description}",
                   f"objective [{objective.unit}]")
    (out / "summary.json").write_text(json.dumps(result.summary(), indent=2))
    return result, str(out)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.trials < 1:
            raise ConfigError(f"--trials = {args.trials} is invalid: allowed an integer >= 1")
        if args.fair:
            if args.observer or args.log:
                raise ConfigError("--fair tunes all five observers on simulations: give no OBSERVER and no --log")
            from mwmr_sim.fair_comparison import fair_comparison

            runs = 30 if args.runs == "all" else len(parse_runs(args.runs, 30))
            with make_executor(args.jobs, args.dask) as executor:
                result = fair_comparison(args.out or Path("runs/fair"), executor, args.trials, args.tuned_on,
                                         args.evaluate_on, runs, seed=args.seed, quiet=args.quiet,
                                         figures=not args.no_plots)
            print((Path(args.out or "runs/fair") / "fair_comparison.md").read_text())
            return 0
        if args.observer is None:
            raise ConfigError("name an observer to tune (" + ", ".join(sorted(SPACES)) + ") or give --fair")
        with make_executor(args.jobs, args.dask) as executor:
            result, out = _tune_one(args, executor)
    except ConfigError as exc:
        print(f"mwmr tune: {exc}", file=sys.stderr)
        return 2
    print(f"\nobserver {result.observer}: {result.objective}")
    print("searched: " + "; ".join(describe(result.observer, args.tune_mpc)))
    if result.default_value is not None:
        print(f"starting gains: {result.default_value:.6g}   best of {result.trials} trials: {result.best_value:.6g} "
              f"({100 * (result.default_value - result.best_value) / result.default_value:.1f} % better)")
    print("best: " + ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
                               for k, v in result.best_params.items()))
    print(f"wall time {result.wall_time_s:.1f} s; study {result.study_path} (run again to continue)")
    print(f"written: {out}/observer_node.yaml" + (f", {out}/mpc_node.yaml" if args.tune_mpc else "")
          + (f", {out}/objective.png" if not args.no_plots else "") + f", {out}/summary.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
