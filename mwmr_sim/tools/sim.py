"""``mwmr sim``: the four ROS 2 nodes as separate processes on one scenario, recorded to MCAP.

Starts ``plant_node``, ``reference_node``, ``observer_node``, ``mpc_node``
and ``recorder_node`` with parameter files generated from the scenario (so
the run matches ``mwmr experiment``) plus the user's ``--params-dir`` files,
in a private ROS domain restricted to localhost. It waits for every
publisher/subscriber pair of the loop to be discovered, starts the plant,
shows progress, stops every child when the run ends, on Ctrl-C or when a
node dies (non-zero exit naming it), and finally writes the same
``metrics.json``, CSV and figures as ``mwmr experiment`` from the log.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from mwmr_control.observers import CONTROLLER_TO_OBSERVER
from mwmr_control.validation import ConfigError
from mwmr_sim.scenario import Scenario, load_scenario, resolve_scenario_path
from mwmr_sim.tools.processes import Child, node_command, private_ros_env, start_child, stop_children

NODES = {
    "plant_node": "mwmr_sim.nodes.plant_node",
    "reference_node": "mwmr_control.nodes.reference_node",
    "observer_node": "mwmr_control.nodes.observer_node",
    "mpc_node": "mwmr_control.nodes.mpc_node",
}

#: (topic, publishing node, subscribing nodes) that must be discovered before the first step.
LOOP = [
    ("/odom", "plant_node", ("observer_node", "mpc_node")),
    ("/wheel_commands", "mpc_node", ("plant_node", "observer_node")),
    ("/reference/trajectory", "reference_node", ("mpc_node",)),
    ("/disturbance_estimate", "observer_node", ("mpc_node",)),
    ("/clock", "plant_node", ("reference_node",)),
]
RECORDED = ["/odom", "/wheel_commands", "/reference/trajectory", "/reference/odom", "/disturbance_estimate",
            "/sim/disturbance", "/mpc/torque", "/diagnostics", "/clock"]


def _dataclass_params(config: Any) -> dict[str, Any]:
    out = {}
    for key, value in config.__dict__.items():
        if value is None:
            continue
        out[key] = [float(v) for v in value] if isinstance(value, tuple) else value
    return out


def node_parameters(scenario: Scenario, scenario_path: Path, controller: str, lockstep: bool,
                    duration_s: float, recording: bool) -> dict[str, dict[str, Any]]:
    """The ``ros__parameters`` of each node for this run."""
    observer = CONTROLLER_TO_OBSERVER[controller]
    robot = _dataclass_params(scenario.robot)
    common = {"use_sim_time": lockstep}
    return {
        "plant_node": {**{"scenario": str(scenario_path), "run_index": scenario.run_index, "lockstep": lockstep,
                          "duration_s": float(duration_s),
                          "expected_odom_subscribers": 3 if recording else 2,
                          "plant": _dataclass_params(scenario.plant)}},
        "reference_node": {**common, "scenario": str(scenario_path), "run_index": scenario.run_index,
                           "sample_time_s": scenario.sample_time_s, "lockstep": lockstep,
                           "horizon_steps": max(10, scenario.mpc.prediction_horizon)},
        "observer_node": {**common, "observer": observer, "lockstep": lockstep, "robot": robot,
                          **({observer: _dataclass_params(scenario.observers[observer])}
                             if scenario.observers[observer].__dict__ else {})},
        "mpc_node": {**common, "lockstep": lockstep, "use_estimate": controller != "mpc", "robot": robot,
                     "mpc": _dataclass_params(scenario.mpc), "limits": _dataclass_params(scenario.limits)},
    }


def write_params(params: dict[str, dict[str, Any]], directory: Path) -> dict[str, Path]:
    """One ``<node>.yaml`` per node in ROS parameter-file form."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = {}
    for node, values in params.items():
        path = directory / f"{node}.yaml"
        path.write_text(yaml.safe_dump({node: {"ros__parameters": values}}, sort_keys=False))
        paths[node] = path
    return paths


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mwmr sim",
        description=__doc__.split("\n\n")[1].replace("\n", " "),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--scenario", default="rectangle", help="scenario name (rectangle, s_shape) or YAML path")
    parser.add_argument("--controller", default="avpsmo",
                        help="mpc (plain), avpsmo, dpsmo, smdo, atsmdo or neso")
    parser.add_argument("--run-index", type=int, default=1, help="Monte Carlo run n_e of the scenario")
    parser.add_argument("--duration", type=float, default=None, help="simulated time [s] (default: scenario's)")
    parser.add_argument("--params-dir", type=Path, default=None,
                        help="folder with <node>.yaml parameter files applied after the scenario's")
    parser.add_argument("--realtime", action="store_true",
                        help="real-time mode: the plant steps on a wall timer instead of waiting for commands")
    parser.add_argument("--out", type=Path, default=Path("runs/sim"), help="output folder (logs, params, report)")
    parser.add_argument("--record", type=Path, default=None, help="MCAP file (default: <out>/run.mcap)")
    parser.add_argument("--overwrite", action="store_true", help="delete an existing --record file first")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: a private one)")
    parser.add_argument("--timeout", type=float, default=600.0, help="give up after this wall time [s]")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


