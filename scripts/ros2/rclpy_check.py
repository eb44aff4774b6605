#!/usr/bin/env python3
"""Interop check of quadwheel-ros2's messages against real ROS 2 (rclpy, Fast DDS).

Three checks:
1. CDR bytes: rclpy's serialize_message of each sample must equal what ros2-client writes
   (`interop golden`), after the 4-byte encapsulation header (Fast CDR may pad the end to 4).
2. DDS: the Rust side (`interop exchange`) publishes each sample on /qw_test/<Type>; this node
   subscribes, checks the topic's type as rclpy's graph reports it and that the message equals the
   sample; it publishes its own samples on /qw_test/from_py/<Type> and the Rust side reports
   whether they arrived equal.
3. The node: `interop node` runs quadwheel-ros2's node (use_sim_time) on a synthetic room with a
   driver publishing the sensors of a robot standing at (0, 0); this client checks each output
   topic's type in the ROS graph, receives /cmd_vel, /odom, /map (transient local), /plan and
   /quadwheel/mode with their rates, and sends /goal_pose (then a /plan and a forward /cmd_vel
   must come). /tf: type only (no tf2_msgs wheel to subscribe with).

The samples must match crates/quadwheel-ros2/examples/interop.rs.
Usage: rclpy_check.py INTEROP_BINARY [--seconds S] [--domain D]
"""

import argparse
import math
import array
import os
import struct
import subprocess
import sys
import threading
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy
from rclpy.serialization import deserialize_message, serialize_message

from builtin_interfaces.msg import Time
from std_msgs.msg import String, Header
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, CameraInfo, Imu, JointState, RegionOfInterest
from geometry_msgs.msg import (Twist, Vector3, Point, Quaternion, Pose, PoseStamped,
                               PoseWithCovariance, TwistWithCovariance, Transform,
                               TransformStamped)
from nav_msgs.msg import Odometry, OccupancyGrid, MapMetaData, Path

try:
    from tf2_msgs.msg import TFMessage  # no PyPI wheel today
except ImportError:
    TFMessage = None

# A float32 field holds 0.05 rounded to float32; the sample says so, so that == holds.
F32_005 = struct.unpack("<f", struct.pack("<f", 0.05))[0]

JOINT_NAMES = [
    "FL_hip_abduction", "FL_hip_flexion", "FL_knee",
    "FR_hip_abduction", "FR_hip_flexion", "FR_knee",
    "RL_hip_abduction", "RL_hip_flexion", "RL_knee",
    "RR_hip_abduction", "RR_hip_flexion", "RR_knee",
    "FL_wheel", "FR_wheel", "RL_wheel", "RR_wheel",
]


def header(frame):
    return Header(stamp=Time(sec=1_700_000_000, nanosec=250_000_000), frame_id=frame)


def pose():
    return Pose(position=Point(x=1.5, y=-2.0, z=0.25),
                orientation=Quaternion(x=0.0, y=0.0, z=0.38268343236508984, w=0.9238795325112867))


def twist():
    return Twist(linear=Vector3(x=0.5, y=-0.1, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.3))


def seq36():
    return [i * 0.01 for i in range(36)]


