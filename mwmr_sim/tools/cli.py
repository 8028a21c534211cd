"""``mwmr``: one command for the package's tools.

Each sub-command lives in its own module with its own ``--help``; this file
only dispatches, importing lazily so ``mwmr experiment`` never loads rclpy.
"""

from __future__ import annotations

import importlib
import sys

COMMANDS = {
    "params": ("mwmr_sim.tools.params", "a node's parameters (type, default, unit, range) or a complete YAML file"),
    "experiment": ("mwmr_sim.tools.experiment", "batch runs without ROS: metrics.json, CSVs, figures"),
    "sim": ("mwmr_sim.tools.sim", "start the four ROS 2 nodes as processes and run a scenario (optionally record MCAP)"),
    "record": ("mwmr_sim.tools.record", "record ROS 2 topics to an MCAP file (rosbag2 layout)"),
    "replay": ("mwmr_sim.tools.replay", "play an MCAP log back onto ROS 2 topics"),
    "report": ("mwmr_sim.tools.report", "metrics, CSV and figures from an MCAP log; re-run an observer offline"),
    "view": ("mwmr_sim.tools.view", "serve the running system or a log to Foxglove (WebSocket) for a live look"),
    "identify": ("mwmr_sim.tools.identify", "calibrate a base from a log: wheel radius, L + l, wheel-drive dynamics"),
    "tune": ("mwmr_sim.tools.tune", "tune observer gains (and MPC weights) with optuna; --fair: equal-budget comparison"),
}

USAGE = "usage: mwmr {" + ",".join(COMMANDS) + "} [options]   (mwmr COMMAND --help for details)\n\n" + "\n".join(
    f"  {name:<11} {text}" for name, (_, text) in COMMANDS.items()
)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"mwmr: unknown command {name!r}\n\n{USAGE}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    try:
        return int(module.main(rest) or 0)
    except BrokenPipeError:  # `mwmr params mpc_node | head`: the reader left, nothing more to say
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
