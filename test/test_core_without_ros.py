"""The numerical core and the batch runner import and run with rclpy blocked."""

import subprocess
import sys

BLOCK_ROS = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        root = name.split('.')[0]
        if root in ('rclpy', 'nav_msgs', 'geometry_msgs', 'sensor_msgs', 'std_msgs', 'rosidl_runtime_py'):
            raise ImportError('blocked in this test: ' + name)
        return None
sys.meta_path.insert(0, Block())
import mwmr_control.model, mwmr_control.mpc, mwmr_control.observers, mwmr_control.tracker
import mwmr_control.reference, mwmr_control.compensation
import mwmr_sim.plant, mwmr_sim.batch, mwmr_sim.metrics, mwmr_sim.scenario
from mwmr_sim.scenario import load_scenario
from mwmr_sim.batch import run_closed_loop
log = run_closed_loop(load_scenario('rectangle'), 'avpsmo', steps=20)
assert 'rclpy' not in sys.modules
print('ok', len(log.time_s))
"""


def test_core_runs_with_rclpy_blocked():
    out = subprocess.run([sys.executable, "-c", BLOCK_ROS], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("ok 20")
