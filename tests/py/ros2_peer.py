"""A second DDS participant from another implementation than earshot's (Eclipse Cyclone DDS,
the C library behind ROS 2's rmw_cyclonedds, through its Python binding): it subscribes to
a follower's ROS 2 topics with the ROS interface types written out here, then publishes
cmd_vel and listens on (tests/ros2.rs runs it against `earshot run`).

A reader only matches a writer of the same type name, so what arrives arrived under the
ROS type names (nav_msgs::msg::dds_::Odometry_ …) and decoded with ROS's field layout.

Usage: ros2_peer.py NAMESPACE DOMAIN LISTEN_S DRIVE_S AFTER_S LINEAR_M_S ANGULAR_RAD_S [RATE_HZ]
(RATE_HZ: how often cmd_vel is published while driving, default 10; 1000 floods it)
       ros2_peer.py --tf NAMESPACE[,NAMESPACE…] DOMAIN STOP_FILE
(a convoy's transforms: every robot's tf until STOP_FILE exists, at most 600 s; reports
each robot's map → odom and every odom → base_link it heard, as x, y, yaw)
       ros2_peer.py --uninvited NAMESPACE DOMAIN STOP_FILE LINEAR_M_S ANGULAR_RAD_S
(a participant without DDS Security credentials: once its endpoints exist it writes
STOP_FILE.started, then publishes cmd_vel at 10 Hz until STOP_FILE exists, at most 60 s,
and counts what it hears, never waiting for it)
Prints a JSON report; loopback only.
"""

import json
import math
import os
import sys
import time
from dataclasses import dataclass

os.environ["CYCLONEDDS_URI"] = (
    '<CycloneDDS><Domain id="any"><General><Interfaces>'
    '<NetworkInterface address="127.0.0.1"/></Interfaces>'
    "<AllowMulticast>false</AllowMulticast></General><Discovery>"
    "<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>60</MaxAutoParticipantIndex>"
    '<Peers><Peer address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>'
)

from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import array, float64, int32, sequence, uint32  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: array[float64, 36]


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: array[float64, 36]


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


@dataclass
class MultiArrayDimension(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayDimension_"):
    label: str
    size: uint32
    stride: uint32


@dataclass
class MultiArrayLayout(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayLayout_"):
    dim: sequence[MultiArrayDimension]
    data_offset: uint32


@dataclass
class Float64MultiArray(IdlStruct, typename="std_msgs::msg::dds_::Float64MultiArray_"):
    layout: MultiArrayLayout
    data: sequence[float64]


def endpoints(ns, domain):
    prefix = "rt" + ("" if ns == "/" else ns) + "/"
    dp = DomainParticipant(domain)
    reliable = Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(100))
    best = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(100))
    odom = DataReader(dp, Topic(dp, prefix + "odom", Odometry), qos=reliable)
    tf = DataReader(dp, Topic(dp, prefix + "tf", TFMessage), qos=reliable)
    state = DataReader(dp, Topic(dp, prefix + "earshot/state", String), qos=reliable)
    ears = DataReader(dp, Topic(dp, prefix + "earshot/ears", Float64MultiArray), qos=best)
    cmd = DataWriter(dp, Topic(dp, prefix + "cmd_vel", Twist), qos=Qos(Policy.Reliability.Reliable(0)))
    return dp, odom, tf, state, ears, cmd


def uninvited(ns, domain, stop_file, v, w):
    dp, *readers, cmd = endpoints(ns, domain)
    heard = {"odom": 0, "tf": 0, "state": 0, "ears": 0}
    published = 0
    open(stop_file + ".started", "w").close()
    start = time.monotonic()
    while not os.path.exists(stop_file) and time.monotonic() - start < 60:
        cmd.write(Twist(Vector3(v, 0.0, 0.0), Vector3(0.0, 0.0, w)))
        published += 1
        for name, r in zip(heard, readers):
            heard[name] += len(r.take(N=1000))
        time.sleep(0.1)
    print(json.dumps({"heard": heard, "published": published, "seconds": time.monotonic() - start}))


