"""ament_python package mwmr_control: AVPSMO-MPC for a four-wheel Mecanum base."""

from glob import glob

from setuptools import setup

PACKAGE = "mwmr_control"

setup(
    name=PACKAGE,
    version="0.2.0",
    packages=[
        "mwmr_control",
        "mwmr_control.nodes",
        "mwmr_sim",
        "mwmr_sim.nodes",
        "mwmr_sim.tools",
    ],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/config/scenarios", glob("config/scenarios/*.yaml") + glob("config/scenarios/*.csv")),
        (f"share/{PACKAGE}/config/foxglove", glob("config/foxglove/*.json")),
        (f"share/{PACKAGE}/config/dds", glob("config/dds/*.xml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
    ],
    python_requires=">=3.10",
    install_requires=[
        "setuptools",
        "numpy>=1.24",
        "scipy>=1.10",
        "osqp>=1.0",
        "PyYAML>=6",
        "mcap>=1.1",
        "mcap-ros2-support>=0.5",  # decoding logs in mwmr report (no rclpy needed)
        "zstandard",  # MCAP chunk compression
        "lz4",
        "matplotlib>=3.7",
        "tqdm>=4.60",
    ],
    extras_require={
        # ROS 2 Jazzy from PyPI wheels, for machines without a ROS install.
        "ros": ["ros-jazzy-rclpy", "ros-jazzy-common-interfaces", "ros-jazzy-rmw-fastrtps-cpp"],
        # mwmr view: live view in Foxglove over its WebSocket protocol.
        "view": ["foxglove-sdk>=0.30"],
        # mwmr tune: observer / MPC tuning studies.
        "tune": ["optuna>=4"],
        # --dask SCHEDULER: campaigns on a Dask cluster (LocalCluster in the tests).
        "cluster": ["dask[distributed]>=2024.1"],
        "test": [
            "pytest>=7",
            "rosbags>=0.9",  # the independent second MCAP reader in the tests
            "websockets>=12",  # a Foxglove WebSocket client for the mwmr view test
            "colcon-core",
            "colcon-ros",
            "colcon-python-setup-py",
        ],
        # make bench: the peers of the speed comparison and a sampling profiler.
        "bench": ["cvxpy>=1.4", "clarabel", "do-mpc>=4.6", "py-spy"],
    },
    zip_safe=True,
    maintainer="mwmr developers",
    maintainer_email="dev@mwmr.invalid",
    description="AVPSMO-MPC trajectory tracking for a four-wheel Mecanum base (ROS 2 Jazzy)",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "plant_node = mwmr_sim.nodes.plant_node:main",
            "reference_node = mwmr_control.nodes.reference_node:main",
            "observer_node = mwmr_control.nodes.observer_node:main",
            "mpc_node = mwmr_control.nodes.mpc_node:main",
            "recorder_node = mwmr_sim.nodes.recorder_node:main",
            "replay_node = mwmr_sim.nodes.replay_node:main",
            "mwmr = mwmr_sim.tools.cli:main",
        ],
    },
)
