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
import mwmr_control.reference, mwmr_control.compensation, mwmr_control.schema, mwmr_control.frames
import mwmr_control.share, mwmr_control.nodes.options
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


def test_layers_point_down_only():
    """Nothing in mwmr_control (what a real base runs) imports mwmr_sim; the core imports no ROS at all."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent / "mwmr_control"
    ros = ("rclpy", "nav_msgs", "geometry_msgs", "sensor_msgs", "std_msgs", "trajectory_msgs", "diagnostic_msgs",
           "rosgraph_msgs", "rcl_interfaces", "builtin_interfaces", "std_srvs", "lifecycle_msgs")
    for path in root.rglob("*.py"):
        tree = ast.parse(path.read_text())
        imported = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                imported |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module:
                imported.add(node.module.split(".")[0])
        assert "mwmr_sim" not in imported, f"{path} imports mwmr_sim"
        if "nodes" not in path.relative_to(root).parts:
            assert not imported & set(ros), f"core module {path} imports {imported & set(ros)}"
