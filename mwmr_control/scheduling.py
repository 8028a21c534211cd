"""Scheduling of the nodes in real time: one policy for ``mwmr sim --realtime`` (and ``--rt-priority``),
benchmarks/bench_latency.py and the real-base launch file's ``rt_priority``.

The nodes on the real-time odometry -> command path (plant or base driver, reference, MPC) run at the
normal priority, or at the given SCHED_FIFO priority; the observer and the recorder are off that path (the
MPC uses the newest estimate) and yield to it:

* under the normal scheduler (CFS) at nice ``OFF_PATH_NICENESS`` (19). At the odometry instant on 2 cores
  the observer's and the recorder's work would otherwise share the CPUs with the MPC's step;
  bench_latency.py, odometry stamp -> wheel command, median above the floor: +0.52 ms with both at
  nice 0 (recorder 10), +0.38 and +0.41 ms at 19 (2026-12-18, one session);
* under SCHED_FIFO ``OFF_PATH_PRIORITY_STEP`` (10) priorities lower (bench_latency.py --rt-priority: median
  0.73-1.00 ms above the floor, against 1.14-1.15 ms with every node at the same priority, 2026-12-14).

Lockstep runs keep every node at the normal priority: there the MPC waits for the observer's estimate.
"""

from __future__ import annotations

from mwmr_control.validation import ConfigError

#: Highest SCHED_FIFO priority a node may take (99 is the kernel's own threads').
MAX_FIFO_PRIORITY = 98
#: Nodes off the odometry -> command path run this many priority steps lower (SCHED_FIFO).
OFF_PATH_PRIORITY_STEP = {"observer_node": 10, "recorder_node": 10}
#: Largest nice value (the lowest priority under the normal scheduler).
MAX_NICENESS = 19
#: Nodes off the odometry -> command path run at this nice value (real time under the normal scheduler).
OFF_PATH_NICENESS = {"observer_node": MAX_NICENESS, "recorder_node": MAX_NICENESS}


def fifo_priority(node: str, priority: int, what: str = "--rt-priority") -> int:
    """SCHED_FIFO priority of ``node`` when the loop runs at ``priority`` (1..MAX_FIFO_PRIORITY).

    Raises
    ------
    ConfigError
        Naming ``what``, the value and the allowed range.
    """
    if not 1 <= priority <= MAX_FIFO_PRIORITY:
        raise ConfigError(f"{what} {priority} is invalid: allowed 1 to {MAX_FIFO_PRIORITY} (SCHED_FIFO "
                          "priorities; 99 is the kernel's own)")
    return max(1, priority - OFF_PATH_PRIORITY_STEP.get(node, 0))


def checked_niceness(value: int, what: str) -> int:
    """``value`` as a nice increment (0..MAX_NICENESS: a node may lower its priority, never raise it).

    Raises
    ------
    ConfigError
        Naming ``what``, the value and the allowed range.
    """
    if not 0 <= value <= MAX_NICENESS:
        raise ConfigError(f"{what} {value} is invalid: allowed 0 to {MAX_NICENESS}")
    return value
