"""Fault campaign: a real mpc_node process (real-time mode) against scripted peers, one fault class at a time.

Every phase ends with clean inputs and checks that tracking is back within
1 s; the last test checks the invariants over the whole command stream: 0
non-finite commands, 0 above the speed limit, 0 changes above the
acceleration limit per second, the node alive. Figures are printed (run with
``-s``) for the notes: time from the last odometry to zero wheels, from an
emergency stop to zero.
"""

from __future__ import annotations

import copy
import math
import time

import numpy as np
import pytest

from conftest import next_domain_id
from safety_world import World, check_command_stream

pytest.importorskip("rclpy")

from mwmr_control.compensation import WheelLimits  # noqa: E402

LIMITS = WheelLimits()  # the node's defaults: 20 rad/s, 20 rad/s^2
FIGURES: dict[str, list[float]] = {"odom_loss_to_zero_s": [], "estop_to_zero_s": [], "estop_to_first_brake_s": []}


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    from conftest import NodeProcess, Probe
    import sys

    tmp = tmp_path_factory.mktemp("campaign")
    domain = next_domain_id()
    mpc = NodeProcess([sys.executable, "-m", "mwmr_control.nodes.mpc_node", "--ros-args", "-p",
                       "diagnostics_period_s:=0.5"], domain, tmp / "mpc_node.log")
    probe = Probe(domain, "campaign_probe")
    world = World(probe)
    assert probe.spin_until(world.matched, 30.0), mpc.output()
    assert probe.spin_until(lambda: len(world.statuses) > 20 and world.statuses[-1]["reason"] == "ok", 30.0), \
        mpc.output()
    yield world, mpc, probe
    probe.close()
    mpc.stop()


def tracking_again_within(world: World, seconds: float = 1.0) -> float:
    """Seconds until the controller tracks (reason ok) again after clean inputs return."""
    start = time.monotonic()
    ok = world.probe.spin_until(lambda: any(s["reason"] == "ok" for s in world.statuses if s["received_s"] > start),
                                seconds + 0.5)
    assert ok, world.statuses[-5:]
    return min(s["received_s"] for s in world.statuses if s["received_s"] > start and s["reason"] == "ok") - start


def inject_once(world: World, kind: str, mutate) -> None:
    """Replace the next message of ``kind`` (odom or reference) by a mutated copy."""
    state = {"done": False}

    def once(msg):
        if state["done"]:
            return msg
        state["done"] = True
        bad = copy.deepcopy(msg)
        mutate(bad)
        return bad

    setattr(world, f"{kind}_filter", once)
    world.probe.spin_until(lambda: state["done"], 2.0)
    world.run(0.3)
    setattr(world, f"{kind}_filter", None)


def test_baseline_tracks_the_rectangle(campaign):
    world, _, _ = campaign
    world.run(2.0)
    assert world.tracking_error_m() < 0.05
    assert set(world.reasons_since(time.monotonic() - 1.5)) == {"ok"}


def test_one_absurd_reference_is_refused_and_the_solver_stays_healthy(campaign):
    world, _, _ = campaign
    def absurd(msg):
        msg.points[3].velocities[0].angular.z = 1e200  # the yaw rate that once broke OSQP for good

    before = len(world.statuses)
    inject_once(world, "reference", absurd)
    assert tracking_again_within(world) <= 1.0
    after = [s["reason"] for s in world.statuses[before:]]
    assert "solver_failed" not in after
    world.run(1.0)
    assert any(d.get("count reference_implausible") for d in world.diagnostics)
    assert world.tracking_error_m() < 0.05


@pytest.mark.parametrize("fault", ["empty_points", "no_transform", "time_backwards", "wrong_frame", "nan"])
def test_malformed_references_are_refused(campaign, fault):
    world, mpc, _ = campaign

    def mutate(msg):
        if fault == "empty_points":
            msg.points = []
        elif fault == "no_transform":
            msg.points[2].transforms = []  # once raised IndexError and killed the node
        elif fault == "time_backwards":
            msg.points[4].time_from_start = msg.points[2].time_from_start
        elif fault == "wrong_frame":
            msg.header.frame_id = "map"
        else:
            msg.points[1].transforms[0].translation.x = math.nan

    inject_once(world, "reference", mutate)
    assert mpc.process.poll() is None
    assert tracking_again_within(world) <= 1.0


