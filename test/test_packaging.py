"""The package as users get it: colcon build (ament layout), pip install, launch file, --help."""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
import time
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
    assert (share / "config" / "dds" / "fastdds_discovery.xml").exists()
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


def installed_env(colcon_install, domain: int) -> dict:
    """The environment ``. install/setup.sh`` gives (PYTHONPATH and PATH of the install), outside the source tree."""
    script = f". {colcon_install}/setup.sh && env -0"
    out = subprocess.run(["sh", "-c", script], capture_output=True, text=False, check=True, cwd="/tmp").stdout
    env = dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    return env


def test_installed_package_finds_its_scenarios_and_config_outside_the_source_tree(colcon_install, tmp_path):
    """plant_node and reference_node with their default scenario:=rectangle, and mwmr sim, run from /tmp."""
    lib = colcon_install / "mwmr_control" / "lib" / "mwmr_control"
    env = installed_env(colcon_install, next_domain_id())
    where = subprocess.run([sys.executable, "-c", "import mwmr_control, mwmr_control.share as s; "
                            "print(mwmr_control.__file__); print(s.known_scenarios()); print(s.dds_profile_path())"],
                           capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert str(colcon_install) in where.stdout.splitlines()[0], where.stdout  # the installed copy, not the checkout
    assert "rectangle" in where.stdout and "s_shape" in where.stdout
    assert where.stdout.splitlines()[2].endswith("config/dds/fastdds_discovery.xml"), where.stdout
    for node in ("plant_node", "reference_node"):
        proc = subprocess.Popen([str(lib / node)], env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + 60
        lines = []
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if " up: " in line or proc.poll() is not None:
                break
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0, "".join(lines) + proc.stdout.read()
        assert any(" up: " in line and "rectangle" in line or "160.0 s of reference" in line for line in lines), lines
    result = subprocess.run([str(lib / "mwmr"), "sim", "--duration", "3", "--out", str(tmp_path / "sim"), "--quiet",
                             "--no-plots", "--domain-id", env["ROS_DOMAIN_ID"]], capture_output=True, text=True,
                            env=env, cwd=tmp_path, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert (tmp_path / "sim" / "metrics.json").exists() and (tmp_path / "sim" / "run.mcap").exists()


class _Stub:
    """Records how a launch file builds its actions (the launch package is not on PyPI)."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _Configuration:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context[self.name]


def launch_actions(path: Path, arguments: dict[str, str]) -> list:
    """The actions of a launch file with ``arguments`` (defaults otherwise), using stand-ins for launch."""
    import types

    modules = {
        "launch": types.SimpleNamespace(LaunchDescription=lambda actions: list(actions)),
        "launch.actions": types.SimpleNamespace(DeclareLaunchArgument=_Stub, OpaqueFunction=_Stub),
        "launch.substitutions": types.SimpleNamespace(LaunchConfiguration=_Configuration),
        "launch_ros.actions": types.SimpleNamespace(Node=_Stub),
        "ament_index_python.packages": types.SimpleNamespace(get_package_share_directory=lambda _: str(REPO)),
    }
    saved = {name: sys.modules.get(name) for name in modules}
    sys.modules.update(modules)
    try:
        namespace: dict = {"__name__": "launch_file"}
        exec(compile(path.read_text(), str(path), "exec"), namespace)
        actions = namespace["generate_launch_description"]()
    finally:
        for name, module in saved.items():
            if module is None:
                sys.modules.pop(name)
            else:
                sys.modules[name] = module
    declared = {a.args[0]: a.kwargs["default_value"] for a in actions
                if isinstance(a, _Stub) and "default_value" in a.kwargs}
    context = {**declared, **arguments}
    nodes = []
    for action in actions:
        if isinstance(action, _Stub) and "function" in action.kwargs:
            nodes += action.kwargs["function"](context)
        elif isinstance(action, _Stub) and "executable" in action.kwargs:
            nodes.append(action)
    return nodes


def test_real_base_launch_file_starts_only_observer_and_mpc_with_the_given_topics():
    path = REPO / "launch" / "mwmr_real_base.launch.py"
    nodes = launch_actions(path, {})
    assert [n.kwargs["executable"] for n in nodes] == ["observer_node", "mpc_node"]
    for node in nodes:
        files = [p for p in node.kwargs["parameters"] if isinstance(p, str)]
        assert files and all(Path(f).exists() for f in files)  # defaults: the shipped files
    custom = launch_actions(path, {"namespace": "robot1", "odom": "/robot1/odometry/filtered",
                                   "wheel_commands": "/robot1/wheel_cmd", "mpc_params": "/my/mpc.yaml",
                                   "twist_output": "twist_stamped", "cmd_vel": "/robot1/reference"})
    observer, mpc = custom
    assert mpc.kwargs["namespace"] == "robot1" and ("odom", "/robot1/odometry/filtered") in mpc.kwargs["remappings"]
    assert ("cmd_vel", "/robot1/reference") in mpc.kwargs["remappings"]
    assert mpc.kwargs["parameters"][0] == "/my/mpc.yaml" and mpc.kwargs["parameters"][1]["twist_output"] == \
        "twist_stamped"
    assert ("wheel_commands", "/robot1/wheel_cmd") in observer.kwargs["remappings"]
    scripts = console_scripts()
    assert all(n.kwargs["executable"] in scripts for n in custom)
    assert all("prefix" not in n.kwargs for n in nodes)  # the normal scheduler unless asked
    observer, mpc = launch_actions(path, {"rt_priority": "50"})
    assert mpc.kwargs["prefix"] == "chrt -f 50" and observer.kwargs["prefix"] == "chrt -f 40"
    for bad in ("99", "high"):
        with pytest.raises(ValueError, match="allowed 0"):
            launch_actions(path, {"rt_priority": bad})
    observer, mpc = launch_actions(path, {"observer_nice": "19"})
    assert observer.kwargs["prefix"] == "nice -n 19" and "prefix" not in mpc.kwargs
    observer, _ = launch_actions(path, {"observer_nice": "19", "rt_priority": "50"})
    assert observer.kwargs["prefix"] == "chrt -f 40"  # SCHED_FIFO ignores nice values
    for bad in ("20", "-1", "low"):
        with pytest.raises(ValueError, match="observer_nice:=.* allowed 0 to 19"):
            launch_actions(path, {"observer_nice": bad})


def test_package_xml_names_only_keys_that_exist():
    """rosdep keys checked against ros/rosdistro (jazzy distribution + rosdep base/python, at 8468e88c)."""
    import xml.etree.ElementTree as ET

    ros_packages = {"rclpy", "ament_index_python", "launch", "launch_ros", "builtin_interfaces", "std_msgs", "std_srvs",
                    "geometry_msgs", "nav_msgs", "sensor_msgs", "trajectory_msgs", "diagnostic_msgs",
                    "rosgraph_msgs", "rcl_interfaces", "lifecycle_msgs"}
    python_keys = {"python3-numpy", "python3-scipy", "python3-yaml", "python3-matplotlib", "python3-tqdm",
                   "mcap-ros2-support", "python3-pytest", "python3-rosbags-pip", "python3-websockets"}
    root = ET.parse(REPO / "package.xml").getroot()
    keys = {e.text for tag in ("depend", "exec_depend", "build_depend", "test_depend") for e in root.iter(tag)}
    assert keys <= ros_packages | python_keys, keys - ros_packages - python_keys
    # Every ROS package the code imports is declared.
    imported = set()
    for source in list((REPO / "mwmr_control").rglob("*.py")) + list((REPO / "mwmr_sim").rglob("*.py")) + \
            list((REPO / "launch").glob("*.py")):
        for node in ast.walk(ast.parse(source.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                imported.add(node.module.split(".")[0])
            elif isinstance(node, ast.Import):
                imported |= {a.name.split(".")[0] for a in node.names}
    assert imported & ros_packages <= keys, (imported & ros_packages) - keys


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


@pytest.mark.parametrize("command", ["params", "experiment", "sim", "record", "replay", "report", "view", "identify",
                                     "tune"])
def test_every_command_explains_itself(command):
    result = mwmr(command, "--help", timeout=120)
    assert result.returncode == 0
    assert "usage: mwmr " + command in result.stdout
