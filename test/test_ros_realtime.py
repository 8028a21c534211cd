"""Real-time mode: the observer process dies mid-run and comes back."""

from __future__ import annotations

import signal

import numpy as np
import pytest

from conftest import next_domain_id

pytest.importorskip("rclpy")

from mwmr_control.nodes.conversions import contract_qos, odometry_to_arrays  # noqa: E402


def test_mpc_keeps_tracking_without_the_observer_and_resumes_compensation(node_processes, probe_factory):
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry

    domain = next_domain_id()
    common = ("-p", "lockstep:=false")
    node_processes("mwmr_sim.nodes.plant_node", *common, "-p", "scenario:=s_shape", "-p", "run_index:=10",
                   domain_id=domain)
    node_processes("mwmr_control.nodes.reference_node", *common, "-p", "scenario:=s_shape",
                   domain_id=domain)
    node_processes("mwmr_control.nodes.mpc_node", *common, domain_id=domain)
    observer = node_processes("mwmr_control.nodes.observer_node", *common, domain_id=domain, name="observer_a")
    probe = probe_factory(domain)
    qos = contract_qos(False)
    state = {"compensation": [], "odom": None, "ref": None, "errors": []}

    def on_diag(msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name == "mpc_node: step" and "compensation" in values:
                state["compensation"].append(values["compensation"])

    def on_odom(msg):
        state["odom"] = odometry_to_arrays(msg)[1]
        if state["ref"] is not None:
            state["errors"].append(float(np.hypot(*(state["odom"][:2] - state["ref"][:2]))))

    def on_ref(msg):
        state["ref"] = odometry_to_arrays(msg)[1]

    probe.node.create_subscription(DiagnosticArray, "mpc/status", on_diag, qos)
    probe.node.create_subscription(Odometry, "odom", on_odom, qos)
    probe.node.create_subscription(Odometry, "reference/odom", on_ref, qos)
    nodes = {"plant_node", "reference_node", "mpc_node", "observer_node"}
    assert probe.spin_until(lambda: nodes <= set(probe.node.get_node_names()), 30.0)
    # Compensated tracking, converged.
    assert probe.spin_until(lambda: state["compensation"][-20:].count("on") == 20 and len(state["errors"]) > 80,
                            40.0), observer.output()
    assert max(state["errors"][-20:]) < 0.1
    # The observer dies: within the estimate timeout (0.5 s) the MPC runs uncompensated and says so.
    observer.stop(signal.SIGKILL)
    n_before = len(state["compensation"])
    assert probe.spin_until(lambda: state["compensation"][n_before:].count("off") >= 20, 20.0)
    errors_without = state["errors"][-20:]
    assert max(errors_without) < 0.2  # still tracking (plain MPC), not stopped
    # A new observer process: compensation resumes.
    node_processes("mwmr_control.nodes.observer_node", *common, domain_id=domain, name="observer_b")
    n_restart = len(state["compensation"])
    assert probe.spin_until(lambda: state["compensation"][n_restart:].count("on") >= 20, 40.0)
