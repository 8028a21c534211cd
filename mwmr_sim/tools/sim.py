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
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mwmr_control.share import resolve_scenario_path
from mwmr_control.validation import ConfigError
from mwmr_sim.batch import CONTROLLER_TO_OBSERVER
from mwmr_sim.ros_yaml import config_parameters, dump_parameters
from mwmr_sim.scenario import Scenario, load_scenario
from mwmr_control.scheduling import OFF_PATH_NICENESS, fifo_priority
from mwmr_sim.tools.processes import (
    Child,
    fifo_permitted,
    node_command,
    private_ros_env,
    scheduling_of,
    start_child,
    stop_children,
)

NODES = {
    "plant_node": "mwmr_sim.nodes.plant_node",
    "reference_node": "mwmr_control.nodes.reference_node",
    "observer_node": "mwmr_control.nodes.observer_node",
    "mpc_node": "mwmr_control.nodes.mpc_node",
}

def loop_endpoints(observer_wheel_input: str, command_interface: str = "wheels",
                   lockstep: bool = True) -> list[tuple[str, str, tuple[str, ...]]]:
    """(topic, publishing node, subscribing nodes) that must be discovered before the first step.

    The reference node reads the odometry only in lockstep (it publishes the horizon of each sample);
    in real time it runs on its own timer.
    """
    encoders = observer_wheel_input == "encoders"
    twist = command_interface == "twist"
    wheel_readers = (() if twist else ("plant_node",)) + (() if encoders else ("observer_node",))
    return [
        ("/odom", "plant_node", ("observer_node", "mpc_node") + (("reference_node",) if lockstep else ())),
        *([("/wheel_commands", "mpc_node", wheel_readers)] if wheel_readers else []),
        *([("/cmd_vel", "mpc_node", ("plant_node",))] if twist else []),
        *([("/joint_states", "plant_node", ("observer_node",))] if encoders else []),
        ("/reference/trajectory", "reference_node", ("mpc_node",)),
        ("/disturbance_estimate", "observer_node", ("mpc_node",)),
    ]


RECORDER_MODULE = "mwmr_sim.nodes.recorder_node"
DISCOVERY_TIMEOUT_S = 60.0
RECORDED = ["/odom", "/joint_states", "/wheel_commands", "/cmd_vel", "/reference/trajectory", "/reference/odom",
            "/disturbance_estimate", "/sim/disturbance", "/sim/ground_truth", "/mpc/torque", "/mpc/status",
            "/diagnostics", "/clock"]


def node_parameters(scenario: Scenario, scenario_path: Path, controller: str, lockstep: bool,
                    duration_s: float, recording: bool, command_interface: str = "wheels") -> dict[str, dict[str, Any]]:
    """The ``ros__parameters`` of each node for this run (the scenario's values, so it matches the batch run)."""
    observer = CONTROLLER_TO_OBSERVER[controller]
    robot = config_parameters(scenario.robot)
    # No use_sim_time for the controller's nodes, in lockstep too: they run on the samples' stamps, and a
    # /clock subscriber each would put three more deliveries on the plant's critical path every period
    # (only the recorder needs sim time, for its log times).
    observer_block = config_parameters(scenario.observers[observer])
    return {
        "plant_node": {"scenario": str(scenario_path), "run_index": scenario.run_index, "lockstep": lockstep,
                       "duration_s": float(duration_s), "expected_odom_subscribers": 4 if recording else 3,
                       "command_input": command_interface,
                       "plant": config_parameters(scenario.plant)},
        "reference_node": {"scenario": str(scenario_path), "sample_time_s": scenario.sample_time_s,
                           "lockstep": lockstep, "horizon_steps": max(10, scenario.mpc.prediction_horizon),
                           "start_subscribers": 2 if recording else 1},  # real time: the MPC (+ the recorder)
        "observer_node": {"observer": observer, "lockstep": lockstep, "robot": robot,
                          "wheel_input": "joint_states" if scenario.loop.observer_wheel_input == "encoders"
                          else "commands",
                          **({observer: observer_block} if observer_block else {})},
        "mpc_node": {"lockstep": lockstep, "use_estimate": controller != "mpc", "robot": robot,
                     "twist_output": "twist_stamped" if command_interface == "twist" else "none",
                     "mpc": config_parameters(scenario.mpc), "limits": config_parameters(scenario.limits)},
    }


