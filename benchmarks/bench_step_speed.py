"""Benchmark: the per-step cost of the controller's parts over the case-1 run (AVPSMO-MPC, 1600 steps).

Prints, for one run of this script, the median and p99 of

* ``TrackingController.step`` (MPC + nominal wheel speeds + compensation + limits),
* ``reference.horizon`` (the ``Np + 1`` reference states the MPC needs per step),
* ``observer.update`` (AVPSMO, :mod:`mwmr_control.observers`, used read-only),
* the control step as the README defines it (``observer.update`` + ``TrackingController.step``),
* OSQP's own solve time (``info.solve_time``).

The inputs are those of the case-1 closed loop (``mwmr_sim.batch.run_closed_loop``):
each repeat replays them in the loop's order (observer, reference, tracker) with a fresh
observer, reference and tracker, so every step sees the state it has in the real run; the
plant is not timed. The replayed commands are compared with the closed loop's (max |diff|),
which checks that the implementation timed is the one that ran.

``--impl PACKAGE`` times another copy of ``tracker``/``reference`` (e.g. a baseline kept
outside the repo, ``--path DIR`` added to ``sys.path``); ``--compare PACKAGE`` times the
repo and that baseline in alternating repeats, so both see the same machine load (the
2-core CI machine is shared: quote medians, note the load printed at start and end).

Run: ``.venv/bin/python benchmarks/bench_step_speed.py [--repeats 10] [--compare h7old --path /work/notes/h7_old]``.
Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mwmr_control.frames import NS_PER_S  # noqa: E402
from mwmr_control.observers import make_observer  # noqa: E402
from mwmr_sim.batch import run_closed_loop  # noqa: E402
from mwmr_sim.scenario import Scenario, load_scenario  # noqa: E402

PARTS = ("tracker.step", "reference.horizon", "observer.update", "control step", "OSQP solve")


@dataclass
class CaseInputs:
    """What the case-1 closed loop fed the controller at each step (and what it commanded)."""

    poses: list[np.ndarray]
    wheel_inputs: list[np.ndarray]
    observer_dt: list[float | None]  # None: no new odometry at this step (the estimate is held)
    commands: np.ndarray  # (N, 4) the closed loop's wheel commands [rad/s]


@dataclass
class Timings:
    """Per-step wall times [s] of each part, over all repeats."""

    parts: dict[str, list[float]] = field(default_factory=lambda: {name: [] for name in PARTS})
    max_command_difference: float = 0.0
    unsolved_steps: int = 0


def record_case(scenario: Scenario) -> CaseInputs:
    """Run the closed loop once and keep its inputs to the controller."""
    log = run_closed_loop(scenario, "avpsmo")
    stamps = np.round(log.measurement_time_s * NS_PER_S).astype(np.int64)
    dts: list[float | None] = []
    previous = None
    for stamp in stamps.tolist():
        if stamp == previous:
            dts.append(None)
        else:
            dts.append(scenario.sample_time_s if previous is None else (stamp - previous) / NS_PER_S)
        previous = stamp
    return CaseInputs([p.copy() for p in log.measured_pose], [w.copy() for w in log.observer_wheel_input], dts,
                      log.wheel_command.copy())


def implementation(package: str) -> tuple[object, object]:
    """``(tracker module, reference module)`` of a package with the core's layout."""
    return importlib.import_module(f"{package}.tracker"), importlib.import_module(f"{package}.reference")


def build_reference(scenario: Scenario, reference_module: object) -> object:
    """The scenario's reference, rebuilt with ``reference_module``'s class (the repo's is returned as is)."""
    ref = scenario.reference
    cls = getattr(reference_module, type(ref).__name__)
    if isinstance(ref, cls):
        return ref
    return cls(ref.start_pose, ref.segments)


