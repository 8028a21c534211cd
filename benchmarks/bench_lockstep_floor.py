"""Benchmark: the lockstep floor -- the project's loop of processes and topics with no computation.

plant -> (reference, observer) -> mpc -> plant, each a bare rclpy process (EventsExecutor, as
the nodes), with the project's message types: Odometry on ``odom``, an 11-point
MultiDOFJointTrajectory and ``reference/odom`` from the reference, a TwistStamped estimate, a
JointState command and torque; ``--recorder`` adds a process subscribing (raw) to everything,
``--clock`` the plant's ``/clock``, as ``mwmr sim`` records. Prints the time per period and the
real-time factor at T = 0.1 s: the most a lockstep run of this shape can reach on the machine.
Asserts nothing. Private domain, localhost only.

Usage: ``.venv/bin/python benchmarks/bench_lockstep_floor.py [--steps 1600] [--recorder] [--clock]
[--qos reliable_tl|reliable|best] [--executor events|single]``
"""
import argparse, os, signal, subprocess, sys, time
os.environ.setdefault("ROS_DOMAIN_ID", "61")
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from geometry_msgs.msg import TwistStamped
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
from geometry_msgs.msg import Transform, Twist
from rosgraph_msgs.msg import Clock
ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0]); ap.add_argument("role", nargs="?", default="main"); ap.add_argument("--steps", type=int, default=1600)
ap.add_argument("--recorder", action="store_true"); ap.add_argument("--clock", action="store_true"); ap.add_argument("--qos", default="reliable_tl")
ap.add_argument("--executor", default="events")
a = ap.parse_args()
def qos():
    q = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST)
    q.reliability = ReliabilityPolicy.BEST_EFFORT if a.qos == "best" else ReliabilityPolicy.RELIABLE
    q.durability = DurabilityPolicy.TRANSIENT_LOCAL if a.qos == "reliable_tl" else DurabilityPolicy.VOLATILE
    return q
def traj(stamp):
    m = MultiDOFJointTrajectory(); m.header.stamp = stamp; m.joint_names = ["base"]
    for i in range(11):
        p = MultiDOFJointTrajectoryPoint(); p.transforms = [Transform()]; p.velocities = [Twist()]; p.accelerations = [Twist()]
        p.time_from_start.nanosec = 100_000_000 * (i % 10); m.points.append(p)
    return m
def spin(node):
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())  # end quietly when the plant is done
    if a.executor == "events":
        from rclpy.experimental import EventsExecutor; ex = EventsExecutor()
    else:
        from rclpy.executors import SingleThreadedExecutor; ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        while rclpy.ok():
            ex.spin_once(0.05)
    except Exception:  # noqa: BLE001 - the context went away at shutdown
        pass
rclpy.init(args=[])
if a.role == "reference":
    n = Node("reference"); pub = n.create_publisher(MultiDOFJointTrajectory, "reference/trajectory", qos())
    ro = n.create_publisher(Odometry, "reference/odom", qos())
    n.create_subscription(Odometry, "odom", lambda m: (pub.publish(traj(m.header.stamp)), ro.publish(m)), qos()); spin(n)
elif a.role == "observer":
    n = Node("observer"); pub = n.create_publisher(TwistStamped, "disturbance_estimate", qos())
    n.create_subscription(Odometry, "odom", lambda m: pub.publish(TwistStamped(header=m.header)), qos()); spin(n)
elif a.role == "mpc":
    n = Node("mpc"); pub = n.create_publisher(JointState, "wheel_commands", qos()); have = {}
    tq = n.create_publisher(JointState, "mpc/torque", qos())
    def put(k, m):
        st = (m.header.stamp.sec, m.header.stamp.nanosec); have.setdefault(st, set()).add(k)
        if len(have[st]) == 3:
            del have[st]; js = JointState(); js.header.stamp = m.header.stamp; js.name = ["a", "b", "c", "d"]; js.velocity = [0.0] * 4
            pub.publish(js); tq.publish(js)
    n.create_subscription(Odometry, "odom", lambda m: put("o", m), qos())
    n.create_subscription(MultiDOFJointTrajectory, "reference/trajectory", lambda m: put("r", m), qos())
    n.create_subscription(TwistStamped, "disturbance_estimate", lambda m: put("e", m), qos()); spin(n)
elif a.role == "recorder":
    n = Node("recorder")
    for t, ty in [("odom", Odometry), ("reference/trajectory", MultiDOFJointTrajectory), ("reference/odom", Odometry), ("disturbance_estimate", TwistStamped),
                  ("wheel_commands", JointState), ("mpc/torque", JointState), ("sim/ground_truth", Odometry), ("sim/disturbance", TwistStamped), ("/clock", Clock)]:
        n.create_subscription(ty, t, lambda m: None, qos(), raw=True)
    spin(n)
else:
    extra = [f"--qos={a.qos}", f"--executor={a.executor}"]
    roles = ["reference", "observer", "mpc"] + (["recorder"] if a.recorder else [])
    kids = [subprocess.Popen([sys.executable, __file__, r] + extra) for r in roles]
    n = Node("plant"); odom = n.create_publisher(Odometry, "odom", qos()); clk = n.create_publisher(Clock, "/clock", qos())
    gt = n.create_publisher(Odometry, "sim/ground_truth", qos()); dist = n.create_publisher(TwistStamped, "sim/disturbance", qos())
    state = {"k": 0, "t0": None}
    def tick():
        k = state["k"]; m = Odometry(); m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 100_000_000, 1_000_000_000)
        if a.clock: clk.publish(Clock(clock=m.header.stamp))
        if a.recorder: gt.publish(m); dist.publish(TwistStamped(header=m.header))
        odom.publish(m)
    def on_cmd(js):
        if (js.header.stamp.sec * 10 + js.header.stamp.nanosec // 100_000_000) != state["k"]: return
        state["k"] += 1
        if state["k"] == 20: state["t0"] = time.perf_counter()
        if state["k"] == a.steps + 20:
            dt = time.perf_counter() - state["t0"]
            print(f"ring qos={a.qos} exec={a.executor} recorder={a.recorder} clock={a.clock}: {a.steps} steps {dt:.2f} s = {1e3*dt/a.steps:.3f} ms/step -> {a.steps*0.1/dt:.1f}x at T=0.1 s", flush=True)
            rclpy.try_shutdown(); return
        tick()
    cmd = n.create_subscription(JointState, "wheel_commands", on_cmd, qos())
    want = 3 + (1 if a.recorder else 0)
    while odom.get_subscription_count() < want or cmd.get_publisher_count() < 1:
        rclpy.spin_once(n, timeout_sec=0.05)
    time.sleep(1.0)
    tick()
    try:
        spin(n)
    finally:
        for kd in kids: kd.terminate()
        for kd in kids: kd.wait()
