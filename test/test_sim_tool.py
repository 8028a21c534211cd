"""mwmr sim as a process supervisor: a dying node or Ctrl-C stops everything, no orphans."""

from __future__ import annotations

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
