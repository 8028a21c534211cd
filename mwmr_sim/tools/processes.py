"""Child processes for the ROS tools: private DDS domain, logs to files, no orphans."""

from __future__ import annotations

import ctypes
import functools
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from mwmr_control.share import dds_profile_env

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child before exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass
    os.setpgrp()  # Ctrl-C in the terminal reaches the tool, which stops the children in order


def private_ros_env(domain_id: int | None = None) -> dict[str, str]:
    """Environment for a simulation that cannot reach a real robot on the network.

    ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` keeps discovery on this machine
    and a private ``ROS_DOMAIN_ID`` (from the process id unless given) keeps
    it apart from other runs on this machine. The shipped Fast DDS profile
    (``config/dds/fastdds_discovery.xml``, discovery timing only) applies
    unless ``FASTRTPS_DEFAULT_PROFILES_FILE`` names another.
    """
    env = dict(os.environ)
    if domain_id is None:
        domain_id = int(env.get("ROS_DOMAIN_ID", "")) if env.get("ROS_DOMAIN_ID", "").isdigit() else \
            100 + os.getpid() % 100
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    return dds_profile_env(env)  # all participants found within ~1 s, not 3.5 s (config/dds)


@dataclass
class Child:
    """A node process and its log file."""

    name: str
    process: subprocess.Popen
    log_path: Path
    log: IO = field(repr=False)

    def alive(self) -> bool:
        return self.process.poll() is None

    def tail(self, lines: int = 15) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


def start_child(name: str, argv: list[str], env: dict[str, str], log_dir: Path,
                fifo_priority: int | None = None, niceness: int = 0) -> Child:
    """Start ``argv`` with its stdout and stderr in ``log_dir/<name>.log``.

    With ``fifo_priority`` the process starts under SCHED_FIFO at that priority, with ``niceness`` at that
    nice value (both set before exec, so every thread it creates, DDS's included, inherits them); check
    :func:`fifo_permitted` first.
    """
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{name}.log"
    log = open(log_path, "w")
    process = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                               preexec_fn=functools.partial(_child_setup, fifo_priority, niceness))
    return Child(name, process, log_path, log)


def _child_setup(fifo_priority: int | None, niceness: int) -> None:  # runs in the child before exec
    _die_with_parent()
    if niceness:
        os.nice(niceness)
    if fifo_priority is not None:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))


def fifo_permitted(priority: int) -> str | None:
    """None when this user may run a process under SCHED_FIFO at ``priority``; else why not (one line)."""
    probe = subprocess.run([sys.executable, "-c", "import os, sys; os.sched_setscheduler(0, os.SCHED_FIFO, "
                            f"os.sched_param({int(priority)}))"], capture_output=True, text=True)
    if probe.returncode == 0:
        return None
    return (probe.stderr.strip().splitlines() or ["failed"])[-1]


def scheduling_of(pid: int) -> str:
    """``"SCHED_FIFO 20"`` / ``"SCHED_OTHER nice 10"``: how a running process is scheduled."""
    policy = os.sched_getscheduler(pid)
    if policy == os.SCHED_FIFO:
        return f"SCHED_FIFO {os.sched_getparam(pid).sched_priority}"
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_RR: "SCHED_RR", os.SCHED_BATCH: "SCHED_BATCH",
             os.SCHED_IDLE: "SCHED_IDLE"}
    return f"{names.get(policy, str(policy))} nice {os.getpriority(os.PRIO_PROCESS, pid)}"


def node_command(module: str, params_files: list[Path], extra: list[str] = ()) -> list[str]:
    """``python -m <module> --ros-args --params-file ...`` with this interpreter."""
    argv = [sys.executable, "-m", module, "--ros-args"]
    for path in params_files:
        argv += ["--params-file", str(path)]
    return argv + list(extra)


def stop_children(children: list[Child], timeout_s: float = 10.0) -> None:
    """SIGINT every live child, then SIGTERM, then SIGKILL; close the logs."""
    for sig, wait in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
        live = [c for c in children if c.alive()]
        if not live:
            break
        for child in live:
            try:
                child.process.send_signal(sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and any(c.alive() for c in live):
            time.sleep(0.05)
    for child in children:
        try:
            child.process.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            pass
        child.log.close()
