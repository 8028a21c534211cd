"""Benchmark: real-time latency of the control loop against a bare rclpy floor. Prints figures; asserts nothing.

In ONE run, with all five nodes (plant, reference, observer, mpc, recorder) running in
real-time mode (``-p lockstep:=false``, default topics) the whole time:

(a) the floor: a bare rclpy echo process (Odometry in -> JointState out, no computation,
    SingleThreadedExecutor, QoS reliable / volatile / depth 20, as the project) in its own
    ROS domain; this process publishes Odometry at 10 Hz stamped with ``time.time_ns()`` and
    measures publish -> answer (two hops). It publishes half a period after the plant's
    odometry, in the quiet half of the 10 Hz cycle: in phase with the plant it would queue
    behind the five nodes' burst (measured: 3.2 ms instead of 1.6 ms) and not be a floor;
(b) the project: receive time of ``/wheel_commands`` minus its stamp (the odometry stamp,
    system time) -- plant -> mpc -> this probe, also two hops.

The two are measured in alternating blocks (floor, pipeline, floor, ...), so both see the
same machine load; samples are kept only if stamped inside their block. Prints median,
p99, the targets (median <= floor median + 1 ms, p99 <= 2 x floor p99 + 1 ms), each
process's CPU share, the time from launch to the first wheel command, and the load average.

``--lockstep`` also runs ``mwmr sim`` on the 160 s rectangle and prints its real-time factor
(run time as ``mwmr sim`` reports it; target >= 40x) and its start-up (target <= 2 s).

Usage: ``.venv/bin/python benchmarks/bench_latency.py [--blocks 4] [--block-s 12] [--lockstep] [--stages]
[--rt-priority 20]``

``--rt-priority P`` measures the floor and the pipeline under SCHED_FIFO as ``mwmr sim --realtime
--rt-priority P`` runs the nodes (the observer and the recorder 10 lower).

The nodes run as they ship and as ``mwmr sim --realtime`` starts them: rclpy's EventsExecutor
(``MWMR_EXECUTOR=single`` for the SingleThreadedExecutor), the observer and the recorder at nice 19
(``mwmr_control.scheduling.OFF_PATH_NICENESS``; ``--nice observer_node=0`` to compare), the shipped
Fast DDS profile. The floor echo is bare rclpy (SingleThreadedExecutor).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# As mwmr sim --realtime starts the nodes ({} when measuring a version of the package from before the policy).
OFF_PATH_NICENESS = getattr(importlib.import_module("mwmr_control.scheduling"), "OFF_PATH_NICENESS", {})
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
JOINTS = ["front_left_wheel_joint", "front_right_wheel_joint", "rear_left_wheel_joint", "rear_right_wheel_joint"]
MODULES = {
    "plant_node": "mwmr_sim.nodes.plant_node",
    "reference_node": "mwmr_control.nodes.reference_node",
    "observer_node": "mwmr_control.nodes.observer_node",
    "mpc_node": "mwmr_control.nodes.mpc_node",
    "recorder_node": "mwmr_sim.nodes.recorder_node",
}


def qos():
    """The project's real-time QoS (the floor uses the same)."""
    from mwmr_control.nodes.conversions import contract_qos

    return contract_qos(False)


def echo_main() -> int:
    """The floor's echo process: answer each Odometry with a JointState carrying its stamp."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("latency_echo")
    pub = node.create_publisher(JointState, "latency/answer", qos())

    def on_odom(msg: Odometry) -> None:
        out = JointState()
        out.header.stamp = msg.header.stamp
        out.name = JOINTS
        out.velocity = [0.0, 0.0, 0.0, 0.0]
        pub.publish(out)

    node.create_subscription(Odometry, "latency/odom", on_odom, qos())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _lower_priority(step: int):
    """preexec_fn lowering a child's priority by ``step``: nice under SCHED_OTHER, RT priority under SCHED_FIFO."""
    if not step:
        return None

    def apply() -> None:
        if os.sched_getscheduler(0) == os.SCHED_FIFO:
            prio = os.sched_getparam(0).sched_priority
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(max(1, prio - step)))
        else:
            os.nice(step)
    return apply


