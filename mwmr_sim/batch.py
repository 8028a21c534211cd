"""Closed-loop batch simulation without ROS.

One control period, in the order the ROS pipeline runs it in lockstep mode
(DESIGN.md §2), so both give the same trajectory:

1. the plant is sampled at ``t_k`` (odometry);
2. the observer takes ``z_k`` and the command applied over ``[t_{k-1}, t_k]``
   and returns ``f_hat_k``;
3. the reference gives its ``Np + 1`` states from ``t_k``;
4. the tracker (MPC + compensation + limits) returns the wheel command;
5. the plant holds it over ``[t_k, t_{k+1}]``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mwmr_control.observers import make_observer
from mwmr_control.tracker import TrackingController
from mwmr_control.validation import require_choice
from mwmr_sim.plant import MecanumPlant
from mwmr_sim.scenario import Scenario

#: The paper's comparison: controller name -> observer it feeds forward (plain MPC has none).
CONTROLLER_TO_OBSERVER = {"mpc": "none", "avpsmo": "avpsmo", "dpsmo": "dpsmo", "smdo": "smdo",
                          "atsmdo": "atsmdo", "neso": "neso"}
CONTROLLERS = tuple(CONTROLLER_TO_OBSERVER)


@dataclass
class RunLog:
    """Per-sample record of one run, every array with ``steps`` rows.

    Attributes
    ----------
    time_s : (N,) [s]
    pose : (N, 3) measured (x, y, phi) [m, m, rad]
    reference : (N, 6) reference state at t_k
    wheel_command : (N, 4) sent command [rad/s]
    disturbance : (N, 3) true f(t_k), body frame
    estimate : (N, 3) f_hat_k, body frame (zeros for plain MPC)
    torque, torque_rate : (N, 4) u_k, du_k [N m]
    solve_time_s : (N,) OSQP solve time [s]
    step_time_s : (N,) wall time of observer + MPC + compensation [s]
    solved : (N,) bool, OSQP solution used
    """

    controller: str
    scenario: str
    run_index: int
    time_s: np.ndarray
    pose: np.ndarray
    reference: np.ndarray
    wheel_command: np.ndarray
    disturbance: np.ndarray
    estimate: np.ndarray
    torque: np.ndarray
    torque_rate: np.ndarray
    solve_time_s: np.ndarray
    step_time_s: np.ndarray
    solved: np.ndarray
    wall_time_s: float = 0.0


def build_tracker(scenario: Scenario) -> TrackingController:
    """The tracking controller a scenario describes."""
    return TrackingController(scenario.mpc, scenario.robot, scenario.limits)


def run_closed_loop(scenario: Scenario, controller: str, steps: int | None = None) -> RunLog:
    """Simulate ``controller`` (``mpc`` or an observer name) on ``scenario``.

    Parameters
    ----------
    scenario : Scenario
    controller : str
        One of ``mpc, avpsmo, dpsmo, smdo, atsmdo, neso``.
    steps : int, optional
        Number of samples (default: the scenario's duration / T).
    """
    require_choice("controller", controller, CONTROLLERS)
    started = time.perf_counter()
    t_s = scenario.sample_time_s
    n = scenario.steps if steps is None else int(steps)
    observer_name = CONTROLLER_TO_OBSERVER[controller]
    observer = make_observer(observer_name, scenario.robot, scenario.observers[observer_name])
    tracker = build_tracker(scenario)
    plant = MecanumPlant(scenario.robot, scenario.plant, scenario.disturbance, scenario.initial_pose)
    np_ = scenario.mpc.prediction_horizon
    log = {key: np.zeros((n, width)) for key, width in
           (("pose", 3), ("reference", 6), ("wheel_command", 4), ("disturbance", 3), ("estimate", 3),
            ("torque", 4), ("torque_rate", 4))}
    times, solve_times, step_times = np.zeros(n), np.zeros(n), np.zeros(n)
    solved = np.zeros(n, dtype=bool)
    applied = np.zeros(4)
    for k in range(n):
        meas = plant.measure()
        tick = time.perf_counter()
        estimate = observer.update(meas.pose, applied, t_s)
        horizon = scenario.reference.horizon(k * t_s, np_, t_s)
        out = tracker.step(meas.pose, horizon, None if observer_name == "none" else estimate)
        step_times[k] = time.perf_counter() - tick
        applied = out.wheel_command
        times[k] = k * t_s
        log["pose"][k] = meas.pose
        log["reference"][k] = horizon[0]
        log["wheel_command"][k] = applied
        log["disturbance"][k] = meas.disturbance_body
        log["estimate"][k] = estimate
        log["torque"][k] = out.mpc.torque
        log["torque_rate"][k] = out.mpc.torque_rate
        solve_times[k] = out.mpc.solve_time_s
        solved[k] = out.mpc.solved
        plant.step(applied, t_s)
    return RunLog(
        controller=controller,
        scenario=scenario.name,
        run_index=scenario.run_index,
        time_s=times,
        solve_time_s=solve_times,
        step_time_s=step_times,
        solved=solved,
        wall_time_s=time.perf_counter() - started,
        **log,
    )