def samples():
    ts = TransformStamped(header=header("map"), child_frame_id="odom",
                          transform=Transform(translation=Vector3(x=0.1, y=0.2, z=0.0),
                                              rotation=pose().orientation))
    s = {
        "std_msgs/msg/String": String(data="NAVIGATE"),
        "rosgraph_msgs/msg/Clock": Clock(clock=Time(sec=42, nanosec=5_000_000)),
        "std_msgs/msg/Header": header("base_link"),
        "sensor_msgs/msg/Image": Image(
            header=header("camera_depth_optical_frame"), height=3, width=4, encoding="16UC1",
            is_bigendian=0, step=8, data=bytes((i * 37) % 256 for i in range(24))),
        "sensor_msgs/msg/CameraInfo": CameraInfo(
            header=header("camera_depth_optical_frame"), height=480, width=848,
            distortion_model="plumb_bob", d=[0.1, -0.2, 0.0, 0.0, 0.05],
            k=[421.5, 0.0, 424.25, 0.0, 421.5, 240.75, 0.0, 0.0, 1.0],
            r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p=[421.5, 0.0, 424.25, 0.0, 0.0, 421.5, 240.75, 0.0, 0.0, 0.0, 1.0, 0.0],
            binning_x=0, binning_y=0,
            roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)),
        "sensor_msgs/msg/Imu": Imu(
            header=header("imu_link"), orientation=pose().orientation,
            orientation_covariance=[-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            angular_velocity=Vector3(x=0.01, y=-0.02, z=0.03),
            angular_velocity_covariance=[1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4],
            linear_acceleration=Vector3(x=0.1, y=0.0, z=9.81),
            linear_acceleration_covariance=[1e-2, 0.0, 0.0, 0.0, 1e-2, 0.0, 0.0, 0.0, 1e-2]),
        "sensor_msgs/msg/JointState": JointState(
            header=header(""), name=JOINT_NAMES,
            position=[i * 0.1 - 0.8 for i in range(16)],
            velocity=[i * -0.05 for i in range(16)], effort=[]),
        "geometry_msgs/msg/Twist": twist(),
        "geometry_msgs/msg/PoseStamped": PoseStamped(header=header("map"), pose=pose()),
        "geometry_msgs/msg/TransformStamped": ts,
        "nav_msgs/msg/Odometry": Odometry(
            header=header("odom"), child_frame_id="base_link",
            pose=PoseWithCovariance(pose=pose(), covariance=seq36()),
            twist=TwistWithCovariance(twist=twist(), covariance=seq36())),
        "nav_msgs/msg/OccupancyGrid": OccupancyGrid(
            header=header("map"),
            info=MapMetaData(map_load_time=Time(sec=3, nanosec=4), resolution=F32_005, width=3,
                             height=2, origin=pose()),
            data=array.array("b", [0, 50, 100, -1, 99, 1])),
        "nav_msgs/msg/Path": Path(header=header("map"), poses=[
            PoseStamped(header=header("map"),
                        pose=Pose(position=Point(x=float(i), y=0.5 * i, z=0.0),
                                  orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)))
            for i in range(3)]),
    }
    if TFMessage is not None:
        s["tf2_msgs/msg/TFMessage"] = TFMessage(transforms=[ts, TransformStamped(
            header=header("odom"), child_frame_id="base_link",
            transform=Transform(translation=Vector3(x=1.5, y=-2.0, z=0.25),
                                rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)))])
    return s


def check_golden(binary, results):
    """CDR both ways, per type: the bytes (padding aside), Rust's decoded by rclpy, rclpy's
    decoded by Rust."""
    out = subprocess.run([binary, "golden"], check=True, capture_output=True, text=True).stdout
    py = samples()
    for line in out.splitlines():
        _, name, hexstr = line.split()
        rust = bytes.fromhex(hexstr)
        if name not in py:
            results.append((name, "cdr", "SKIP", "no rclpy message type"))
            continue
        b = serialize_message(py[name])
        head, body = b[:4], b[4:]
        # Fast CDR leaves alignment padding uninitialised (and may pad the end, e.g. an empty
        # float64[] to 8); ros2-client writes zeros. Every other byte must be the same.
        n = min(len(rust), len(body))
        diff = [i for i in range(n) if rust[i] != body[i]]
        padding_only = all(rust[i] == 0 for i in diff)
        tail_ok = len(body) >= len(rust) and len(body) - len(rust) <= 7
        same_bytes = head[:2] == b"\x00\x01" and padding_only and tail_ok
        # rclpy decodes Rust's bytes into the sample.
        try:
            back = deserialize_message(b"\x00\x01\x00\x00" + rust, type(py[name]))
            py_ok = back == py[name]
        except Exception as e:  # noqa: BLE001 - reported as the check's failure
            py_ok = False
            print(f"{name}: rclpy could not decode Rust's bytes: {e}", file=sys.stderr)
        # Rust decodes rclpy's bytes into the sample.
        rust_verdict = subprocess.run([binary, "decode", name, body.hex()], capture_output=True,
                                      text=True).stdout.strip() or "no answer"
        ok = same_bytes and py_ok and rust_verdict == "equal"
        detail = (f"{len(rust)} bytes, {len(diff)} padding bytes differ, rclpy end +"
                  f"{len(body) - len(rust)}; rclpy decodes rust: {py_ok}; rust decodes rclpy: "
                  f"{rust_verdict}")
        if not same_bytes:
            first = next((i for i in diff if rust[i] != 0), None)
            detail += f"; BYTES DIFFER (first non-padding difference at {first}, " \
                      f"rust {len(rust)} vs rclpy {len(body)})"
        results.append((name, "cdr", "PASS" if ok else "FAIL", detail))