def yaw_of(q):
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def convoy_tf(namespaces, domain, stop_file):
    dp = DomainParticipant(domain)
    reliable = Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(100))
    readers = {
        ns: DataReader(dp, Topic(dp, "rt" + ns + "/tf", TFMessage), qos=reliable)
        for ns in namespaces
    }
    heard = {ns: {"map_odom": None, "odom_base": []} for ns in namespaces}
    start = time.monotonic()
    while not os.path.exists(stop_file) and time.monotonic() - start < 600:
        for ns, r in readers.items():
            prefix = ns[1:] + "/"
            for m in r.take(N=1000):
                # A writer that left (its daemon ended) is said as an invalid sample.
                for t in getattr(m, "transforms", []):
                    p = [t.transform.translation.x, t.transform.translation.y,
                         yaw_of(t.transform.rotation)]
                    if t.header.frame_id == "map" and t.child_frame_id == prefix + "odom":
                        heard[ns]["map_odom"] = p
                    elif (t.header.frame_id == prefix + "odom"
                          and t.child_frame_id == prefix + "base_link"):
                        heard[ns]["odom_base"].append(p)
        time.sleep(0.05)
    print(json.dumps(heard))


def main(ns, domain, listen_s, drive_s, after_s, v, w, rate_hz=10.0):
    dp, odom, tf, state, ears, cmd = endpoints(ns, domain)
    report = {"odom": [], "state": [], "tf_frames": [], "ears": [], "phases": {}}

    def drain(phase):
        for m in odom.take(N=1000):
            st = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            q = m.pose.pose.orientation
            report["odom"].append({
                "phase": phase, "stamp": st, "x": m.pose.pose.position.x, "y": m.pose.pose.position.y,
                "qz": q.z, "qw": q.w, "vx": m.twist.twist.linear.x, "wz": m.twist.twist.angular.z,
                "frame_id": m.header.frame_id, "child_frame_id": m.child_frame_id,
            })
        for m in state.take(N=1000):
            report["state"].append(json.loads(m.data))
        for m in tf.take(N=1000):
            for t in m.transforms:
                pair = [t.header.frame_id, t.child_frame_id]
                if pair not in report["tf_frames"]:
                    report["tf_frames"].append(pair)
        for m in ears.take(N=1000):
            if len(report["ears"]) < 5:
                report["ears"].append({"labels": m.layout.dim[0].label if m.layout.dim else "", "data": list(m.data)})

    t0 = time.monotonic()
    while not report["odom"]:
        if time.monotonic() - t0 > 30:
            print(json.dumps({"error": "no odom within 30 s"}))
            sys.exit(1)
        drain("discovery")
        time.sleep(0.02)
    report["discovery_s"] = time.monotonic() - t0
    report["published"] = 0
    for phase, seconds, drive in [("listen", listen_s, False), ("drive", drive_s, True), ("after", after_s, False)]:
        start = time.monotonic()
        report["phases"][phase] = time.time()
        nxt = start
        while time.monotonic() - start < seconds:
            # Catch up in bursts: the loop wakes every 10 ms, a 1 kHz flood needs ten a wake.
            while drive and time.monotonic() >= nxt:
                cmd.write(Twist(Vector3(v, 0.0, 0.0), Vector3(0.0, 0.0, w)))
                nxt += 1.0 / rate_hz
                report["published"] += 1
            drain(phase)
            time.sleep(0.01)
    drain("after")
    print(json.dumps(report))


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--tf":
        convoy_tf(sys.argv[2].split(","), int(sys.argv[3]), sys.argv[4])
        sys.exit(0)
    if len(sys.argv) == 7 and sys.argv[1] == "--uninvited":
        a = sys.argv
        uninvited(a[2], int(a[3]), a[4], float(a[5]), float(a[6]))
        sys.exit(0)
    if len(sys.argv) not in (8, 9):
        raise SystemExit(__doc__)
    a = sys.argv
    rate = float(a[8]) if len(a) == 9 else 10.0
    main(a[1], int(a[2]), float(a[3]), float(a[4]), float(a[5]), float(a[6]), float(a[7]), rate)
