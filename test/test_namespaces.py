"""Two simulated robots in two namespaces on one domain, each tracking its own reference, with no cross-talk."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import next_domain_id

pytest.importorskip("rclpy")

from mwmr_control.nodes.conversions import contract_qos, odometry_to_arrays  # noqa: E402

ROBOTS = {"robot1": ("rectangle", 1), "robot2": ("s_shape", 5)}
MODULES = ("mwmr_sim.nodes.plant_node", "mwmr_control.nodes.reference_node", "mwmr_control.nodes.observer_node",
           "mwmr_control.nodes.mpc_node")


def test_two_robots_track_their_own_references(node_processes, probe_factory):
    from nav_msgs.msg import Odometry

    domain = next_domain_id()
    for ns, (scenario, run) in ROBOTS.items():
        for module in MODULES:
            args = ["-r", f"__ns:=/{ns}", "-p", "lockstep:=false"]
            if "plant" in module:
                args += ["-p", f"scenario:={scenario}", "-p", f"run_index:={run}"]
            elif "reference" in module:
                args += ["-p", f"scenario:={scenario}"]
            node_processes(module, *args, domain_id=domain, name=f"{ns}_{module.rsplit('.', 1)[-1]}")
    probe = probe_factory(domain)
    qos = contract_qos(False)
    errors: dict[str, list[float]] = {ns: [] for ns in ROBOTS}
    latest: dict[str, dict[str, np.ndarray]] = {ns: {} for ns in ROBOTS}
    references: dict[str, list[np.ndarray]] = {ns: [] for ns in ROBOTS}

    def listen(ns: str, topic: str):
        def on(msg):
            latest[ns][topic] = odometry_to_arrays(msg)[1]
            if topic == "ref":
                references[ns].append(latest[ns]["ref"][:2])
            if topic == "odom" and "ref" in latest[ns]:
                errors[ns].append(float(np.hypot(*(latest[ns]["odom"][:2] - latest[ns]["ref"][:2]))))
        return on

    for ns in ROBOTS:
        probe.node.create_subscription(Odometry, f"/{ns}/odom", listen(ns, "odom"), qos)
        probe.node.create_subscription(Odometry, f"/{ns}/reference/odom", listen(ns, "ref"), qos)
    expected = {(ns, n) for ns in ROBOTS for n in ("plant_node", "reference_node", "observer_node", "mpc_node")}

    def everyone_up() -> bool:
        found = {(namespace.strip("/"), name) for name, namespace in probe.node.get_node_names_and_namespaces()}
        return expected <= found

    assert probe.spin_until(everyone_up, 60.0)
    # Converged: the last 20 samples (2 s) within 0.1 m of its own reference. Rectangle run 1 starts about
    # 1 m off its reference and the convergence time in real time depends on when each MPC starts (8
    # processes on the machine), so wait for the condition, with a deadline; cross-talk never converges.
    def converged(e: list[float]) -> bool:
        return len(e) > 60 and max(e[-20:]) < 0.1

    probe.spin_until(lambda: all(converged(e) for e in errors.values()), 90.0)
    for ns in ROBOTS:
        assert converged(errors[ns]), (ns, len(errors[ns]), [round(e, 3) for e in errors[ns][::10]])
        # Each robot's command topic has its own controller only, and each controller hears its own plant only.
        publishers = probe.node.get_publishers_info_by_topic(f"/{ns}/wheel_commands")
        assert [(p.node_namespace, p.node_name) for p in publishers] == [(f"/{ns}", "mpc_node")]
        odom_publishers = probe.node.get_publishers_info_by_topic(f"/{ns}/odom")
        assert [(p.node_namespace, p.node_name) for p in odom_publishers] == [(f"/{ns}", "plant_node")]
    # Really two different references (both may start at the origin): their paths part.
    n = min(len(references[ns]) for ns in ROBOTS)
    gap = np.linalg.norm(np.array(references["robot1"][:n]) - np.array(references["robot2"][:n]), axis=1)
    assert gap.max() > 0.05, gap.max()
