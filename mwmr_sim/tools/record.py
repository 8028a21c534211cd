"""``mwmr record``: record ROS 2 topics to MCAP in rosbag2's layout (runs ``recorder_node``).

Records from the current ROS domain until Ctrl-C / SIGTERM (or ``--duration``),
then writes the summary. Never overwrites a file.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from pathlib import Path

from mwmr_sim.ros_yaml import ros_string_list


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mwmr record", description=__doc__.split("\n\n")[0].split(": ", 1)[1],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--out", "-o", type=Path, required=True, help="MCAP file to create")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--topics", nargs="+", default=[], help="topics to record")
    group.add_argument("--all", action="store_true", help="record every topic, including ones that appear later")
    parser.add_argument("--exclude", nargs="*", default=["/rosout", "/parameter_events"], help="never record these")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd", help="chunk compression")
    parser.add_argument("--chunk-size", type=int, default=256 * 1024, help="close a chunk at this size [bytes]")
    parser.add_argument("--flush-period", type=float, default=0.5,
                        help="close the open chunk at least this often [s] (bounds loss on a crash)")
    parser.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: Ctrl-C)")
    parser.add_argument("--use-sim-time", action="store_true", help="log times from /clock")
    parser.add_argument("--metadata", type=Path, action="append", default=[],
                        help="YAML file stored as MCAP metadata (repeatable)")
    return parser



def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.out.exists():
        print(f"mwmr record: {args.out} exists; it is never overwritten", file=sys.stderr)
        return 2
    metadata = {f"file:{p.name}": {"path": str(p), "text": p.read_text()} for p in args.metadata}
    import rclpy

    from mwmr_control.nodes.runtime import run_node
    from mwmr_sim.nodes.recorder_node import RecorderNode

    ros_args = ["mwmr-record", "--ros-args", "-p", f"output:={args.out}",
                "-p", f"topics:={ros_string_list([] if args.all else args.topics)}",
                "-p", f"exclude:={ros_string_list(args.exclude)}",
                "-p", f"compression:={args.compression}", "-p", f"chunk_size_bytes:={int(args.chunk_size)}",
                "-p", f"flush_period_s:={float(args.flush_period)}",
                "-p", f"use_sim_time:={'true' if args.use_sim_time else 'false'}"]
    if metadata:
        ros_args += ["-p", f"metadata_json:={json.dumps(json.dumps(metadata))}"]
    if args.duration > 0:
        timer = threading.Timer(args.duration, rclpy.try_shutdown)
        timer.daemon = True
        timer.start()
    return run_node("recorder_node", RecorderNode, ros_args)


if __name__ == "__main__":
    sys.exit(main())
