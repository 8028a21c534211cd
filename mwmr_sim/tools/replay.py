"""``mwmr replay FILE``: play an MCAP log back onto ROS 2 topics (runs ``replay_node``).

Plays into the current ROS domain (``ROS_DOMAIN_ID``), so real nodes can
listen. Exit code 1 with a one-line error for a missing file, a file that is
not MCAP, or a damaged one (whose readable part is still played).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mwmr_sim.ros_yaml import ros_string_list

from mwmr_sim.mcap_io import LogError, open_log


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mwmr replay", description=__doc__.split("\n\n")[0].split(": ", 1)[1],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("file", type=Path, help="MCAP log, or a rosbag2 folder (metadata.yaml and split .mcap files)")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed, x real time")
    parser.add_argument("--start", type=float, default=0.0, help="skip the first START seconds of the log")
    parser.add_argument("--end", type=float, default=-1.0, help="stop END seconds after the log's start (<0: end)")
    parser.add_argument("--topics", nargs="*", default=[], help="play only these topics")
    parser.add_argument("--exclude", nargs="*", default=[], help="never play these topics")
    parser.add_argument("--remap", nargs="*", default=[], metavar="FROM:=TO", help="rename topics")
    parser.add_argument("--loop", action="store_true", help="play again from the start at the end")
    parser.add_argument("--clock", action="store_true", help="publish /clock from the log times")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                        help="wait up to S seconds for subscribers before playing")
    return parser



def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        contents = open_log(args.file)
    except LogError as exc:
        print(f"mwmr replay: {exc}", file=sys.stderr)
        return 1
    damaged = not contents.complete
    if damaged:
        print(f"mwmr replay: {args.file}: {contents.describe()}; playing what is readable", file=sys.stderr)
    del contents
    from mwmr_sim.nodes.replay_node import ReplayNode
    from mwmr_control.nodes.runtime import run_node

    ros_args = ["mwmr-replay", "--ros-args",
                "-p", f"input:={args.file}", "-p", f"rate:={float(args.rate)}",
                "-p", f"start_offset_s:={float(args.start)}", "-p", f"end_offset_s:={float(args.end)}",
                "-p", f"topics:={ros_string_list(args.topics)}", "-p", f"exclude:={ros_string_list(args.exclude)}",
                "-p", f"remap:={ros_string_list(args.remap)}", "-p", f"loop:={'true' if args.loop else 'false'}",
                "-p", f"clock:={'true' if args.clock else 'false'}",
                "-p", f"wait_for_subscribers_s:={float(args.wait_for_subscribers)}"]
    code = run_node("replay_node", ReplayNode, ros_args)
    return 1 if damaged and code == 0 else code


if __name__ == "__main__":
    sys.exit(main())