@pytest.mark.parametrize("fault, reason", [
    ("far", "odom_implausible"), ("zero_quaternion", "odom_quaternion"), ("non_unit_quaternion", "odom_quaternion"),
    ("stamp_zero", "odom_stamp_zero"), ("years_old", "odom_stamp_old"), ("future", "odom_stamp_future"),
    ("wrong_frame", "odom_frame"), ("nan", "odom_non_finite"), ("jump", "odom_jump"),
])
def test_implausible_odometry_brakes_one_period_and_is_counted(campaign, fault, reason):
    world, _, _ = campaign
    start = time.monotonic()

    def mutate(msg):
        p, o = msg.pose.pose.position, msg.pose.pose.orientation
        if fault == "far":
            p.x = 1e6
        elif fault == "zero_quaternion":
            o.x = o.y = o.z = o.w = 0.0
        elif fault == "non_unit_quaternion":
            o.w *= 2.0
        elif fault == "stamp_zero":
            msg.header.stamp.sec, msg.header.stamp.nanosec = 0, 0
        elif fault == "years_old":
            msg.header.stamp.sec -= 3 * 365 * 86400
        elif fault == "future":
            msg.header.stamp.sec += 3600
        elif fault == "wrong_frame":
            msg.header.frame_id = "map"
        elif fault == "nan":
            p.y = math.nan
        else:
            p.x += 3.0

    inject_once(world, "odom", mutate)
    assert reason in world.reasons_since(start)
    assert tracking_again_within(world) <= 1.0


def test_a_frozen_driver_stops_the_wheels(campaign):
    world, _, _ = campaign
    world.frozen = True  # the same message, same stamp, re-sent at 10 Hz
    start = time.monotonic()
    assert world.probe.spin_until(lambda: world.commands and np.all(world.commands[-1].wheels == 0.0)
                                  and world.commands[-1].received_s > start, 3.0)
    assert "odom_frozen" in world.reasons_since(start)
    world.frozen = False
    assert tracking_again_within(world) <= 1.0


@pytest.mark.parametrize("estimate", [(2.0, 0.0, 0.0), (1e6, 0.0, 0.0), (math.nan, 0.0, 0.0)])
def test_absurd_estimates_are_not_fed_forward(campaign, estimate):
    world, _, _ = campaign
    world.estimate = np.array(estimate)
    start = time.monotonic()
    world.run(1.0)
    reasons = world.reasons_since(start + 0.6)  # after the estimate timeout (0.5 s)
    assert reasons and set(reasons) == {"uncompensated"}, reasons
    world.estimate = np.zeros(3)
    assert tracking_again_within(world) <= 1.0


def test_odometry_loss_ramps_the_wheels_to_zero(campaign):
    world, _, _ = campaign
    world.run(0.5)
    world.send_odom = False
    last_odom = time.monotonic()
    assert world.probe.spin_until(lambda: world.commands[-1].received_s > last_odom
                                  and np.all(world.commands[-1].wheels == 0.0), 5.0)
    zero_at = min(c.received_s for c in world.commands if c.received_s > last_odom and np.all(c.wheels == 0.0))
    FIGURES["odom_loss_to_zero_s"].append(zero_at - last_odom)
    assert zero_at - last_odom <= 0.5 + 0.05 + 20.0 / 20.0 + 0.25  # timeout + watchdog + worst ramp + allowance
    assert world.probe.spin_until(lambda: "odom_stale" in world.reasons_since(last_odom), 2.0), \
        [(round(c.received_s - last_odom, 3), c.wheels.tolist()) for c in world.commands[-30:]]
    world.run(0.5)
    assert all(np.all(c.wheels == 0.0) for c in world.commands if c.received_s > zero_at)  # zeros every T/2
    world.send_odom = True
    assert tracking_again_within(world) <= 1.0