def check_dds(binary, seconds, domain, results):
    py = samples()
    types = {name: type(msg) for name, msg in py.items()}
    rust_names = list(types.keys()) + (["tf2_msgs/msg/TFMessage"] if TFMessage is None else [])
    proc = subprocess.Popen([binary, "exchange", "--seconds", str(seconds), "--domain",
                             str(domain)], stdout=subprocess.PIPE, text=True)
    rust_got = {}

    def reader():
        for line in proc.stdout:
            parts = line.split()
            if parts and parts[0] == "got":
                rust_got[parts[1]] = parts[2]
    th = threading.Thread(target=reader, daemon=True)
    th.start()

    rclpy.init(domain_id=domain)
    node = rclpy.create_node("qw_rclpy_check")
    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                     history=HistoryPolicy.KEEP_LAST, depth=10)
    got = {}
    subs, pubs = [], {}
    for name, t in types.items():
        short = name.split("/")[-1]

        def cb(msg, name=name):
            if name not in got:
                got[name] = msg == py[name]
        subs.append(node.create_subscription(t, f"/qw_test/{short}", cb, qos))
        pubs[name] = node.create_publisher(t, f"/qw_test/from_py/{short}", qos)
    t0 = time.time()
    last_pub = 0.0
    while time.time() - t0 < seconds:
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.time() - last_pub > 0.1:
            for name, p in pubs.items():
                p.publish(py[name])
            last_pub = time.time()
        if len(got) == len(types) and all(n in rust_got for n in types):
            break
    graph = dict(node.get_topic_names_and_types())
    elapsed = time.time() - t0
    node.destroy_node()
    rclpy.shutdown()
    proc.wait(timeout=seconds + 10)
    th.join(timeout=2)
    for name in rust_names:
        short = name.split("/")[-1]
        seen_types = graph.get(f"/qw_test/{short}", [])
        if name not in types:
            results.append((name, "rust->rclpy", "SKIP", "no rclpy message type"))
            continue
        if name not in got:
            results.append((name, "rust->rclpy", "FAIL", f"nothing received; graph: {seen_types}"))
        else:
            ok = got[name] and seen_types == [name]
            results.append((name, "rust->rclpy", "PASS" if ok else "FAIL",
                            f"type {seen_types}, " + ("equal" if got[name] else "DIFFERS")))
        verdict = rust_got.get(name)
        results.append((name, "rclpy->rust",
                        "PASS" if verdict == "equal" else "FAIL",
                        verdict or "nothing received"))
    return elapsed


NODE_TOPICS = {
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/odom": "nav_msgs/msg/Odometry",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/map": "nav_msgs/msg/OccupancyGrid",
    "/plan": "nav_msgs/msg/Path",
    "/quadwheel/mode": "std_msgs/msg/String",
    "/joint_commands": "sensor_msgs/msg/JointState",
}


