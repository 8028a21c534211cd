"""Process entry helpers: start a node, spin it, and exit cleanly on Ctrl-C, SIGTERM or shutdown."""

from __future__ import annotations

import os
import signal
import sys
import threading
import traceback
from pathlib import Path
from typing import Callable

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from mwmr_control.share import load_yaml_mapping
from mwmr_control.validation import ConfigError

#: How long one executor wait lasts: the loop notices a stop request within this time [s].
SPIN_TIMEOUT_S = 0.05


def run_node(name: str, factory: Callable[[], Node], argv: list[str] | None = None) -> int:
    """Create the node with ``factory`` and spin until shutdown; return the exit code.

    * A configuration error (bad parameter, unknown key, broken YAML file) is
      one line on stderr and exit code 2.
    * SIGINT and SIGTERM only set a flag (rclpy's own handlers would shut the
      context down before the node could say goodbye); the loop notices within
      50 ms, the node's ``leave(reason)`` hook runs while the context is still
      alive (``mpc_node`` puts zero on every command output there), then the
      node is destroyed: exit code 0.
    * An exception escaping a callback also runs ``leave`` first, then exits 1
      with the traceback in the log.
    """
    argv = sys.argv if argv is None else argv
    problem = params_file_problem(argv)
    if problem is not None:
        print(f"{name}: refusing to start: {problem}", file=sys.stderr, flush=True)
        return 2
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:  # what rcl's own parser refuses (e.g. an empty list in a parameter file)
        print(f"{name}: refusing to start: {str(exc).splitlines()[0]}", file=sys.stderr, flush=True)
        return 2
    stop = _stop_on_signals()
    node = None
    code = 0
    reason = "shutdown requested"
    try:
        node = factory()
        executor = make_ros_executor(node)
        executor.add_node(node)
        while rclpy.ok() and not stop.is_set():
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        if stop.is_set():
            reason = f"signal {stop.signal_name}"
    except ConfigError as exc:
        print(f"{name}: refusing to start: {exc}", file=sys.stderr, flush=True)
        code = 2
    except ExternalShutdownException:
        pass
    except Exception as exc:  # noqa: BLE001 - last line of defence: stop the wheels, then report
        reason = f"unexpected {type(exc).__name__}"
        traceback.print_exc()
        code = 1
    finally:
        _exit_guard(lambda: code if getattr(node, "exit_code", None) is None else node.exit_code)
        leave = getattr(node, "leave", None)
        if leave is not None and rclpy.ok():
            try:
                leave(reason)
            except Exception:  # noqa: BLE001 - never let the goodbye mask the exit
                traceback.print_exc()
        exit_code = getattr(node, "exit_code", None)
        if exit_code is not None:
            code = exit_code
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - the context may already be gone
                pass
        if rclpy.ok():
            rclpy.try_shutdown()
    return code


#: ``MWMR_EXECUTOR=single`` falls back to rclpy's SingleThreadedExecutor (e.g. to rule the executor out).
EXECUTOR_ENV = "MWMR_EXECUTOR"


def make_ros_executor(node: Node | None = None):
    """rclpy's EventsExecutor (C++ event queue), or the SingleThreadedExecutor where that one is needed.

    Why: the SingleThreadedExecutor rebuilds its wait set in Python on every
    wake-up; per lockstep period that cost 4.3-7 ms against 0.12 ms of control
    work (benchmarks/bench_latency.py, README "Speed"). The EventsExecutor
    dispatches from a C++ queue: lockstep 11.1 s -> 7.3 s for the 160 s
    rectangle, same trajectory.

    The SingleThreadedExecutor is used with ``MWMR_EXECUTOR=single``, and for
    a ``node`` that runs on sim time (``use_sim_time``) with a timer on the
    ROS clock (real-time mode under Gazebo or ``mwmr replay --clock``): a
    precaution, since that mode needs no speed. Seen once: rclpy's
    experimental EventsExecutor, spinning a node that published /clock itself
    at ~200x real time, fired a 0.1 s ROS-clock timer every 0.02 s of clock
    time; across processes at 1x and 20x it kept time (test_sim_time.py, with
    either executor). Lockstep nodes use sim time but only steady timers, so
    they keep the EventsExecutor.
    """
    if os.environ.get(EXECUTOR_ENV, "events") == "single" or (node is not None and _has_sim_time_timer(node)):
        return SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor

    return EventsExecutor()


def _has_sim_time_timer(node: Node) -> bool:
    """True when the node uses sim time and has a timer on its ROS clock."""
    if not node.get_parameter("use_sim_time").value:
        return False
    return any(getattr(timer, "clock", None) is not None and timer.clock.clock_type == ClockType.ROS_TIME
               for timer in node.timers)


class _StopFlag(threading.Event):
    signal_name = ""


def _stop_on_signals() -> _StopFlag:
    """SIGINT and SIGTERM set the returned flag (and name the signal)."""
    flag = _StopFlag()

    def handler(signum: int, frame: object) -> None:  # noqa: ARG001 - signal API
        flag.signal_name = signal.Signals(signum).name
        flag.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)
    return flag


def params_file_problem(argv: list[str]) -> str | None:
    """One line naming the file and line of the first unreadable ``--params-file``, or None."""
    for i, arg in enumerate(argv[:-1]):
        if arg != "--params-file":
            continue
        path = argv[i + 1]
        try:
            load_yaml_mapping(Path(path), "parameter")
        except ConfigError as exc:
            return str(exc)
    return None


def _exit_guard(code: Callable[[], int], grace_s: float = 10.0) -> None:
    """End the process after ``grace_s`` if node teardown or the DDS shutdown at exit hangs.

    Seen rarely under load: a node that had stopped spinning did not exit for
    30 s. The recorder closes its file within the grace time, so nothing is lost.
    """

    def force_exit() -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code())

    timer = threading.Timer(grace_s, force_exit)
    timer.daemon = True
    timer.start()


def steady_timer(node: Node, period_s: float, callback: Callable[[], None]):
    """A wall-clock (steady) timer: it fires even when the node uses sim time and /clock is paused."""
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def request_shutdown(node: Node, code: int = 0) -> None:
    """Ask the spin loop to end (used by the plant when its run is over)."""
    node.exit_code = code  # type: ignore[attr-defined]
    rclpy.try_shutdown()
