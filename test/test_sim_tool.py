"""mwmr sim as a process supervisor: a dying node or Ctrl-C stops everything, no orphans."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import REPO, next_domain_id

pytest.importorskip("rclpy")


def children_of(pid: int) -> dict[int, str]:
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == pid:
                out[int(entry.name)] = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, ValueError):
            continue
    return out


def start_sim(tmp_path: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mwmr_sim.tools.cli", "sim", "--duration", "600", "--out",
                             str(tmp_path / "out"), "--domain-id", str(next_domain_id()), "--quiet", "--no-plots"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_nodes(sim: subprocess.Popen, count: int = 5, timeout: float = 60.0) -> dict[int, str]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kids = {p: c for p, c in children_of(sim.pid).items() if "_node" in c}
        if len(kids) >= count:
            return kids
        time.sleep(0.1)
    raise AssertionError(f"only {children_of(sim.pid)} started")


def gone(pids, timeout: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not any(Path(f"/proc/{p}").exists() and "Z" not in Path(f"/proc/{p}/stat").read_text().split()[2]
                   for p in pids):
            return True
        time.sleep(0.1)
    return False


def test_a_dying_node_stops_the_run_and_is_named(tmp_path):
    sim = start_sim(tmp_path)
    kids = wait_for_nodes(sim)
    mpc = next(p for p, c in kids.items() if "mpc_node" in c)
    time.sleep(1.0)
    os.kill(mpc, signal.SIGKILL)
    _, stderr = sim.communicate(timeout=60)
    assert sim.returncode != 0
    assert "mpc_node exited" in stderr
    assert gone(kids)


def test_ctrl_c_stops_every_child(tmp_path):
    sim = start_sim(tmp_path)
    kids = wait_for_nodes(sim)
    time.sleep(1.0)
    sim.send_signal(signal.SIGINT)
    _, stderr = sim.communicate(timeout=60)
    assert sim.returncode == 130
    assert "Traceback" not in stderr
    assert gone(kids)


def run_sim(tmp_path: Path, *extra: str, timeout: float = 180.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mwmr_sim.tools.cli", "sim", "--out", str(tmp_path / "out"),
                           "--domain-id", str(next_domain_id()), "--quiet", "--no-plots", *extra],
                          cwd=REPO, capture_output=True, text=True, timeout=timeout)


def test_realtime_sim_runs_to_the_end(tmp_path):
    # Real time: the reference node runs on its timer and never subscribes to odom; discovery must not wait for it.
    result = run_sim(tmp_path, "--realtime", "--duration", "3")
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert "real-time factor" in result.stdout and (tmp_path / "out" / "metrics.json").exists()
    # The plant waits for /sim/start, so the log holds the run from its first command (a ramp from rest), and
    # the acceleration limit is checked over the real interval between samples: no violation is counted.
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())["per_run"][0]
    assert metrics["constraint_violations"] == 0, metrics
    # Real time publishes each step's status T/4 after its command: every step still has one, stamped like it.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    stamps: dict[str, list[int]] = {"/odom": [], "/wheel_commands": [], "/mpc/status": []}
    with open(tmp_path / "out" / "run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, msg in reader.iter_decoded_messages(topics=list(stamps)):
            stamps[channel.topic].append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    # From the first step that answers an odometry sample (before it: the MPC's brakes while it waits for the
    # plant, some sent before the recorder had matched the MPC).
    start = min(set(stamps["/odom"]) & set(stamps["/wheel_commands"]))
    commands = [s for s in stamps["/wheel_commands"] if s >= start]
    statuses = [s for s in stamps["/mpc/status"] if s >= start]
    # The goodbye zero has no status; every other command has one, with its stamp.
    assert set(statuses) <= set(commands) and len(statuses) >= len(commands) - 1 > 20, (len(statuses), len(commands))
    # Read back from the running processes: the nodes off the command's path yield the CPU (nice 19).
    line = next(x for x in result.stdout.splitlines() if x.startswith("[mwmr sim] scheduling:"))
    for node, nice in [("plant_node", 0), ("reference_node", 0), ("mpc_node", 0), ("observer_node", 19),
                       ("recorder_node", 19)]:
        assert f"{node} SCHED_OTHER nice {nice}" in line, line


@pytest.mark.parametrize("extra, message", [
    (("--rt-priority", "20"), "without --realtime"),
    (("--realtime", "--rt-priority", "99"), "allowed 1 to 98"),
    (("--realtime", "--rt-priority", "0"), "allowed 1 to 98"),
])
def test_rt_priority_refuses_what_it_cannot_do(tmp_path, extra, message):
    result = run_sim(tmp_path, "--duration", "3", *extra, timeout=60.0)
    assert result.returncode == 2 and message in result.stderr, result.stderr[-2000:]
    assert not (tmp_path / "out" / "logs").exists()  # nothing started


def test_rt_priority_runs_the_nodes_under_sched_fifo(tmp_path):
    from mwmr_sim.tools.processes import fifo_permitted

    refused = fifo_permitted(20)
    if refused is not None:
        pytest.skip(f"SCHED_FIFO not permitted here: {refused}")
    result = run_sim(tmp_path, "--realtime", "--rt-priority", "20", "--duration", "3")
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    line = next(x for x in result.stdout.splitlines() if x.startswith("[mwmr sim] scheduling:"))
    # Read back from the running processes: the loop's path at 20, the observer and the recorder 10 lower.
    for node, priority in [("plant_node", 20), ("reference_node", 20), ("mpc_node", 20), ("observer_node", 10),
                           ("recorder_node", 10)]:
        assert f"{node} SCHED_FIFO {priority}" in line, line