def check_node(binary, seconds, domain, results):
    proc = subprocess.Popen([binary, "node", "--seconds", str(seconds), "--domain", str(domain)],
                            stdout=subprocess.PIPE, text=True)
    lines = []

    def reader():
        for line in proc.stdout:
            lines.append(line.rstrip())
    th = threading.Thread(target=reader, daemon=True)
    th.start()
    t_ready = time.time()
    while "ready" not in lines and time.time() - t_ready < 60:
        time.sleep(0.05)

    rclpy.init(domain_id=domain)
    node = rclpy.create_node("qw_rclpy_client")
    rel = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                     history=HistoryPolicy.KEEP_LAST, depth=10)
    latched = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         history=HistoryPolicy.KEEP_LAST, depth=1)
    arrivals = {t: [] for t in NODE_TOPICS}
    last = {}
    forward = []

    def sub(t, cls, qos):
        def cb(msg):
            arrivals[t].append(time.time())
            last[t] = msg
            if t == "/cmd_vel" and msg.linear.x > 0.05:
                forward.append(time.time())
        node.create_subscription(cls, t, cb, qos)
    sub("/cmd_vel", Twist, rel)
    sub("/odom", Odometry, rel)
    sub("/map", OccupancyGrid, latched)
    sub("/plan", Path, latched)
    sub("/quadwheel/mode", String, latched)
    sub("/joint_commands", JointState, rel)
    goal_pub = node.create_publisher(PoseStamped, "/goal_pose", rel)
    goal = PoseStamped(header=Header(frame_id="map"),
                       pose=Pose(position=Point(x=4.2, y=0.0, z=0.0),
                                 orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)))
    t0 = time.time()
    goal_sent = None
    last_goal = 0.0
    graph = {}
    while time.time() - t0 < seconds - 1.0:
        rclpy.spin_once(node, timeout_sec=0.02)
        now = time.time()
        plan_ok = goal_sent is not None and any(a > goal_sent for a in arrivals["/plan"])
        if now - t0 > 2.0 and not plan_ok and now - last_goal > 1.0:
            goal_pub.publish(goal)
            last_goal = now
            goal_sent = goal_sent or now
        if now - t0 > 3.0 and not graph:
            graph = dict(node.get_topic_names_and_types())
    graph = graph or dict(node.get_topic_names_and_types())
    node.destroy_node()
    rclpy.shutdown()
    proc.wait(timeout=30)
    th.join(timeout=2)
    for t, want in NODE_TOPICS.items():
        types = graph.get(t, [])
        a = arrivals[t]
        rate = (len(a) - 1) / (a[-1] - a[0]) if len(a) > 2 and a[-1] > a[0] else 0.0
        ok = types == [want]
        detail = f"graph type {types}"
        if t == "/tf":
            detail += " (not subscribed: no tf2_msgs wheel)"
        else:
            detail += f", {len(a)} received"
            ok = ok and len(a) > 0
        if t in ("/cmd_vel", "/odom", "/joint_commands"):
            detail += f", {rate:.1f} Hz"
            ok = ok and 40.0 <= rate <= 60.0
        if t == "/joint_commands" and t in last:
            m = last[t]
            legs_pos = all(math.isfinite(x) for x in m.position[:12])
            wheels_vel = all(math.isfinite(x) for x in m.velocity[12:16])
            nan_rest = all(math.isnan(x) for x in list(m.velocity[:12]) + list(m.position[12:16]))
            detail += f", {len(m.name)} joints, legs by position, wheels by velocity: {legs_pos and wheels_vel and nan_rest}"
            ok = ok and len(m.name) == 16 and legs_pos and wheels_vel and nan_rest
        if t == "/map" and t in last:
            m = last[t]
            detail += f", {m.info.width}x{m.info.height} at {m.info.resolution:.3f} m"
        if t == "/plan":
            after = [x for x in a if goal_sent is not None and x > goal_sent]
            poses = len(last[t].poses) if t in last else 0
            detail += f", {len(after)} after the goal ({poses} poses)"
            ok = ok and len(after) > 0 and poses >= 2
        if t == "/cmd_vel":
            detail += f", forward after the goal: {bool(forward)}"
            ok = ok and bool(forward)
        if t == "/quadwheel/mode" and t in last:
            detail += f", last {last[t].data!r}"
        results.append((t, "node", "PASS" if ok else "FAIL", detail))
    report = next((l for l in lines if l.startswith("report ")), "no report")
    print(report[:600], file=sys.stderr)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("binary")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--node-seconds", type=float, default=10.0)
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    a = ap.parse_args()
    results = []
    check_golden(a.binary, results)
    elapsed = check_dds(a.binary, a.seconds, a.domain, results)
    check_node(a.binary, a.node_seconds, a.domain + 1, results)
    w = max(len(r[0]) for r in results)
    for name, kind, verdict, detail in results:
        print(f"{verdict:4}  {kind:11}  {name:{w}}  {detail}")
    fails = [r for r in results if r[2] == "FAIL"]
    print(f"{len(results) - len(fails)} of {len(results)} checks pass or skip, {len(fails)} fail "
          f"(DDS exchange {elapsed:.1f} s)")
    sys.exit(1 if fails else 0)


if __name__ == "__main__":
    main()
