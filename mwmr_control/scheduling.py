"""Real-time scheduling of the nodes (SCHED_FIFO): one policy for ``mwmr sim --rt-priority`` and the
real-base launch file's ``rt_priority``.

The nodes on the real-time odometry -> command path (plant or base driver, reference, MPC) run at the
given priority; the observer and the recorder run ``OFF_PATH_PRIORITY_STEP`` lower: the MPC uses the
newest estimate, so neither is on that path (benchmarks/bench_latency.py --rt-priority: median 0.73-1.00 ms
above the floor, against 1.14-1.15 ms with every node at the same priority).
"""

from __future__ import annotations

from mwmr_control.validation import ConfigError

#: Highest SCHED_FIFO priority a node may take (99 is the kernel's own threads').
MAX_FIFO_PRIORITY = 98
#: Nodes off the odometry -> command path run this many priority steps lower.
OFF_PATH_PRIORITY_STEP = {"observer_node": 10, "recorder_node": 10}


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