def write_params(params: dict[str, dict[str, Any]], directory: Path) -> dict[str, Path]:
    """One ``<node>.yaml`` per node in ROS parameter-file form."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = {}
    for node, values in params.items():
        path = directory / f"{node}.yaml"
        path.write_text(dump_parameters(values, f"{node}: generated by mwmr sim from the scenario"))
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
    parser.add_argument("--command-interface", choices=("wheels", "twist"), default="wheels",
                        help="how the MPC drives the simulated base: wheel speeds (JointState on wheel_commands) or a "
                             "body twist (TwistStamped on cmd_vel, as mecanum_drive_controller takes)")
    parser.add_argument("--realtime", action="store_true",
                        help="real-time mode: the plant steps on a wall timer instead of waiting for commands; the "
                             "observer and the recorder run at nice "
                             f"{max(OFF_PATH_NICENESS.values())} (off the odometry -> command path)")
    parser.add_argument("--rt-priority", type=int, default=None, metavar="PRIO",
                        help="with --realtime: run the nodes under SCHED_FIFO at PRIO (1-98), the observer and the "
                             "recorder 10 lower (they are off the odometry -> command path), as a real base's "
                             "control nodes often run (chrt -f); needs root, CAP_SYS_NICE or an rtprio limit")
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

        from rclpy.signals import SignalHandlerOptions

        # Keep Python's Ctrl-C (KeyboardInterrupt): this tool stops its children itself.
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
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

    def missing_endpoints(self, loop: list[tuple[str, str, tuple[str, ...]]], recording: bool) -> list[str]:
        """Loop endpoints not discovered yet (node names), as readable strings."""
        missing = []
        for topic, publisher, subscribers in loop:
            pubs = {i.node_name for i in self.node.get_publishers_info_by_topic(topic)}
            subs = {i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)}
            if publisher not in pubs:
                missing.append(f"{topic} publisher {publisher}")
            for s in subscribers:
                if s not in subs:
                    missing.append(f"{topic} subscriber {s}")
        if recording:  # every recorded topic that has a publisher (cmd_vel only in the twist path, ...)
            for topic in RECORDED:
                if not self.node.get_publishers_info_by_topic(topic):
                    continue
                if "recorder_node" not in {i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)}:
                    missing.append(f"{topic} subscriber recorder_node")
        return missing

    def send_start(self) -> None:
        self.start_pub.publish(self.empty())

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()


class SimFailure(Exception):
    """The run cannot go on; ``code`` is the tool's exit code and the message says why."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


@dataclass
class SimPlan:
    """Everything a run needs, decided before any process starts."""

    scenario: Scenario
    scenario_path: Path
    controller: str
    lockstep: bool
    duration_s: float
    out: Path
    record: Path
    param_files: dict[str, list[Path]]
    env: dict[str, str]
    command_interface: str = "wheels"
    fifo_priorities: dict[str, int] | None = None  # SCHED_FIFO priority per node (--rt-priority), or None

    @property
    def niceness(self) -> dict[str, int]:
        """Nice value per node: real time under the normal scheduler, the nodes off the command's path yield."""
        return {} if self.lockstep or self.fifo_priorities else dict(OFF_PATH_NICENESS)


@dataclass
class SimTimes:
    """Wall times of a run [s]."""

    startup_s: float
    run_s: float


