"""Benchmark: one control step, OSQP's own time, the same QP in cvxpy, and the case-2 Monte Carlo.

Prints figures; asserts nothing (speed is machine-dependent). Run with
``make bench`` or ``.venv/bin/python benchmarks/bench_control_step.py``.

* control step = ``observer.update`` + ``TrackingController.step`` (MPC,
  nominal wheel speeds, compensation, limits), timed per sample over a
  160 s rectangle run (1600 steps);
* OSQP's own solve time for the same steps (``info.solve_time``);
* the same QP written the way many Python users would, with cvxpy (a new
  ``Problem`` per step), solved on the same inputs: time and the largest
  difference of the first increment to ours;
* the whole case-2 Monte Carlo (30 runs x 6 controllers x 1600 steps) wall time, and the same on the
  ``realistic`` scenario (noise, 50 Hz delayed odometry, mismatch, drive limits, slip): timed nominal,
  realistic, nominal, so the ratio against the mean nominal wall is measured under the same load
  (target: realistic <= 1.5x nominal).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mwmr_control.frames import wrap_angle  # noqa: E402
from mwmr_control.mpc import ModelPredictiveController  # noqa: E402
from mwmr_control.observers import make_observer  # noqa: E402
from mwmr_control.tracker import TrackingController  # noqa: E402
from mwmr_sim.plant import MecanumPlant  # noqa: E402
from mwmr_sim.scenario import load_scenario  # noqa: E402


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def time_control_steps(repeats: int) -> tuple[list[float], list[float], list[tuple]]:
    """Per-step wall times [s] of observer + tracker, OSQP times, and captured QP inputs."""
    scenario = load_scenario("rectangle")
    t_s, np_ = scenario.sample_time_s, scenario.mpc.prediction_horizon
    step_times, osqp_times, captured = [], [], []
    for repeat in range(repeats):
        observer = make_observer("avpsmo", scenario.robot, scenario.observers["avpsmo"])
        tracker = TrackingController(scenario.mpc, scenario.robot, scenario.limits)
        plant = MecanumPlant(scenario.robot, scenario.plant, scenario.disturbance, scenario.initial_pose)
        applied = np.zeros(4)
        for k in range(scenario.steps):
            pose = plant.measure().pose
            horizon = scenario.reference.horizon(k * t_s, np_, t_s)
            if repeat == 0 and k % 8 == 0:
                captured.append((tracker.state(pose), horizon, tracker.mpc.previous_torque.copy()))
            start = time.perf_counter()
            estimate = observer.update(pose, applied, t_s)
            out = tracker.step(pose, horizon, estimate)
            step_times.append(time.perf_counter() - start)
            osqp_times.append(out.mpc.solve_time_s)
            applied = out.wheel_command
            plant.step(applied, t_s)
    return step_times, osqp_times, captured


def cvxpy_comparison(captured: list[tuple]) -> dict[str, float] | None:
    try:
        import cvxpy as cp
    except ImportError:
        print("cvxpy not installed: run 'scripts/setup.sh bench' for the side-by-side comparison")
        return None
    scenario = load_scenario("rectangle")
    config = scenario.mpc
    q_diag = np.tile(config.state_weights, config.prediction_horizon)
    p_diag = np.tile(config.input_rate_weights, config.control_horizon)
    nc = config.control_horizon
    e_bar = np.kron(np.tril(np.ones((nc, nc))), np.eye(4))
    u_lo, u_hi = np.tile(config.torque_min_n_m, nc), np.tile(config.torque_max_n_m, nc)
    du_lo, du_hi = np.tile(config.torque_rate_min_n_m, nc), np.tile(config.torque_rate_max_n_m, nc)
    solver = cp.CLARABEL if "CLARABEL" in cp.installed_solvers() else cp.OSQP
    ours_times, cvx_times, diffs = [], [], []
    for state, horizon, u_prev in captured:
        mpc = ModelPredictiveController(config, scenario.robot)
        mpc.previous_torque = u_prev.copy()
        mpc.step(state, horizon)  # first call sets OSQP up; time the warm (updated) path below
        mpc.previous_torque = u_prev.copy()
        start = time.perf_counter()
        result = mpc.step(state, horizon)
        ours_times.append(time.perf_counter() - start)
        # The same QP as a cvxpy user writes it, built from the same prediction matrices.
        mpc.previous_torque = u_prev.copy()
        start = time.perf_counter()
        x_free, z = mpc.prediction_matrices(state, horizon)
        ref = horizon[1:].copy()
        ref[:, 2] = state[2] + wrap_angle(ref[:, 2] - state[2])
        du = cp.Variable(z.shape[1])
        predicted = x_free + z @ du
        objective = cp.sum(cp.multiply(q_diag, cp.square(predicted - ref.reshape(-1)))) + \
            cp.sum(cp.multiply(p_diag, cp.square(du)))
        u_stack = np.tile(u_prev, nc)
        constraints = [e_bar @ du + u_stack <= u_hi, e_bar @ du + u_stack >= u_lo, du <= du_hi, du >= du_lo]
        problem = cp.Problem(cp.Minimize(objective), constraints)
        problem.solve(solver=solver)
        cvx_times.append(time.perf_counter() - start)
        diffs.append(float(np.max(np.abs(du.value[:4] - result.torque_rate))))
    return {"ours_median_ms": statistics.median(ours_times) * 1e3,
            "cvxpy_median_ms": statistics.median(cvx_times) * 1e3,
            "ratio": statistics.median(cvx_times) / statistics.median(ours_times),
            "max_abs_difference": max(diffs), "problems": len(captured), "solver": solver}


def monte_carlo_wall(scenario: str = "s_shape") -> float:
    from mwmr_sim.tools.experiment import build_parser, run_experiment

    import tempfile

    with tempfile.TemporaryDirectory() as out:
        args = build_parser().parse_args([scenario, "--controllers", "all", "--runs", "30", "--out", out,
                                          "--no-plots", "--quiet"])
        result = run_experiment(args)
    return float(result["wall_time_s"])


def realistic_against_nominal() -> tuple[list[float], float]:
    """Nominal, realistic, nominal Monte Carlo walls [s]: the nominal pair brackets the realistic run."""
    first = monte_carlo_wall("s_shape")
    realistic = monte_carlo_wall("realistic")
    second = monte_carlo_wall("s_shape")
    return [first, second], realistic


def _timed_run(task: tuple[str, str, int]) -> tuple[str, float, float]:
    from mwmr_sim.batch import run_closed_loop

    scenario_name, controller, run_index = task
    scenario = load_scenario(scenario_name, run_index)
    cpu, wall = time.process_time(), time.perf_counter()
    run_closed_loop(scenario, controller)
    return scenario_name, time.process_time() - cpu, time.perf_counter() - wall


def interleaved_monte_carlo(jobs: int) -> dict[str, tuple[float, float]]:
    """Both Monte Carlos in one pool, their runs interleaved, so machine load hits both alike.

    Returns ``{scenario: (summed run CPU time [s], summed run wall time [s])}``.
    """
    from concurrent.futures import ProcessPoolExecutor

    from mwmr_sim.batch import CONTROLLERS

    tasks = [(name, c, n) for n in range(1, 31) for c in CONTROLLERS for name in ("s_shape", "realistic")]
    totals = {"s_shape": [0.0, 0.0], "realistic": [0.0, 0.0]}
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for name, cpu, wall in pool.map(_timed_run, tasks, chunksize=2):
            totals[name][0] += cpu
            totals[name][1] += wall
    return {k: (v[0], v[1]) for k, v in totals.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="160 s runs timed (1600 steps each)")
    parser.add_argument("--skip-monte-carlo", action="store_true")
    parser.add_argument("--monte-carlo-only", action="store_true",
                        help="only the Monte Carlo walls (nominal, realistic, nominal)")
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}")
    if args.monte_carlo_only:
        print_realistic_ratio()
        return 0
    steps, osqp, captured = time_control_steps(args.repeats)
    print(f"control step (observer + MPC + compensation), {len(steps)} steps:")
    print(f"  median {statistics.median(steps) * 1e3:.3f} ms, p99 {percentile(steps, 99) * 1e3:.3f} ms "
          f"(target: median <= 0.12 ms)")
    print(f"  OSQP's own solve time: median {statistics.median(osqp) * 1e3:.4f} ms, p99 "
          f"{percentile(osqp, 99) * 1e3:.4f} ms")
    comparison = cvxpy_comparison(captured)
    if comparison:
        print(f"same QP in cvxpy ({comparison['solver']}, new Problem per step), {comparison['problems']} problems:")
        print(f"  ours (MPC.step, warm) median {comparison['ours_median_ms']:.3f} ms, cvxpy median "
              f"{comparison['cvxpy_median_ms']:.3f} ms: {comparison['ratio']:.1f}x faster (target >= 10x)")
        print(f"  largest |du_0 ours - du_0 cvxpy| = {comparison['max_abs_difference']:.2e} N m (target <= 1e-5)")
    if not args.skip_monte_carlo:
        print_realistic_ratio()
    return 0


def print_realistic_ratio() -> None:
    nominal, realistic = realistic_against_nominal()
    mean = statistics.mean(nominal)
    print(f"case-2 Monte Carlo, 180 runs x 1600 steps on {os.cpu_count()} processes: {nominal[0]:.1f} s and "
          f"{nominal[1]:.1f} s wall (target <= 30 s)")
    print(f"realistic case-2 Monte Carlo, same size, between them: {realistic:.1f} s wall, {realistic / mean:.2f}x "
          f"the mean nominal (target <= 1.5x)")
    totals = interleaved_monte_carlo(os.cpu_count() or 1)
    (n_cpu, n_wall), (r_cpu, r_wall) = totals["s_shape"], totals["realistic"]
    print(f"both interleaved in one pool (load-fair): nominal {n_cpu:.1f} s CPU / {n_wall:.1f} s run wall, realistic "
          f"{r_cpu:.1f} s CPU / {r_wall:.1f} s run wall: {r_cpu / n_cpu:.2f}x CPU, {r_wall / n_wall:.2f}x wall "
          f"(target <= 1.5x)")


if __name__ == "__main__":
    sys.exit(main())