def time_repeat(scenario: Scenario, case: CaseInputs, package: str, timings: Timings) -> None:
    """One replay of the case with a fresh observer, reference and tracker from ``package``."""
    tracker_module, reference_module = implementation(package)
    observer = make_observer("avpsmo", scenario.robot, scenario.observers["avpsmo"])
    if scenario.loop.observer_initial_pose is not None:
        observer.reset(np.asarray(scenario.loop.observer_initial_pose, dtype=float))
    reference = build_reference(scenario, reference_module)
    tracker = tracker_module.TrackingController(scenario.mpc, scenario.robot, scenario.limits)
    t_s, np_ = scenario.sample_time_s, scenario.mpc.prediction_horizon
    clock = time.perf_counter
    parts = timings.parts
    estimate = np.zeros(3)
    for k, (pose, wheels, dt) in enumerate(zip(case.poses, case.wheel_inputs, case.observer_dt)):
        start = clock()
        if dt is not None:
            estimate = observer.update(pose, wheels, dt)
        observed = clock()
        horizon = reference.horizon(k * t_s, np_, t_s)
        referenced = clock()
        out = tracker.step(pose, horizon, estimate)
        stepped = clock()
        parts["observer.update"].append(observed - start)
        parts["reference.horizon"].append(referenced - observed)
        parts["tracker.step"].append(stepped - referenced)
        parts["control step"].append(stepped - referenced + observed - start)
        if out.mpc is not None and out.mpc.solved:
            parts["OSQP solve"].append(out.mpc.solve_time_s)
        else:
            timings.unsolved_steps += 1
        difference = float(np.max(np.abs(out.wheel_command - case.commands[k])))
        timings.max_command_difference = max(timings.max_command_difference, difference)


def print_table(title: str, timings: Timings, steps: int) -> None:
    print(f"\n{title}")
    print(f"  {'part':20s} {'median [ms]':>12s} {'p99 [ms]':>10s} {'samples':>8s}")
    for name in PARTS:
        values = np.asarray(timings.parts[name]) * 1e3
        if values.size:
            print(f"  {name:20s} {np.median(values):12.4f} {np.percentile(values, 99):10.4f} {values.size:8d}")
    print(f"  replayed vs closed-loop wheel command: max |diff| {timings.max_command_difference:.2e} rad/s over "
          f"{steps} steps per repeat; steps without a solved QP: {timings.unsolved_steps}")


def load_line() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f}, {five:.2f}, {fifteen:.2f} on {os.cpu_count()} cores"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=10, help="replays of the 1600-step case per implementation")
    parser.add_argument("--impl", default="mwmr_control", help="package whose tracker/reference are timed")
    parser.add_argument("--compare", default=None, help="a second package, timed in alternating repeats")
    parser.add_argument("--path", action="append", default=[],
                        help="directory added to sys.path (for --impl/--compare)")
    args = parser.parse_args()
    for extra in reversed(args.path):
        sys.path.insert(0, str(Path(extra).resolve()))
    import osqp

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}, osqp {osqp.__version__}")
    print(f"start: {load_line()}")
    scenario = load_scenario("rectangle")
    case = record_case(scenario)
    packages = [args.impl] + ([args.compare] if args.compare else [])
    timings = {package: Timings() for package in packages}
    for package in packages:  # one untimed pass each: imports, first OSQP setup, caches
        time_repeat(scenario, case, package, Timings())
    for _ in range(args.repeats):
        for package in packages:
            time_repeat(scenario, case, package, timings[package])
    print(f"end:   {load_line()}")
    steps = len(case.poses)
    for package in packages:
        print_table(f"{package}: case 1 (rectangle, AVPSMO-MPC), {args.repeats} x {steps} steps", timings[package],
                    steps)
    if args.compare:
        print(f"\nratio {args.compare} / {args.impl} (medians):")
        for name in PARTS:
            a, b = (np.median(timings[p].parts[name]) for p in (args.impl, args.compare))
            print(f"  {name:20s} {b / a:6.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
