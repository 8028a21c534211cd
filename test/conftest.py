"""Shared helpers for tests that start real ROS 2 processes.

Every multi-process test gets its own ROS_DOMAIN_ID and discovery restricted to
localhost, and waits for discovery explicitly (graph or matched counts), never
for a fixed sleep.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import pytest

from mwmr_control.share import dds_profile_env

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
os.environ.update(dds_profile_env(dict(os.environ)))  # as mwmr sim: the shipped discovery-timing profile

REPO = Path(__file__).resolve().parent.parent
_DOMAINS = itertools.count()


def next_domain_id() -> int:
    """A domain id unique within this test session (and unlikely to clash with a parallel one)."""
    return 120 + (os.getpid() * 7 + next(_DOMAINS)) % 100


class NodeProcess:
    """A node started as its own process, with its output in a file."""

    def __init__(self, argv: list[str], domain_id: int, log_path: Path) -> None:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1")
        self.log_path = log_path
        self._log = open(log_path, "w")
        self.process = subprocess.Popen(argv, env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL)

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        if self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._log.close()
        return self.process.returncode


@pytest.fixture
def node_processes(tmp_path):
    """Start node processes; all are stopped at the end of the test."""
    started: list[NodeProcess] = []

    def start(module: str, *ros_args: str, domain_id: int, name: str | None = None) -> NodeProcess:
        argv = [sys.executable, "-m", module, "--ros-args", *ros_args]
        proc = NodeProcess(argv, domain_id, tmp_path / f"{name or module.rsplit('.', 1)[-1]}_{len(started)}.log")
        started.append(proc)
        return proc

    yield start
    for proc in started:
        proc.stop()


class Probe:
    """An rclpy node in the test process, in its own context and domain."""

    def __init__(self, domain_id: int, name: str = "test_probe") -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return predicate()

    def call(self, client, request, attempts: int = 3, timeout_s: float = 5.0):
        """An idempotent service call, asked again when no answer comes within ``timeout_s``.

        Just after discovery the server's response writer may not have matched this client's
        response reader yet (``service_is_ready`` sees only the client's side), and the answer is
        lost: a DDS race that ``ros2 param set`` shows too. Only for calls that may be repeated.
        """
        for _ in range(attempts):
            future = client.call_async(request)
            if self.spin_until(future.done, timeout_s):
                return future.result()
            client.remove_pending_request(future)
        raise AssertionError(f"no answer from {client.srv_name} in {attempts} x {timeout_s} s")

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


@pytest.fixture
def probe_factory():
    probes: list[Probe] = []

    def make(domain_id: int, name: str = "test_probe") -> Probe:
        probe = Probe(domain_id, name)
        probes.append(probe)
        return probe

    yield make
    for probe in probes:
        probe.close()


def mwmr(*args: str, timeout: float = 600.0, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run the mwmr command (this interpreter) and capture its output."""
    return subprocess.run([sys.executable, "-m", "mwmr_sim.tools.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ, **(env or {})), cwd=REPO)
