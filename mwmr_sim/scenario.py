"""Scenario files (``config/scenarios/*.yaml``): one simulation case, fully specified.

A scenario names the robot, the reference, the start pose, the disturbance,
the MPC, wheel limits, every observer's parameters, the plant options and
the loop's wiring (``loop:``, :class:`LoopConfig`). Case 2's Monte Carlo is
described by per-run steps: run ``n_e`` (1-based) starts at
``initial_pose + n_e * initial_pose_step_per_run``, scales the disturbance
by ``n_e * disturbance_scale_per_run`` and seeds the plant's random streams
with ``plant.seed + n_e - 1``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from mwmr_control.compensation import WheelLimits
from mwmr_control.input_gate import GateConfig
from mwmr_control.model import MecanumParams
from mwmr_control.mpc_config import MpcConfig
from mwmr_control.observers import OBSERVERS, observer_config
from mwmr_control.reference import ReferenceTrajectory, reference_from_config
from mwmr_control.schema import param, validate_fields
from mwmr_control.share import load_yaml_mapping, resolve_scenario_path
from mwmr_control.validation import (
    ConfigError,
    config_from_mapping,
    require_int_range,
    require_positive,
    require_range,
    require_vector,
)
from mwmr_sim.disturbance import SinusoidalDisturbance, disturbance_from_config
from mwmr_sim.plant import PlantConfig
from mwmr_sim.simulated_base import samples_per_period

#: Wheel inputs the batch runner can give the observer (LoopConfig.observer_wheel_input).
OBSERVER_WHEEL_INPUTS = ("command", "encoders")


@dataclass(frozen=True)
class LoopConfig:
    """How the batch runner wires the loop (the nodes' equivalents are their topic remappings)."""

    observer_wheel_input: str = param(
        "command", "wheel speeds the observer integrates between two odometry samples: command (the command sent "
        "over the last period, the paper's v) or encoders (the mean measured speeds between the two odometry "
        "stamps, from joint_states positions)", choices=OBSERVER_WHEEL_INPUTS)
    observer_initial_pose: tuple[float, ...] | None = param(
        None, "z_hat(0) of the observer; unset: the first measured pose (s(0) = 0); [0, 0, 0] starts it far from "
        "the truth", "m, m, rad", lower=-1e6, upper=1e6, length=3, kind="float_list")

    def __post_init__(self) -> None:
        validate_fields(self)

@dataclass(frozen=True)
class Scenario:
    """A fully resolved simulation case for one run.

    Attributes
    ----------
    name : str
    run_index : int
        ``n_e`` (1-based) for Monte Carlo scenarios, 1 otherwise.
    duration_s, sample_time_s : float
    robot : MecanumParams
    reference : ReferenceTrajectory
    initial_pose : numpy.ndarray, shape (3,)
    disturbance : SinusoidalDisturbance
    mpc : MpcConfig
    limits : WheelLimits
    observers : dict of str to config dataclass
    plant : PlantConfig
        Its ``seed`` already includes the run's offset (``seed + n_e - 1``).
    runs : int
        Default number of Monte Carlo runs (1: a single case).
    source : dict
        The YAML mapping the scenario came from (stored in logs).
    loop : LoopConfig
    """

    name: str
    run_index: int
    duration_s: float
    sample_time_s: float
    robot: MecanumParams
    reference: ReferenceTrajectory
    initial_pose: np.ndarray
    disturbance: SinusoidalDisturbance
    mpc: MpcConfig
    limits: WheelLimits
    observers: dict[str, Any]
    plant: PlantConfig
    runs: int
    source: dict[str, Any] = field(repr=False)
    loop: LoopConfig = field(default_factory=LoopConfig)
    path: Path | None = None

    @property
    def steps(self) -> int:
        """Number of control samples."""
        return int(round(self.duration_s / self.sample_time_s))


def check_odometry_age(plant: PlantConfig, sample_time_s: float) -> None:
    """Refuse a plant whose newest odometry can be older than the controller's ``odom_timeout_s``.

    A real-time controller (and a real base) brakes on such samples; lockstep and batch runs have no
    wall clock to age them by and would track on them, so a run could not mean the same in both. The
    newest delivered sample is at most the delay plus its jitter plus one sample period old.
    """
    timeout = GateConfig().odom_timeout_s
    period = 1.0 / plant.odom_rate_hz if plant.odom_rate_hz > 0 else sample_time_s
    worst = plant.odom_delay_s + plant.odom_delay_jitter_s + period
    if worst >= timeout:
        raise ConfigError(f"plant.odom_delay_s = {plant.odom_delay_s!r} is invalid: with odom_delay_jitter_s "
                          f"{plant.odom_delay_jitter_s} and a {period:g} s sample period the newest odometry can be "
                          f"{worst:.3g} s old; allowed < {timeout} s in total (the controller's odom_timeout_s, "
                          "beyond which it brakes)")


def load_scenario(name_or_path: str | Path, run_index: int = 1, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read and validate a scenario for run ``run_index``.

    Parameters
    ----------
    name_or_path : str or Path
        ``rectangle``, ``s_shape`` or a YAML path.
    run_index : int
        ``n_e`` in ``1 .. 10000``.
    overrides : mapping, optional
        Top-level keys replacing the file's (e.g. ``{"duration_s": 20}``).
    """
    path = resolve_scenario_path(name_or_path)
    source = load_yaml_mapping(path, "scenario")
    source.update(dict(overrides or {}))
    return scenario_from_mapping(source, run_index, base_dir=path.parent, path=path)


def scenario_from_mapping(
    source: Mapping[str, Any], run_index: int = 1, base_dir: Path | None = None, path: Path | None = None
) -> Scenario:
    """Validate a scenario mapping (the content of a scenario YAML)."""
    source = dict(source)
    run_index = require_int_range("run_index", run_index, 1, 10000)
    sample_time = require_positive("sample_time_s", source.get("sample_time_s", 0.1), upper=10.0)
    duration = require_positive("duration_s", source.get("duration_s", 160.0), upper=1e6)
    robot = config_from_mapping(MecanumParams, source.get("robot"), "robot")
    mpc_values = dict(source.get("mpc") or {})
    mpc_values.setdefault("sample_time_s", sample_time)
    mpc = config_from_mapping(MpcConfig, mpc_values, "mpc")
    if abs(mpc.sample_time_s - sample_time) > 1e-12:
        raise ConfigError(f"mpc.sample_time_s = {mpc.sample_time_s!r} is invalid: allowed sample_time_s = {sample_time}")
    limits = config_from_mapping(WheelLimits, source.get("limits"), "limits")
    plant = config_from_mapping(PlantConfig, source.get("plant"), "plant")
    samples_per_period(plant, sample_time)  # the odometry rate must fit the control period
    check_odometry_age(plant, sample_time)
    loop = config_from_mapping(LoopConfig, source.get("loop"), "loop")
    observer_values = dict(source.get("observers") or {})
    for key in observer_values:
        if key not in OBSERVERS:
            raise ConfigError(f"observers.{key} is invalid: allowed {', '.join(OBSERVERS)}")
    observers = {}
    for name in OBSERVERS:
        try:
            observers[name] = observer_config(name, observer_values.get(name))
        except ConfigError as exc:
            raise ConfigError(f"observers.{exc}") from None
    reference = reference_from_config(source.get("reference") or {}, robot, base_dir)
    monte_carlo = dict(source.get("monte_carlo") or {})
    pose = np.array(require_vector("initial_pose", source.get("initial_pose", (0.0, 0.0, 0.0)), 3), dtype=float)
    step = np.array(require_vector("monte_carlo.initial_pose_step_per_run",
                                   monte_carlo.get("initial_pose_step_per_run", (0.0, 0.0, 0.0)), 3))
    runs = require_int_range("monte_carlo.runs", monte_carlo.get("runs", 1), 1, 10000)
    disturbance = disturbance_from_config(source.get("disturbance"))
    if "disturbance_scale_per_run" in monte_carlo:
        scale = require_range("monte_carlo.disturbance_scale_per_run", monte_carlo["disturbance_scale_per_run"],
                              -1e3, 1e3) * run_index
        disturbance = disturbance.scaled(scale * disturbance.scale)
    if monte_carlo:
        pose = pose + run_index * step
    if run_index > 1:
        # Each run draws its own noise, jitter and slip.
        plant = replace(plant, seed=(plant.seed + run_index - 1) % 2**32)
    return Scenario(
        name=str(source.get("name", path.stem if path else "scenario")),
        run_index=run_index,
        duration_s=duration,
        sample_time_s=sample_time,
        robot=robot,
        reference=reference,
        initial_pose=pose,
        disturbance=disturbance,
        mpc=mpc,
        limits=limits,
        observers=observers,
        plant=plant,
        runs=runs,
        source=source,
        path=path,
        loop=loop,
    )
