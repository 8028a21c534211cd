"""The package as users get it: colcon build (ament layout), pip install, launch file, --help."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO, mwmr, next_domain_id

NODES = ("plant_node", "reference_node", "observer_node", "mpc_node")


def console_scripts() -> dict[str, str]:
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    entries = [ast.literal_eval(e) for e in value.elts]
                    return dict(e.replace(" ", "").split("=", 1) for e in entries)
    raise AssertionError("no console_scripts in setup.py")


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory):
    base = tmp_path_factory.mktemp("colcon")
    colcon = Path(sys.executable).with_name("colcon")
    result = subprocess.run([str(colcon), "build", "--base-paths", str(REPO), "--build-base", str(base / "build"),
                             "--install-base", str(base / "install")], capture_output=True, text=True,
                            cwd=base, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    return base / "install"


def test_colcon_build_installs_the_ament_layout(colcon_install):
    lib = colcon_install / "mwmr_control" / "lib" / "mwmr_control"
    share = colcon_install / "mwmr_control" / "share" / "mwmr_control"
    for name in (*NODES, "recorder_node", "replay_node", "mwmr"):
        assert (lib / name).exists() and os.access(lib / name, os.X_OK), name
    assert (share / "package.xml").exists()
    for name in NODES:
        assert (share / "config" / f"{name}.yaml").exists()
    assert (share / "config" / "scenarios" / "rectangle.yaml").exists()
    assert (share / "launch" / "mwmr_sim.launch.py").exists()
    assert (colcon_install / "mwmr_control" / "share" / "ament_index" / "resource_index" / "packages" /
            "mwmr_control").exists()


def test_installed_mpc_node_runs_as_ros2_run_would(colcon_install, probe_factory, tmp_path):
    """``ros2 run mwmr_control mpc_node`` executes install/mwmr_control/lib/mwmr_control/mpc_node."""
    prefix = colcon_install / "mwmr_control"
    site = prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    env_path = os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])
    domain = next_domain_id()
    executable = prefix / "lib" / "mwmr_control" / "mpc_node"
    config = prefix / "share" / "mwmr_control" / "config" / "mpc_node.yaml"
    # The install space on PYTHONPATH and AMENT_PREFIX_PATH, as sourcing its setup.bash would do.
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONPATH=env_path, AMENT_PREFIX_PATH=str(prefix))
    log = open(tmp_path / "mpc2.log", "w")
    process = subprocess.Popen([str(executable), "--ros-args", "--params-file", str(config)], env=env,
                               stdout=log, stderr=subprocess.STDOUT)
    try:
        probe = probe_factory(domain)
        wanted = {"/wheel_commands", "/mpc/torque", "/diagnostics", "/odom", "/reference/trajectory",
                  "/disturbance_estimate"}

        def up() -> bool:
            names = set(probe.node.get_node_names())
            topics = {name for name, _ in probe.node.get_topic_names_and_types()}
            return "mpc_node" in names and wanted <= topics

        assert probe.spin_until(up, 60.0), (tmp_path / "mpc2.log").read_text()
        publishers = probe.node.get_publishers_info_by_topic("/wheel_commands")
        assert [p.node_name for p in publishers] == ["mpc_node"]
        assert publishers[0].topic_type == "sensor_msgs/msg/JointState"
    finally:
        process.terminate()
        assert process.wait(timeout=20) == 0
        log.close()
    assert "Traceback" not in (tmp_path / "mpc2.log").read_text()


def test_pip_installs_executables_config_and_marker(tmp_path):
    """Build the wheel and pip-install it into a fresh venv (never touching the running one)."""
    wheels = tmp_path / "wheels"
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w",
                            str(wheels), str(REPO)], capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stderr
    wheel = next(wheels.glob("mwmr_control-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    installed = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "--no-deps", "--no-index",
                                str(wheel)], capture_output=True, text=True, timeout=600)
    assert installed.returncode == 0, installed.stderr
    for name in (*NODES, "mwmr"):
        assert (venv / "bin" / name).exists(), name
    share = venv / "share" / "mwmr_control"
    assert (share / "config" / "mpc_node.yaml").exists()
    assert (share / "config" / "scenarios" / "s_shape.yaml").exists()
    assert (venv / "share" / "ament_index" / "resource_index" / "packages" / "mwmr_control").exists()


def test_console_scripts_and_launch_file_name_the_same_nodes_and_files():
    scripts = console_scripts()
    for name in NODES:
        assert name in scripts
    launch = ast.parse((REPO / "launch" / "mwmr_sim.launch.py").read_text())
    constants = {}
    for node in launch.body:
        if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name):
            try:
                constants[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                pass
    assert tuple(constants["EXECUTABLES"]) == NODES
    assert constants["PACKAGE"] == "mwmr_control"
    for name in NODES:
        assert (REPO / "config" / f"{name}.yaml").exists()
    # the launch file builds each config path as f"{name}.yaml" in share/mwmr_control/config
    assert "f\"{name}.yaml\"" in (REPO / "launch" / "mwmr_sim.launch.py").read_text()


@pytest.mark.parametrize("command", ["params", "experiment", "sim", "record", "replay", "report", "view"])
def test_every_command_explains_itself(command):
    result = mwmr(command, "--help", timeout=120)
    assert result.returncode == 0
    assert "usage: mwmr " + command in result.stdout