class _Monitor:
    """The tool's own node: discovery checks, the start signal, progress."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from mwmr_control.nodes.conversions import contract_qos
        from std_msgs.msg import Empty

        rclpy.init(args=[])
        self.rclpy = rclpy
        self.node = rclpy.create_node("mwmr_sim_monitor")
        self.start_pub = self.node.create_publisher(Empty, "/sim/start", contract_qos(True))
        self.empty = Empty
        self.sim_time_s = 0.0
        self.node.create_subscription(
            Clock, "/clock", self._on_clock, QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))

    def _on_clock(self, msg: Any) -> None:
        self.sim_time_s = msg.clock.sec + msg.clock.nanosec * 1e-9

    def spin_once(self, timeout_s: float = 0.05) -> None:
        self.rclpy.spin_once(self.node, timeout_sec=timeout_s)

    def missing_endpoints(self, recording: bool) -> list[str]:
        """Loop endpoints not discovered yet (node names), as readable strings."""
        missing = []
        for topic, publisher, subscribers in LOOP:
            pubs = {i.node_name for i in self.node.get_publishers_info_by_topic(topic)}
            subs = {i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)}
            if publisher not in pubs:
                missing.append(f"{topic} publisher {publisher}")
            for s in subscribers:
                if s not in subs:
                    missing.append(f"{topic} subscriber {s}")
        if recording:
            for topic in RECORDED:
                if "recorder_node" not in {i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)}:
                    missing.append(f"{topic} subscriber recorder_node")
        return missing

    def send_start(self) -> None:
        self.start_pub.publish(self.empty())

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def run_sim(args: argparse.Namespace) -> tuple[int, dict[str, Any] | None]:
    """Run the simulation; returns (exit code, report)."""
    scenario_path = resolve_scenario_path(args.scenario)
    if args.controller not in CONTROLLER_TO_OBSERVER:
        raise ConfigError(f"--controller {args.controller!r} is invalid: allowed {', '.join(CONTROLLER_TO_OBSERVER)}")
    scenario = load_scenario(scenario_path, args.run_index)
    duration = args.duration if args.duration is not None else scenario.duration_s
    if duration <= 0:
        raise ConfigError(f"--duration {duration} is invalid: allowed > 0")
    lockstep = not args.realtime
    out: Path = args.out
    record: Path = args.record or out / "run.mcap"
    if record.exists():
        if not args.overwrite:
            raise ConfigError(f"--record {record} exists: choose another file or pass --overwrite")
        record.unlink()
    for stale in ("logs", "params", "report"):
        shutil.rmtree(out / stale, ignore_errors=True)
    params = node_parameters(scenario, scenario_path, args.controller, lockstep, duration, recording=True)
    params["plant_node"]["wait_for_start_signal"] = True
    param_files = write_params(params, out / "params")
    env = private_ros_env(args.domain_id)
    os.environ.update(env)  # the monitor node below joins the same private domain
    metadata = {"mwmr_run": {"scenario_name": scenario.name, "scenario_file": str(scenario_path),
                             "scenario_dir": str(scenario_path.parent),
                             "scenario_yaml": scenario_path.read_text(), "run_index": scenario.run_index,
                             "controller": args.controller, "mode": "lockstep" if lockstep else "realtime",
                             "duration_s": duration},
                "mwmr_parameters": {node: path.read_text() for node, path in param_files.items()}}
    user_files: dict[str, list[Path]] = {n: [] for n in NODES}
    if args.params_dir is not None:
        for node in NODES:
            candidate = args.params_dir / f"{node}.yaml"
            if candidate.exists():
                user_files[node].append(candidate)
    log_dir = out / "logs"
    children: list[Child] = []
    monitor = _Monitor()
    started = time.monotonic()
    code = 0
    try:
        recorder_params = {"recorder_node": {"ros__parameters": {
            "output": str(record), "topics": RECORDED, "use_sim_time": lockstep,
            "metadata_json": json.dumps(metadata)}}}
        rec_file = out / "params" / "recorder_node.yaml"
        rec_file.write_text(yaml.safe_dump(recorder_params, sort_keys=False))
        children.append(start_child("recorder_node", node_command("mwmr_sim.nodes.recorder_node", [rec_file]),
                                    env, log_dir))
        for node, module in NODES.items():
            children.append(start_child(node, node_command(module, [param_files[node], *user_files[node]]),
                                        env, log_dir))
        print(f"[mwmr sim] {scenario.name} run {scenario.run_index}, controller {args.controller}, "
              f"{'lockstep' if lockstep else 'real-time'}, {duration:.1f} s simulated; ROS_DOMAIN_ID="
              f"{env['ROS_DOMAIN_ID']} (localhost only); logs in {log_dir}", flush=True)
        # Explicit discovery wait (graph endpoints by node name).
        while True:
            monitor.spin_once(0.05)
            dead = [c for c in children if not c.alive()]
            if dead:
                return _died(dead[0], children), None
            missing = monitor.missing_endpoints(recording=True)
            if not missing:
                break
            if time.monotonic() - started > 60.0:
                print(f"[mwmr sim] discovery incomplete after 60 s; missing: {', '.join(missing)}", file=sys.stderr)
                return 1, None
        monitor.send_start()
        progress = None if args.quiet else _progress(duration)
        plant = next(c for c in children if c.name == "plant_node")
        last = 0.0
        while plant.alive():
            monitor.spin_once(0.05)
            now = monitor.sim_time_s if lockstep else time.monotonic() - started
            if progress is not None and now > last:
                progress.update(min(now, duration) - last)
                last = min(now, duration)
            others_dead = [c for c in children if c is not plant and not c.alive()]
            if others_dead:
                return _died(others_dead[0], children), None
            if time.monotonic() - started > args.timeout:
                print(f"[mwmr sim] timeout after {args.timeout:.0f} s wall time", file=sys.stderr)
                return 1, None
        if progress is not None:
            progress.update(max(0.0, duration - last))
            progress.close()
        if plant.process.returncode != 0:
            return _died(plant, children), None
        wall = time.monotonic() - started
    except KeyboardInterrupt:
        print("\n[mwmr sim] interrupted: stopping the nodes", file=sys.stderr)
        code = 130
        return code, None
    finally:
        stop_children(children)
        monitor.close()
    from mwmr_sim.tools.report import make_report

    report = make_report(record, out / "report", None, None, plots=not args.no_plots)
    report["wall_time_s"] = wall
    report["real_time_factor"] = duration / wall if wall > 0 else None
    (out / "metrics.json").write_text(json.dumps(report, indent=2))
    return 0, report


def _died(child: Child, children: list[Child]) -> int:
    code = child.process.poll()
    print(f"[mwmr sim] {child.name} exited with code {code}; stopping the others. Last lines of its log:\n"
          f"{child.tail()}", file=sys.stderr)
    return 1 if not code else int(code) if code > 0 else 1


def _progress(duration: float) -> Any:
    from tqdm import tqdm

    return tqdm(total=duration, unit="sim s", desc="simulating", file=sys.stderr, dynamic_ncols=True,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import rclpy  # noqa: F401 - PyPI ROS wheels re-execute the process once on import: do it before any work
    try:
        code, report = run_sim(args)
    except ConfigError as exc:
        print(f"mwmr sim: {exc}", file=sys.stderr)
        return 2
    if code != 0 or report is None:
        return code or 1
    from mwmr_sim.metrics import format_table

    print(f"\n[mwmr sim] done: wall time {report['wall_time_s']:.1f} s, real-time factor "
          f"{report['real_time_factor']:.1f}x")
    print(format_table(report["summary"]))
    out = args.out
    print(f"\nlog:     {args.record or out / 'run.mcap'}\nmetrics: {out / 'metrics.json'}\n"
          f"CSV:     {out / 'report' / 'csv'}\nfigures: {out / 'report' / 'figures'}\nnode logs: {out / 'logs'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
