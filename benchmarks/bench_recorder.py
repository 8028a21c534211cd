"""Benchmark: the recorder's sustained rate without drops for nav_msgs/Odometry.

A publisher process sends N Odometry messages at a fixed rate (reliable,
keep-last 2000); the recorder writes them to MCAP; the file is counted. The
rate is raised until messages are lost. Prints figures; asserts nothing.
The recorder's CPU share with the four-node system at 10 Hz is printed by
``bench_latency.py``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

PUBLISHER = r"""
import sys, time
import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from mwmr_control.nodes.conversions import make_odometry
rate, count = float(sys.argv[1]), int(sys.argv[2])
rclpy.init()
node = rclpy.create_node("bench_publisher")
pub = node.create_publisher(Odometry, "odom", QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE,
                                                          history=HistoryPolicy.KEEP_LAST))
deadline = time.monotonic() + 60
while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
time.sleep(0.5)
messages = [make_odometry(k, np.array([k * 1e-3, 0.0, 0.0]), np.zeros(3)) for k in range(count)]
start = time.perf_counter()
for k, msg in enumerate(messages):
    due = start + k / rate
    while time.perf_counter() < due:
        pass
    pub.publish(msg)
achieved = count / (time.perf_counter() - start)
pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
print(f"{achieved:.0f}", flush=True)
"""


def trial(rate: float, seconds: float, domain: int) -> tuple[float, int, int]:
    from mwmr_sim.mcap_io import open_log

    count = int(rate * seconds)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "rate.mcap"
        recorder = subprocess.Popen([sys.executable, "-m", "mwmr_sim.nodes.recorder_node", "--ros-args",
                                     "-p", f"output:={path}", "-p", "topics:=['/odom']"], env=env,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        pub = subprocess.run([sys.executable, "-c", PUBLISHER, str(rate), str(count)], env=env, cwd=REPO,
                             capture_output=True, text=True, timeout=300)
        time.sleep(1.0)  # let the recorder's queue drain before stopping it
        recorder.send_signal(signal.SIGINT)
        recorder.wait(timeout=30)
        achieved = float(pub.stdout.strip().splitlines()[-1]) if pub.returncode == 0 else 0.0
        recorded = sum(1 for m in open_log(path).messages if m.topic == "/odom")
    return achieved, count, recorded


def main() -> int:
    print(f"machine: {os.cpu_count()} cores")
    best = 0.0
    for i, rate in enumerate((1000, 2000, 3000, 4000, 6000, 8000)):
        achieved, sent, recorded = trial(rate, 5.0, 160 + i)
        lost = sent - recorded
        print(f"offered {rate} msgs/s (achieved {achieved:.0f}): sent {sent}, recorded {recorded}, lost {lost}")
        if lost == 0 and achieved >= 0.95 * rate:
            best = achieved
        elif lost > 0:
            break
    print(f"sustained rate without drops: {best:.0f} Odometry msgs/s (target >= 2000)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
