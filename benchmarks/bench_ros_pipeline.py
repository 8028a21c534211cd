"""Benchmark: the ROS pipeline. Prints figures; asserts nothing.

1. Lockstep real-time factor of ``mwmr sim`` on the 160 s rectangle (target >= 20x).
2. Real-time mode at 10 Hz: latency from an odometry publish to the wheel
   command that answers it (the command carries the odometry's stamp; both are
   system time on this machine), median and p99 (targets 3 ms and 10 ms).
3. Each node's CPU share at 10 Hz (from /proc, over the same window),
   the recorder included.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def lockstep_factor() -> dict:
    with tempfile.TemporaryDirectory() as out:
        result = subprocess.run([sys.executable, "-m", "mwmr_sim.tools.cli", "sim", "--scenario", "rectangle",
                                 "--out", out, "--quiet", "--no-plots", "--domain-id", "151"],
                                capture_output=True, text=True, cwd=REPO, timeout=900)
        if result.returncode != 0:
            raise RuntimeError(result.stderr)
        metrics = json.loads((Path(out) / "metrics.json").read_text())
    return {"wall_s": metrics["wall_time_s"], "run_s": metrics["run_wall_time_s"],
            "factor": metrics["real_time_factor"]}


def realtime_latency_and_cpu(seconds: float = 30.0) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from mwmr_control.nodes.conversions import contract_qos, stamp_to_ns

    domain = 152
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    tmp = Path(tempfile.mkdtemp())
    modules = {
        "plant_node": "mwmr_sim.nodes.plant_node", "reference_node": "mwmr_control.nodes.reference_node",
        "observer_node": "mwmr_control.nodes.observer_node", "mpc_node": "mwmr_control.nodes.mpc_node",
        "recorder_node": "mwmr_sim.nodes.recorder_node",
    }
    processes = {}
    for name, module in modules.items():
        args = [sys.executable, "-m", module, "--ros-args", "-p", "lockstep:=false"]
        if name == "recorder_node":
            args = [sys.executable, "-m", module, "--ros-args", "-p", f"output:={tmp / 'bench.mcap'}"]
        processes[name] = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("bench_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    latencies: list[float] = []

    def on_command(msg: JointState) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        latencies.append((time.time_ns() - stamp) / 1e6)

    node.create_subscription(JointState, "wheel_commands", on_command, contract_qos(False))
    deadline = time.monotonic() + 60
    while len(latencies) < 20 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    latencies.clear()
    start_cpu = {n: cpu_seconds(p.pid) for n, p in processes.items()}
    start = time.monotonic()
    while time.monotonic() - start < seconds:
        executor.spin_once(timeout_sec=0.05)
    elapsed = time.monotonic() - start
    shares = {n: 100.0 * (cpu_seconds(p.pid) - start_cpu[n]) / elapsed for n, p in processes.items()}
    for p in processes.values():
        p.send_signal(2)
    for p in processes.values():
        p.wait(timeout=20)
    node.destroy_node()
    rclpy.shutdown(context=context)
    return {"latencies_ms": latencies, "cpu_percent": shares, "window_s": elapsed}


def main() -> int:
    print(f"machine: {os.cpu_count()} cores")
    lock = lockstep_factor()
    print(f"lockstep mwmr sim, 160 s rectangle: {lock['run_s']:.1f} s wall for the run "
          f"({lock['wall_s']:.1f} s with start-up and discovery), real-time factor {lock['factor']:.1f}x "
          f"(target >= 20x)")
    rt = realtime_latency_and_cpu()
    lat = rt["latencies_ms"]
    print(f"real-time mode, {len(lat)} commands over {rt['window_s']:.0f} s: odometry publish -> wheel command "
          f"latency median {statistics.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms "
          f"(targets 3 ms / 10 ms)")
    print("CPU share at 10 Hz (% of one core): " +
          ", ".join(f"{n} {v:.1f}%" for n, v in rt["cpu_percent"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