def prepare(args: argparse.Namespace) -> SimPlan:
    """Check the arguments, write the parameter files and the recorder's metadata; start nothing."""
    scenario_path = resolve_scenario_path(args.scenario)
    if args.controller not in CONTROLLER_TO_OBSERVER:
        raise ConfigError(f"--controller {args.controller!r} is invalid: allowed {', '.join(CONTROLLER_TO_OBSERVER)}")
    scenario = load_scenario(scenario_path, args.run_index)
    duration = args.duration if args.duration is not None else scenario.duration_s
    if duration <= 0:
        raise ConfigError(f"--duration {duration} is invalid: allowed > 0")
    lockstep = not args.realtime
    fifo = None
    if args.rt_priority is not None:
        fifo = fifo_priorities(args.rt_priority)
        if lockstep:
            raise ConfigError(f"--rt-priority {args.rt_priority} is invalid without --realtime: lockstep runs as fast "
                              "as it can, and five busy SCHED_FIFO processes would starve the machine")
        refused = fifo_permitted(args.rt_priority)
        if refused is not None:
            raise ConfigError(f"--rt-priority {args.rt_priority}: SCHED_FIFO not permitted for this user ({refused}); "
                              "run as root, give the user CAP_SYS_NICE, or an rtprio limit of at least "
                              f"{args.rt_priority} (ulimit -r; /etc/security/limits.conf)")
    out: Path = args.out
    record: Path = args.record or out / "run.mcap"
    if record.exists():
        if not args.overwrite:
            raise ConfigError(f"--record {record} exists: choose another file or pass --overwrite")
        record.unlink()
    for stale in ("logs", "params", "report"):
        shutil.rmtree(out / stale, ignore_errors=True)
    params = node_parameters(scenario, scenario_path, args.controller, lockstep, duration, recording=True,
                             command_interface=args.command_interface)
    params["plant_node"]["wait_for_start_signal"] = True
    generated = write_params(params, out / "params")
    metadata = {"mwmr_run": {"scenario_name": scenario.name, "scenario_file": str(scenario_path),
                             "scenario_dir": str(scenario_path.parent),
                             "scenario_yaml": scenario_path.read_text(), "run_index": scenario.run_index,
                             "controller": args.controller, "mode": "lockstep" if lockstep else "realtime",
                             "duration_s": duration},
                "mwmr_parameters": {node: path.read_text() for node, path in generated.items()}}
    recorder_file = out / "params" / "recorder_node.yaml"
    recorder_file.write_text(dump_parameters({"output": str(record), "topics": RECORDED, "use_sim_time": lockstep,
                                              "metadata_json": json.dumps(metadata)}))
    param_files = {node: [path] for node, path in generated.items()}
    param_files["recorder_node"] = [recorder_file]
    if args.params_dir is not None:  # the user's files apply after the scenario's
        for node in NODES:
            candidate = args.params_dir / f"{node}.yaml"
            if candidate.exists():
                param_files[node].append(candidate)
    return SimPlan(scenario, scenario_path, args.controller, lockstep, duration, out, record, param_files,
                   private_ros_env(args.domain_id), args.command_interface, fifo)


def fifo_priorities(priority: int) -> dict[str, int]:
    """SCHED_FIFO priority of each node under ``--rt-priority priority`` (:mod:`mwmr_control.scheduling`)."""
    return {node: fifo_priority(node, priority) for node in ("recorder_node", *NODES)}


def launch(plan: SimPlan) -> list[Child]:
    """Start the recorder and the four nodes, each its own process with its log file."""
    log_dir = plan.out / "logs"
    modules = {"recorder_node": RECORDER_MODULE, **NODES}
    fifo = plan.fifo_priorities or {}
    children: list[Child] = []
    for node, module in modules.items():
        try:
            children.append(start_child(node, node_command(module, plan.param_files[node]), plan.env, log_dir,
                                        fifo.get(node), plan.niceness.get(node, 0)))
        except (OSError, subprocess.SubprocessError) as exc:  # e.g. SCHED_FIFO refused in the child
            stop_children(children)
            raise SimFailure(1, f"could not start {node}: {exc}") from exc
    return children


def wait_for_discovery(monitor: "_Monitor", children: list[Child], plan: SimPlan,
                       timeout_s: float = DISCOVERY_TIMEOUT_S) -> None:
    """Return once every endpoint of the loop (and the recorder) is discovered; raise if a node dies first."""
    deadline = time.monotonic() + timeout_s
    while True:
        monitor.spin_once(0.05)
        _raise_if_dead(children)
        missing = monitor.missing_endpoints(loop_endpoints(plan.scenario.loop.observer_wheel_input,
                                                           plan.command_interface, plan.lockstep), recording=True)
        if not missing:
            return
        if time.monotonic() > deadline:
            raise SimFailure(1, f"discovery incomplete after {timeout_s:.0f} s; missing: {', '.join(missing)}")


