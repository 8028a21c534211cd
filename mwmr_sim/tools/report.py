"""``mwmr report FILE``: metrics, CSV and figures from an MCAP log; offline observer re-runs.

The log's scenario (stored as MCAP metadata by ``mwmr sim``) supplies the
limits and sample time; logs without it (a real base) use ``--scenario``.
``--rerun-observer OBSERVER.yaml`` runs an observer over the logged odometry
and wheel speeds through the same core code as ``observer_node`` and
compares its estimate with the logged one.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from mwmr_control.observers import OBSERVERS, make_observer, observer_config
from mwmr_control.share import load_yaml_mapping
from mwmr_control.validation import ConfigError
from mwmr_sim.batch import RunLog
from mwmr_sim.log_decode import run_log_from_contents
from mwmr_sim.mcap_io import LogContents, LogError, open_log
from mwmr_sim.metrics import format_table, run_metrics, summarize, write_run_csv
from mwmr_sim.ros_yaml import parameters_for_node
from mwmr_sim.scenario import Scenario, load_scenario, scenario_from_mapping
from mwmr_sim.tuning import replay_observer


def scenario_of(contents: LogContents, fallback: str | None) -> tuple[Scenario, str, int]:
    """The run's scenario, controller and run index from the log's metadata (or ``fallback``)."""
    meta = contents.metadata.get("mwmr_run", {})
    run_index = int(meta.get("run_index", 1))
    controller = meta.get("controller", "avpsmo" if "/disturbance_estimate" in contents.channels else "mpc")
    if "scenario_yaml" in meta and fallback is None:
        source = yaml.safe_load(meta["scenario_yaml"])
        base_dir = Path(meta.get("scenario_dir", "."))
        scenario = scenario_from_mapping(source, run_index, base_dir=base_dir)
    else:
        scenario = load_scenario(fallback or "rectangle", run_index)
    return scenario, controller, run_index


def rerun_observer(log: RunLog, config_path: Path, scenario: Scenario) -> tuple[str, np.ndarray]:
    """Run the observer of ``config_path`` over a log; returns (name, estimates (N, 3)).

    The YAML is an ``observer_node`` parameter file (``/**:`` or
    ``observer_node:`` with ``ros__parameters: {observer: avpsmo, avpsmo: {...}}``)
    or a plain mapping ``{observer: avpsmo, avpsmo: {...}}``. The call order is the node's:
    pose ``z_k`` with the wheel command of the previous sample.
    """
    data = parameters_for_node(load_yaml_mapping(Path(config_path), "observer"), "observer_node")
    name = str(data.get("observer", "avpsmo"))
    if name not in OBSERVERS:
        raise ConfigError(f"observer = {name!r} is invalid: allowed {', '.join(OBSERVERS)}")
    observer = make_observer(name, scenario.robot, observer_config(name, data.get(name) or {}))
    return name, replay_observer(observer, scenario.robot, scenario.limits, log.time_s, log.pose, log.wheel_command)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mwmr report",
        description="Decode an MCAP log of the four-node system and write metrics.json, a CSV and figures "
                    "(the same as 'mwmr experiment'). Estimation errors need sim/disturbance in the log.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("file", type=Path, help="MCAP log (mwmr sim, mwmr record) or a rosbag2 folder recorded by "
                                                "`ros2 bag record -s mcap` (metadata.yaml and its split files)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: <file>_report)")
    parser.add_argument("--scenario", default=None,
                        help="scenario for limits and sample time when the log does not carry one")
    parser.add_argument("--rerun-observer", type=Path, default=None, metavar="OBSERVER.yaml",
                        help="run this observer configuration offline over the log and compare")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")
    return parser


def make_report(path: Path, out: Path, scenario_name: str | None = None, rerun: Path | None = None,
                plots: bool = True) -> dict[str, Any]:
    """Analyse one log; returns metrics.json's content."""
    contents = open_log(path)
    scenario, controller, run_index = scenario_of(contents, scenario_name)
    try:
        lockstep = contents.metadata.get("mwmr_run", {}).get("mode") == "lockstep"
        log = run_log_from_contents(contents, controller, scenario.name, run_index,
                                    reference=scenario.reference if lockstep else None,
                                    sample_time_s=scenario.sample_time_s)
    except ValueError as exc:
        raise LogError(f"{path}: {contents.describe()}; cannot analyse it: {exc}") from None
    out.mkdir(parents=True, exist_ok=True)
    metrics = run_metrics(log, scenario)
    write_run_csv(log, out / "csv" / f"{controller}_run{run_index:02d}.csv")
    result: dict[str, Any] = {
        "log": str(path),
        "log_state": contents.describe(),
        "log_complete": contents.complete,
        "scenario": scenario.name,
        "controllers": [controller],
        "runs": 1,
        "summary": summarize([metrics]),
        "per_run": [metrics],
        "message_counts": {t: sum(1 for m in contents.messages if m.topic == t) for t in sorted(contents.channels)},
    }
    logs = [log]
    if rerun is not None:
        name, estimates = rerun_observer(log, rerun, scenario)
        difference = np.abs(estimates - log.estimate)
        truth = "/sim/disturbance" in contents.channels
        result["rerun_observer"] = {
            "observer": name,
            "config": str(rerun),
            "max_abs_difference_to_logged_estimate": difference.max(axis=0).tolist(),
            "iae_disturbance_rerun": (np.sum(np.abs(log.disturbance - estimates), axis=0) *
                                      scenario.sample_time_s).tolist() if truth else None,
            "iae_disturbance_logged": metrics["iae_disturbance"] if truth else None,
        }
        rerun_log = RunLog(**{**log.__dict__, "controller": f"{name} (offline)", "estimate": estimates})
        logs.append(rerun_log)
        np.savetxt(out / "rerun_estimates.csv", np.column_stack([log.time_s, estimates]), delimiter=",",
                   header="t,fhat_x,fhat_y,fhat_w", comments="", fmt="%.10g")
    if plots:
        from mwmr_sim.plots import write_all_figures

        result["figures"] = [str(p) for p in write_all_figures(logs, [metrics], out / "figures", scenario.name,
                                                               scenario.robot, scenario.sample_time_s)]
    (out / "metrics.json").write_text(json.dumps(result, indent=2))
    return result


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = args.out or args.file.with_name(args.file.stem + "_report")
    try:
        result = make_report(args.file, out, args.scenario, args.rerun_observer, not args.no_plots)
    except LogError as exc:
        print(f"mwmr report: {exc}", file=sys.stderr)
        return 1
    except (ConfigError, ValueError, KeyError) as exc:
        print(f"mwmr report: cannot analyse {args.file}: {exc}", file=sys.stderr)
        return 1
    print(f"log:     {args.file} ({result['log_state']})")
    print(format_table(result["summary"]))
    if "rerun_observer" in result:
        r = result["rerun_observer"]
        print(f"offline {r['observer']}: max |estimate - logged| = {np.round(r['max_abs_difference_to_logged_estimate'], 9)}"
              + (f", IAE f re-run {np.round(r['iae_disturbance_rerun'], 4)} vs logged "
                 f"{np.round(r['iae_disturbance_logged'], 4)}" if r["iae_disturbance_rerun"] else ""))
    print(f"metrics: {out / 'metrics.json'}\nCSV:     {out / 'csv'}")
    if result.get("figures"):
        print(f"figures: {out / 'figures'}")
    if not result["log_complete"]:
        print(f"mwmr report: {args.file}: {result['log_state']}; the report covers the readable part",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