def test_emergency_stop_stops_within_a_period_and_needs_an_explicit_enable(campaign):
    from std_msgs.msg import Bool
    from std_srvs.srv import SetBool

    world, _, probe = campaign
    world.run(1.0)
    world.estop_pub.publish(Bool(data=True))
    pressed = time.monotonic()
    assert probe.spin_until(lambda: world.commands[-1].received_s > pressed
                            and np.all(world.commands[-1].wheels == 0.0), 3.0)
    after = [c for c in world.commands if c.received_s > pressed]
    FIGURES["estop_to_first_brake_s"].append(after[0].received_s - pressed)
    FIGURES["estop_to_zero_s"].append(min(c.received_s for c in after if np.all(c.wheels == 0.0)) - pressed)
    assert after[0].received_s - pressed <= 0.1 + 0.05  # the first braking command within one period
    world.estop_pub.publish(Bool(data=False))  # not a way to re-enable
    world.run(1.0)
    assert set(world.reasons_since(time.monotonic() - 0.8)) == {"emergency_stop"}
    client = probe.node.create_client(SetBool, "/mpc_node/enable")
    assert probe.spin_until(client.service_is_ready, 10.0)
    assert probe.call(client, SetBool.Request(data=True)).success
    assert tracking_again_within(world) <= 1.0


def set_parameter(probe, name, value):
    from rclpy.parameter import Parameter
    from rcl_interfaces.srv import SetParameters

    client = probe.node.create_client(SetParameters, "/mpc_node/set_parameters")
    assert probe.spin_until(client.service_is_ready, 10.0)
    kind = Parameter.Type.DOUBLE if isinstance(value, float) else Parameter.Type.STRING
    return probe.call(client, SetParameters.Request(parameters=[Parameter(name, kind, value).to_parameter_msg()])) \
        .results[0]


@pytest.mark.parametrize("name", ["odom_timeout_s", "reference_timeout_s", "estimate_timeout_s"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -1.0, 0.0, 1e9])
def test_the_watchdog_cannot_be_switched_off_live(campaign, name, value):
    _, _, probe = campaign
    result = set_parameter(probe, name, value)
    assert not result.successful and "allowed [0.01, 60]" in result.reason


def test_a_lowered_speed_limit_applies_at_the_next_command(campaign):
    world, _, probe = campaign
    world.run(0.5)
    asked = time.monotonic()
    assert set_parameter(probe, "limits.max_wheel_speed_rad_s", 1.0).successful
    changed = time.monotonic()
    world.run(1.0)
    later = [c for c in world.commands if c.received_s > changed + 0.15]
    assert later and max(float(np.max(np.abs(c.wheels))) for c in later) <= 1.0 + 1e-9
    assert set_parameter(probe, "limits.max_wheel_speed_rad_s", 20.0).successful
    world.run(2.0)
    FIGURES.setdefault("speed_limit_cuts", []).append((asked, 1.0))


def test_another_publisher_on_the_wheel_topic_is_reported(campaign):
    from sensor_msgs.msg import JointState

    from mwmr_control.nodes.conversions import contract_qos

    world, _, probe = campaign
    intruder = probe.node.create_publisher(JointState, "wheel_commands", contract_qos(False))
    start = len(world.diagnostics)
    assert probe.spin_until(lambda: any(d.get("reason") == "another_publisher" for d in world.diagnostics[start:]),
                            10.0)
    probe.node.destroy_publisher(intruder)


def test_the_whole_command_stream_kept_the_invariants(campaign):
    world, mpc, _ = campaign
    stream = check_command_stream(world.commands, LIMITS, speed_limit_cuts=tuple(FIGURES.get("speed_limit_cuts", ())))
    print(f"\nfault campaign: {stream}")
    for key, values in FIGURES.items():
        if values and key.endswith("_s"):
            print(f"  {key}: median {np.median(values):.3f} s, max {np.max(values):.3f} s (n={len(values)})")
    assert stream["non_finite"] == 0 and stream["above_speed_limit"] == 0 and stream["stamps_backwards"] == 0
    assert stream["above_acceleration_limit"] == 0, stream
    assert mpc.process.poll() is None, mpc.output()