def supervise(monitor: "_Monitor", children: list[Child], plan: SimPlan, timeout_s: float, quiet: bool) -> None:
    """Show progress until the plant ends the run; raise when a node dies or the wall-time budget is spent."""
    started = time.monotonic()
    progress = None if quiet else _progress(plan.duration_s)
    plant = next(c for c in children if c.name == "plant_node")
    shown = 0.0
    while plant.alive():
        # Poll gently: the monitor must not compete with the nodes for the CPU. The
        # /clock subscription keeps only the newest sample (depth 1, best effort).
        # Waiting on the plant (not sleeping) ends the run the moment it exits, so the run time
        # and the real-time factor are not rounded up to the polling period.
        try:
            plant.process.wait(timeout=0.2)
        except subprocess.TimeoutExpired:
            pass
        monitor.spin_once(0.0)
        now = monitor.sim_time_s if plan.lockstep else time.monotonic() - started
        if progress is not None and now > shown:
            progress.update(min(now, plan.duration_s) - shown)
            shown = min(now, plan.duration_s)
        _raise_if_dead([c for c in children if c is not plant])
        if time.monotonic() - started > timeout_s:
            raise SimFailure(1, f"timeout after {timeout_s:.0f} s wall time")
    if progress is not None:
        progress.update(max(0.0, plan.duration_s - shown))
        progress.close()
    if plant.process.returncode != 0:
        _raise_if_dead([plant])


def report(plan: SimPlan, times: SimTimes, plots: bool) -> dict[str, Any]:
    """metrics.json, CSV and figures from the recorded log, plus the run's wall times."""
    from mwmr_sim.tools.report import make_report

    result = make_report(plan.record, plan.out / "report", None, None, plots=plots)
    result["wall_time_s"] = times.startup_s + times.run_s
    result["run_wall_time_s"] = times.run_s
    result["startup_wall_time_s"] = times.startup_s
    result["real_time_factor"] = plan.duration_s / times.run_s if times.run_s > 0 else None
    (plan.out / "metrics.json").write_text(json.dumps(result, indent=2))
    return result


def run_sim(args: argparse.Namespace) -> tuple[int, dict[str, Any] | None]:
    """Prepare, launch, wait for discovery, supervise, report; returns (exit code, report)."""
    plan = prepare(args)
    os.environ.update(plan.env)  # the monitor node joins the same private domain
    monitor = _Monitor()
    children: list[Child] = []
    started = time.monotonic()
    try:
        children = launch(plan)
        print(f"[mwmr sim] {plan.scenario.name} run {plan.scenario.run_index}, controller {plan.controller}, "
              f"{'lockstep' if plan.lockstep else 'real-time'}, {plan.duration_s:.1f} s simulated; ROS_DOMAIN_ID="
              f"{plan.env['ROS_DOMAIN_ID']} (localhost only); logs in {plan.out / 'logs'}", flush=True)
        if not plan.lockstep:  # read back from the processes, not restated from the plan
            print("[mwmr sim] scheduling: " + ", ".join(f"{c.name} {scheduling_of(c.process.pid)}" for c in children),
                  flush=True)
        wait_for_discovery(monitor, children, plan)
        monitor.send_start()
        run_started = time.monotonic()
        supervise(monitor, children, plan, args.timeout, args.quiet)
        times = SimTimes(startup_s=run_started - started, run_s=time.monotonic() - run_started)
    except SimFailure as failure:
        print(f"[mwmr sim] {failure}", file=sys.stderr)
        return failure.code, None
    except KeyboardInterrupt:
        print("\n[mwmr sim] interrupted: stopping the nodes", file=sys.stderr)
        return 130, None
    finally:
        stop_children(children)
        monitor.close()
    return 0, report(plan, times, plots=not args.no_plots)


def _raise_if_dead(children: list[Child]) -> None:
    for child in children:
        code = child.process.poll()
        if code is not None:
            raise SimFailure(int(code) if code and code > 0 else 1,
                             f"{child.name} exited with code {code}; stopping the others. Last lines of its log:\n"
                             f"{child.tail()}")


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

    print(f"\n[mwmr sim] done: {report['startup_wall_time_s']:.1f} s start-up and discovery, "
          f"{report['run_wall_time_s']:.2f} s run: real-time factor {report['real_time_factor']:.1f}x")
    print(format_table(report["summary"]))
    out = args.out
    print(f"\nlog:     {args.record or out / 'run.mcap'}\nmetrics: {out / 'metrics.json'}\n"
          f"CSV:     {out / 'report' / 'csv'}\nfigures: {out / 'report' / 'figures'}\nnode logs: {out / 'logs'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