def cpu_seconds(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def percentile(values: list[float], q: float) -> float:
    """Linear-interpolated percentile (numpy's default), without numpy."""
    s = sorted(values)
    if not s:
        return float("nan")
    pos = (len(s) - 1) * q / 100.0
    lo = int(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def stop(processes: dict[str, subprocess.Popen]) -> None:
    for sig, wait in ((signal.SIGINT, 10.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
        live = [p for p in processes.values() if p.poll() is None]
        if not live:
            return
        for p in live:
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and any(p.poll() is None for p in live):
            time.sleep(0.05)


def measure(blocks: int, block_s: float, domain: int, echo_domain: int, log_dir: Path,
            modules: dict[str, str] = MODULES, nice: dict[str, int] | None = None, stages: bool = False,
            recorder_niceness: int = 0) -> dict:
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    try:
        from mwmr_control.share import dds_profile_env
    except ImportError:  # measuring a version of the package from before the profile (PYTHONPATH=old checkout)
        def dds_profile_env(env: dict[str, str]) -> dict[str, str]:
            return env

    # As mwmr sim: the shipped Fast DDS discovery-timing profile, localhost only (the probes here too).
    os.environ.update(dds_profile_env(dict(os.environ)))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    echo_env = dict(env, ROS_DOMAIN_ID=str(echo_domain))
    processes: dict[str, subprocess.Popen] = {}
    logs = []
    launched = time.monotonic()
    launched_ns = time.time_ns()
    try:
        for name, module in modules.items():
            args = [sys.executable, "-m", module, "--ros-args", "-p", "lockstep:=false"]
            if name == "recorder_node":
                args = [sys.executable, "-m", module, "--ros-args", "-p", f"output:={log_dir / 'bench.mcap'}"]
                if recorder_niceness:  # the recorder's own parameter (mwmr sim sets the nice value at the start)
                    args += ["-p", f"niceness:={recorder_niceness}"]
            log = open(log_dir / f"{name}.log", "w")
            logs.append(log)
            processes[name] = subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT,
                                               stdin=subprocess.DEVNULL,
                                               preexec_fn=_lower_priority((nice or {}).get(name, 0)))
        log = open(log_dir / "echo.log", "w")
        logs.append(log)
        processes["floor_echo"] = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--echo"],
                                                   env=echo_env, stdout=log, stderr=subprocess.STDOUT,
                                                   stdin=subprocess.DEVNULL)

        # Pipeline probe: a subscriber to /wheel_commands in the nodes' domain.
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain)
        node = rclpy.create_node("latency_probe", context=ctx, start_parameter_services=False)
        pipe_exec = SingleThreadedExecutor(context=ctx)
        pipe_exec.add_node(node)
        pipeline: list[tuple[int, int, float]] = []  # (stamp ns, receive ns, latency ms)
        first_command = []
        last_stamp = [0]  # newest odometry stamp answered (kept across blocks: the plant's 10 Hz phase)

        def on_command(msg: JointState) -> None:
            now = time.time_ns()
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if not first_command:
                first_command.append(time.monotonic() - launched)
            last_stamp[0] = stamp
            pipeline.append((stamp, now, (now - stamp) / 1e6))

        node.create_subscription(JointState, "wheel_commands", on_command, qos())
        odom_seen: dict[int, int] = {}  # stamp -> receive ns at the probe (--stages)
        step_ms: dict[int, float] = {}  # stamp -> the MPC's own step time from mpc/status (--stages)
        if stages:
            from diagnostic_msgs.msg import DiagnosticArray

            def on_odom(msg: Odometry) -> None:
                odom_seen[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = time.time_ns()

            def on_status(msg: DiagnosticArray) -> None:
                for status in msg.status:
                    values = {kv.key: kv.value for kv in status.values}
                    if "step_time_ms" in values and "stamp_ns" in values:
                        step_ms[int(values["stamp_ns"])] = float(values["step_time_ms"])

            node.create_subscription(Odometry, "odom", on_odom, qos())
            node.create_subscription(DiagnosticArray, "mpc/status", on_status, qos())

        # Floor probe: publisher + answer subscriber in the echo's domain.
        ectx = rclpy.Context()
        rclpy.init(context=ectx, domain_id=echo_domain)
        enode = rclpy.create_node("latency_floor_probe", context=ectx, start_parameter_services=False)
        floor_exec = SingleThreadedExecutor(context=ectx)
        floor_exec.add_node(enode)
        floor: list[tuple[int, int, float]] = []
        odom_pub = enode.create_publisher(Odometry, "latency/odom", qos())
        odom = Odometry()
        odom.header.frame_id = "odom"
        odom.child_frame_id = "base_link"

        def on_answer(msg: JointState) -> None:
            now = time.time_ns()
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            floor.append((stamp, now, (now - stamp) / 1e6))

        def tick() -> None:
            ns = time.time_ns()
            odom.header.stamp.sec, odom.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            odom_pub.publish(odom)

        enode.create_subscription(JointState, "latency/answer", on_answer, qos())

        def spin_floor(seconds: float) -> None:
            """Publish at 10 Hz, half a period after the pipeline's odometry (its quiet half), and spin.

            A floor probe in phase with the plant's tick would queue behind the five nodes' burst and
            measure the pipeline's load instead of the bare hop cost.
            """
            period = 100_000_000
            ref = last_stamp[0] or time.time_ns()
            due = ref + period // 2
            now = time.time_ns()
            due += ((now - due) // period + 1) * period
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                wait = (due - time.time_ns()) / 1e9
                if wait <= 0:
                    tick()
                    due += period
                    continue
                floor_exec.spin_once(timeout_sec=min(wait, 0.05))

        # Warm-up: the pipeline answers (reference + estimate flowing) and the echo answers.
        deadline = time.monotonic() + 60.0
        while (len(pipeline) < 30 or len(floor) < 10) and time.monotonic() < deadline:
            dead = [n for n, p in processes.items() if p.poll() is not None]
            if dead:
                raise RuntimeError(f"{dead[0]} exited with {processes[dead[0]].returncode}; see {log_dir}")
            if len(pipeline) < 30:
                pipe_exec.spin_once(timeout_sec=0.05)
            else:
                spin_floor(0.5)
                pipe_exec.spin_once(timeout_sec=0.0)
        if len(pipeline) < 30 or len(floor) < 10:
            raise RuntimeError(f"no steady answers after 60 s (pipeline {len(pipeline)}, floor {len(floor)}); "
                               f"see {log_dir}")
        warm_s = time.monotonic() - launched
        pipeline.clear()
        floor.clear()

        load_before = os.getloadavg()
        cpu = {n: 0.0 for n in processes}
        windows = {"floor": [], "pipeline": []}
        spent = {"floor": 0.0, "pipeline": 0.0}
        for b in range(2 * blocks):
            kind = "floor" if b % 2 == 0 else "pipeline"
            executor = floor_exec if kind == "floor" else pipe_exec
            # Drain what queued while the other block ran, then keep samples stamped in the window.
            executor.spin_once(timeout_sec=0.0)
            start_ns = time.time_ns() + 200_000_000
            start_cpu = {n: cpu_seconds(p.pid) for n, p in processes.items()}
            t0 = time.monotonic()
            if kind == "floor":
                spin_floor(block_s)
            while time.monotonic() - t0 < block_s:
                executor.spin_once(timeout_sec=0.05)
            end_ns = time.time_ns()
            dt = time.monotonic() - t0
            spent[kind] += dt
            if kind == "pipeline":
                for n, p in processes.items():
                    cpu[n] += cpu_seconds(p.pid) - start_cpu[n]
            windows[kind].append((start_ns, end_ns))
        load_after = os.getloadavg()

        # Kept: stamped and received inside one of its blocks (an answer that arrived while the
        # other block was being spun would show the block length as latency).
        def in_windows(samples, kind):
            return [lat for stamp, rx, lat in samples if any(a <= stamp and rx <= e for a, e in windows[kind])]

        floor_lat = in_windows(floor, "floor")
        # phase of the floor probe's publishes relative to the plant's odometry stamps
        floor_phase_ms = statistics.median(((st - last_stamp[0]) % 100_000_000) / 1e6 for st, _, _ in floor) \
            if floor else float("nan")
        pipe_lat = in_windows(pipeline, "pipeline")
        per_block = {k: [] for k in windows}
        for kind, samples in (("floor", floor), ("pipeline", pipeline)):
            for a, e in windows[kind]:
                block = [lat for stamp, rx, lat in samples if a <= stamp and rx <= e]
                if block:
                    per_block[kind].append(statistics.median(block))
        node.destroy_node()
        enode.destroy_node()
        rclpy.shutdown(context=ctx)
        rclpy.shutdown(context=ectx)
        stage_rows = []
        for stamp, rx, lat in pipeline:
            if stamp in odom_seen and stamp in step_ms and any(a <= stamp and rx <= e for a, e in windows["pipeline"]):
                hop1 = (odom_seen[stamp] - stamp) / 1e6
                stage_rows.append((hop1, step_ms[stamp], lat - hop1 - step_ms[stamp], lat))
        return {"floor": floor_lat, "pipeline": pipe_lat, "per_block": per_block, "stages": stage_rows,
                "cpu_percent": {n: 100.0 * c / spent["pipeline"] for n, c in cpu.items()},
                "first_command_s": first_command[0] if first_command else float("nan"), "warm_s": warm_s,
                "load": (load_before, load_after), "launched_ns": launched_ns, "floor_phase_ms": floor_phase_ms}
    finally:
        stop(processes)
        for log in logs:
            log.close()


def reference_phase_ms(mcap_path: Path) -> float | None:
    """Median offset [ms] of each /reference/trajectory after the preceding /odom (recorder log times).

    Both run on free 10 Hz timers, so the offset is set by start-up order and differs between runs;
    near 0 the reference and the odometry reach the MPC together.
    """
    try:
        from mcap.reader import make_reader
    except ImportError:
        return None
    odom, ref = [], []
    try:
        with open(mcap_path, "rb") as f:
            for _schema, channel, message in make_reader(f).iter_messages(topics=["/odom", "/reference/trajectory"]):
                (odom if channel.topic == "/odom" else ref).append(message.log_time)
    except Exception:  # noqa: BLE001 - a missing or truncated log only loses this figure
        return None
    if not odom or not ref:
        return None
    import bisect

    odom.sort()
    offsets = []
    for t in ref:
        i = bisect.bisect_right(odom, t) - 1
        if i >= 0:
            offsets.append((t - odom[i]) / 1e6)
    return statistics.median(offsets) if offsets else None


def lockstep(domain: int) -> dict:
    with tempfile.TemporaryDirectory() as out:
        t0 = time.monotonic()
        result = subprocess.run([sys.executable, "-m", "mwmr_sim.tools.cli", "sim", "--scenario", "rectangle",
                                 "--out", out, "--quiet", "--no-plots", "--domain-id", str(domain)],
                                capture_output=True, text=True, timeout=900)
        total = time.monotonic() - t0
        if result.returncode != 0:
            raise RuntimeError(result.stderr[-2000:])
        metrics = json.loads((Path(out) / "metrics.json").read_text())
    return {"run_s": metrics["run_wall_time_s"], "startup_s": metrics["startup_wall_time_s"],
            "factor": metrics["real_time_factor"], "command_s": total}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--blocks", type=int, default=4, help="floor/pipeline block pairs")
    parser.add_argument("--block-s", type=float, default=12.0, help="seconds per block (10 Hz: 10 samples/s)")
    parser.add_argument("--domain", type=int, default=int(os.environ.get("BENCH_DOMAIN", "50")),
                        help="ROS_DOMAIN_ID of the five nodes (the echo uses domain + 1)")
    parser.add_argument("--lockstep", action="store_true", help="also time the lockstep 160 s rectangle")
    parser.add_argument("--nice", action="append", default=[], metavar="NODE=N",
                        help="start NODE N steps lower in priority (nice N; with --fifo, RT priority - N)")
    parser.add_argument("--module", action="append", default=[], metavar="NODE=MODULE",
                        help="run NODE (e.g. mpc_node) from another module, to compare a candidate implementation")
    parser.add_argument("--logs", type=Path, default=None, help="keep the node logs here")
    parser.add_argument("--recorder-niceness", type=int, default=0,
                        help="the recorder's niceness parameter (0: not passed; mwmr sim --realtime starts the "
                             "recorder at nice 19 instead, as this benchmark does by default)")
    parser.add_argument("--stages", action="store_true",
                        help="also split the pipeline latency: odometry stamp -> /odom at this probe (plant tick + "
                             "one hop), the MPC's own step (mpc/status step_time_ms), the rest (the MPC callback "
                             "around it + the second hop). The probe's /odom reader adds one DDS write to the plant")
    parser.add_argument("--fifo", type=int, default=0, metavar="PRIO",
                        help="run everything (this probe, the echo, the five nodes) under SCHED_FIFO PRIO: numbers "
                             "independent of other load on a shared machine (needs CAP_SYS_NICE)")
    parser.add_argument("--rt-priority", type=int, default=0, metavar="PRIO",
                        help="as mwmr sim --realtime --rt-priority PRIO: --fifo PRIO (the floor too) with the "
                             "observer and the recorder that many steps lower as mwmr sim starts them")
    args = parser.parse_args()
    if args.echo:
        return echo_main()
    if args.rt_priority:
        from mwmr_control.scheduling import OFF_PATH_PRIORITY_STEP

        args.fifo = args.rt_priority
        args.nice += [f"{node}={step}" for node, step in OFF_PATH_PRIORITY_STEP.items()]
    import rclpy  # noqa: F401 - PyPI ROS wheels re-execute the process once on import: do it first

    if args.fifo:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.fifo))  # inherited by every child
        except PermissionError as exc:
            print(f"skipped: SCHED_FIFO {args.fifo} not permitted for this user ({exc})")
            return 0
        print(f"scheduling: SCHED_FIFO {args.fifo} for the probe, the echo and the nodes")
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} "
          f"{os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}", flush=True)
    log_dir = args.logs or Path(tempfile.mkdtemp(prefix="bench_latency_"))
    log_dir.mkdir(parents=True, exist_ok=True)
    modules = dict(MODULES)
    for item in args.module:
        node, _, module = item.partition("=")
        if node not in modules or not module:
            parser.error(f"--module {item!r}: expected NODE=MODULE with NODE one of {', '.join(MODULES)}")
        modules[node] = module
    if modules != MODULES:
        print("modules: " + ", ".join(f"{n}={m}" for n, m in modules.items() if MODULES[n] != m))
    nice = {} if args.fifo else dict(OFF_PATH_NICENESS)  # as mwmr sim --realtime (under FIFO: --rt-priority's steps)
    for item in args.nice:
        node, _, step = item.partition("=")
        if node not in MODULES or not step.isdigit():
            parser.error(f"--nice {item!r}: expected NODE=N with NODE one of {', '.join(MODULES)}")
        nice[node] = int(step)
    if nice:
        print("lowered priority: " + ", ".join(f"{n} by {v}" for n, v in nice.items()))
    r = measure(args.blocks, args.block_s, args.domain, args.domain + 1, log_dir, modules, nice, args.stages,
                args.recorder_niceness)
    f, p = r["floor"], r["pipeline"]
    fm, f99 = statistics.median(f), percentile(f, 99)
    pm, p99 = statistics.median(p), percentile(p, 99)
    print(f"start-up: first wheel command {r['first_command_s']:.2f} s after launching the five nodes "
          f"(steady answers after {r['warm_s']:.1f} s)")
    print(f"floor (bare rclpy echo, 2 hops, published {r['floor_phase_ms']:.0f} ms after the plant's odometry), "
          f"{len(f)} samples: median {fm:.2f} ms, p99 {f99:.2f} ms, "
          f"max {max(f):.2f} ms; block medians " + " ".join(f"{v:.2f}" for v in r["per_block"]["floor"]))
    print(f"pipeline (odom stamp -> /wheel_commands received), {len(p)} samples: median {pm:.2f} ms, "
          f"p99 {p99:.2f} ms, max {max(p):.2f} ms; block medians "
          + " ".join(f"{v:.2f}" for v in r["per_block"]["pipeline"]))
    ok_m, ok_p = pm <= fm + 1.0, p99 <= 2.0 * f99 + 1.0
    print(f"targets: median <= floor + 1 ms = {fm + 1.0:.2f} ms: {'met' if ok_m else 'MISSED'} "
          f"(excess over floor {pm - fm:.2f} ms); p99 <= 2 x floor p99 + 1 ms = {2 * f99 + 1:.2f} ms: "
          f"{'met' if ok_p else 'MISSED'}")
    print("CPU share during the pipeline blocks (% of one core): "
          + ", ".join(f"{n} {v:.1f}" for n, v in r["cpu_percent"].items()))
    lb, la = r["load"]
    print(f"load average before/after the measurement: {lb[0]:.2f} / {la[0]:.2f}; logs in {log_dir}")
    phase = reference_phase_ms(log_dir / "bench.mcap")
    if phase is not None:
        print(f"reference timer phase: /reference/trajectory {phase:.1f} ms after /odom (median; free-running timers, "
              f"differs per run)")
    if args.stages and r["stages"]:
        columns = list(zip(*r["stages"]))
        names = ["odometry stamp -> /odom received (plant tick + hop 1)", "MPC step (mpc/status step_time_ms)",
                 "rest: MPC callback around the step + hop 2", "total"]
        print(f"per stage, {len(r['stages'])} samples [ms]          median      p90      p99")
        for name, values in zip(names, columns):
            print(f"  {name:<52s} {statistics.median(values):7.3f}  {percentile(list(values), 90):7.3f}  "
                  f"{percentile(list(values), 99):7.3f}")
    if args.lockstep:
        lk = lockstep(args.domain + 2)
        print(f"lockstep mwmr sim, 160 s rectangle: {lk['run_s']:.2f} s run -> {lk['factor']:.1f}x real time "
              f"(target >= 40x); start-up and discovery {lk['startup_s']:.2f} s (target <= 2 s); "
              f"whole command {lk['command_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
