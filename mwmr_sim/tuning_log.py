"""A recorded run as a tuning objective: poses and wheel speeds from a log, the robot and gains it ran with.

The robot, sample time and starting gains come from the log's scenario
(``mwmr sim`` stores it), else from ``--scenario``; a real base's robot from
``--params`` (an mpc_node parameter file). The wheel speeds are the logged
commands (what ``observer_node`` subscribes by default) or, with
``measured``, the ``joint_states`` velocities (``observer_node -r
wheel_commands:=/joint_states``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from mwmr_control.model import DEFAULT_WHEEL_JOINTS
from mwmr_control.validation import ConfigError
from mwmr_sim.identify import IdentificationError
from mwmr_sim.identify_log import Topics, read_calibration_log
from mwmr_sim.log_decode import run_log_from_contents
from mwmr_sim.mcap_io import LogError, open_log
from mwmr_sim.scenario import Scenario, load_scenario, scenario_from_mapping
from mwmr_sim.tuning import LogObjective

WHEEL_SOURCES = ("commanded", "measured")


def _scenario(contents, fallback: str | None) -> Scenario:
    meta = contents.metadata.get("mwmr_run", {})
    if "scenario_yaml" in meta and fallback is None:
        return scenario_from_mapping(yaml.safe_load(meta["scenario_yaml"]), int(meta.get("run_index", 1)),
                                     base_dir=Path(meta.get("scenario_dir", ".")))
    return load_scenario(fallback or "rectangle")


def load_log_objective(path: Path, scenario: str | None = None, params_file: Path | None = None,
                       wheels: str = "commanded") -> tuple[LogObjective, Scenario]:
    """The one-step prediction objective of a log, and the scenario that supplies the starting gains.

    Raises
    ------
    ConfigError
        An unreadable log, or one without odometry or wheel speeds (one line).
    """
    if wheels not in WHEEL_SOURCES:
        raise ConfigError(f"--wheels = {wheels!r} is invalid: allowed {', '.join(WHEEL_SOURCES)}")
    try:
        contents = open_log(Path(path))
        base = _scenario(contents, scenario)
        log = run_log_from_contents(contents, "mpc", base.name, base.run_index)
    except LogError as exc:
        raise ConfigError(str(exc)) from None
    except ValueError as exc:
        raise ConfigError(f"{path}: cannot tune on it: {exc}") from None
    robot = base.robot
    if params_file is not None:
        try:
            robot = read_calibration_log(path, DEFAULT_WHEEL_JOINTS, Topics(), params_file).nominal
        except IdentificationError as exc:
            raise ConfigError(f"{path}: {exc}") from None
    time_s, pose, speeds = log.time_s, log.pose, log.wheel_command
    if wheels == "measured":
        try:
            data = read_calibration_log(path, DEFAULT_WHEEL_JOINTS, Topics(), params_file)
        except IdentificationError as exc:
            raise ConfigError(f"{path}: {exc}") from None
        if data.joint_velocities is None:
            raise ConfigError(f"{path}: --wheels measured needs /joint_states with velocities; the log has none")
        speeds = np.column_stack([np.interp(time_s, data.joint_time_s, data.joint_velocities[:, j])
                                  for j in range(4)])
    if len(time_s) < 20:
        raise ConfigError(f"{path}: too short to tune on ({len(time_s)} odometry samples)")
    objective = LogObjective(Path(path).name, robot, base.limits, np.asarray(time_s), np.asarray(pose),
                             np.asarray(speeds), dict(base.observers))
    return objective, base
