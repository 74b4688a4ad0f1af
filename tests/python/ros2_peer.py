#!/usr/bin/env python3
"""A ROS 2 peer on Eclipse Cyclone DDS (the `cyclonedds` Python binding), independent of RustDDS
and of this repository's Rust code: the interop tests (`tests/tests/ros2_interop.rs`) and
`loop_bench --part latency-ros2` drive our nodes against it.

The message types are declared here from their ROS 2 `.msg` definitions as IDL structs with the
names rmw gives them on DDS (`sensor_msgs::msg::dds_::JointState_`, ...), written as plain CDR
(XCDR1), which is what rmw_cyclonedds_cpp and rmw_fastrtps_cpp put on the wire. Topic names are
`rt` + the fully qualified ROS 2 name.

Modes (each prints one JSON object on stdout at the end; progress goes to stderr):

  robot       publish a target and joint states, one at a time, and record the command that
              answers each (ping-pong); the test evaluates the policy on the same states.
              With --target-velocity the target is a velocity: geometry_msgs/TwistStamped
              (its linear part) on `target_velocity`, as a swimmer policy declares.
  controller  answer each joint state of a simulator with a command that is a function of the
              state's stamp, recording the states (names, positions, velocities, efforts).
              With --target-velocity: a swimmer's simulator, two torques per command, and the
              TwistStamped targets it publishes on `target_velocity` recorded too.
  bad         publish malformed joint states (NaN, unknown joints, wrong lengths), then good
              ones, recording the answers.
  graph       read `ros_discovery_info` (rmw_dds_common/msg/ParticipantEntitiesInfo) and the DDS
              publications, and report which node owns which writer.
  bench       ping-pong latency: state -> command, percentiles.

DDS stays on loopback: unless CYCLONEDDS_URI is set, a configuration binding Cyclone to 127.0.0.1
(multicast on lo, and 127.0.0.1 as a unicast discovery peer) is used.
"""

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field

LOOPBACK_CONFIG = """<CycloneDDS><Domain Id="any">
  <General>
    <Interfaces><NetworkInterface address="127.0.0.1" multicast="true"/></Interfaces>
    <AllowMulticast>true</AllowMulticast>
  </General>
  <Discovery>
    <ParticipantIndex>auto</ParticipantIndex>
    <MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>
    <Peers><Peer address="127.0.0.1"/></Peers>
  </Discovery>
</Domain></CycloneDDS>"""

os.environ.setdefault("CYCLONEDDS_URI", LOOPBACK_CONFIG)

try:
    from cyclonedds.core import (InstanceState, Policy, Qos, ReadCondition, SampleState,
                                 ViewState, WaitSet)
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.idl import IdlStruct
    import cyclonedds.idl.annotations as annotate
    from cyclonedds.idl.types import array, float64, int32, sequence, uint8, uint32
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader, InvalidSample
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration
except ImportError as e:  # the Rust side checks for this first; be explicit anyway
    print(f"ros2_peer.py needs the cyclonedds package (pip install cyclonedds): {e}", file=sys.stderr)
    sys.exit(3)


# ---- builtin_interfaces, std_msgs, geometry_msgs, sensor_msgs (field order as in the .msg) ----


@dataclass
@annotate.final
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
@annotate.final
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
@annotate.final
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header = field(default_factory=Header)
    name: sequence[str] = field(default_factory=list)
    position: sequence[float64] = field(default_factory=list)
    velocity: sequence[float64] = field(default_factory=list)
    effort: sequence[float64] = field(default_factory=list)


@dataclass
@annotate.final
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
@annotate.final
class PointStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PointStamped_"):
    header: Header = field(default_factory=Header)
    point: Point = field(default_factory=Point)


@dataclass
@annotate.final
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
@annotate.final
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
@annotate.final
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass
@annotate.final
class MultiArrayDimension(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayDimension_"):
    label: str = ""
    size: uint32 = 0
    stride: uint32 = 0


@dataclass
@annotate.final
class MultiArrayLayout(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayLayout_"):
    dim: sequence[MultiArrayDimension] = field(default_factory=list)
    data_offset: uint32 = 0


@dataclass
@annotate.final
class Float64MultiArray(IdlStruct, typename="std_msgs::msg::dds_::Float64MultiArray_"):
    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: sequence[float64] = field(default_factory=list)


# ---- rmw_dds_common: Gid is char[16] since Iron (Jazzy), char[24] in Humble ----


def discovery_types(gid_length):
    """ParticipantEntitiesInfo and its parts for a Gid of `gid_length` bytes."""

    @dataclass
    @annotate.final
    class Gid(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
        data: array[uint8, gid_length] = field(default_factory=lambda: [0] * gid_length)

    @dataclass
    @annotate.final
    class NodeEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
        node_namespace: str = ""
        node_name: str = ""
        reader_gid_seq: sequence[Gid] = field(default_factory=list)
        writer_gid_seq: sequence[Gid] = field(default_factory=list)

    @dataclass
    @annotate.final
    class ParticipantEntitiesInfo(
        IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"
    ):
        gid: Gid = field(default_factory=Gid)
        node_entities_info_seq: sequence[NodeEntitiesInfo] = field(default_factory=list)

    return ParticipantEntitiesInfo


ARM_JOINTS = ["shoulder_flexion", "shoulder_abduction", "shoulder_rotation", "elbow_flexion"]
XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)


def take(reader, n):
    """Up to n samples with data (an instance-state change, e.g. a writer going away, arrives as
    an InvalidSample without data)."""
    return [s for s in reader.take(N=n) if not isinstance(s, InvalidSample)]


def log(*a):
    print("ros2_peer:", *a, file=sys.stderr, flush=True)


def dds_topic(namespace, name):
    """`rt` + the fully qualified name of a relative `name` in `namespace` (rcl's mapping)."""
    ns = namespace.strip("/")
    return f"rt/{ns}/{name}" if ns else f"rt/{name}"


def qos_reliable(depth, durability=None):
    return Qos(
        Policy.Reliability.Reliable(duration(seconds=1)),
        Policy.History.KeepLast(depth),
        durability or Policy.Durability.Volatile,
        XCDR1,
    )


def qos_best_effort(depth):
    return Qos(
        Policy.Reliability.BestEffort,
        Policy.History.KeepLast(depth),
        Policy.Durability.Volatile,
        XCDR1,
    )


class Loop:
    """The three loop topics of one ROS 2 namespace on a Cyclone participant."""

    def __init__(self, args, states_out, commands_out):
        self.dp = DomainParticipant(args.domain)
        ns = args.namespace
        self.velocity = getattr(args, "target_velocity", False)
        self.names = {
            "joint_states": dds_topic(ns, "joint_states"),
            "target": dds_topic(ns, "target_velocity" if self.velocity else "target"),
            "commands": dds_topic(ns, f"{args.controller}/commands"),
        }
        self.t_states = Topic(self.dp, self.names["joint_states"], JointState)
        self.t_target = Topic(self.dp, self.names["target"],
                              TwistStamped if self.velocity else PointStamped)
        self.t_commands = Topic(self.dp, self.names["commands"], Float64MultiArray)
        state_qos = qos_reliable(10) if args.reliability == "reliable" else qos_best_effort(5)
        if states_out:
            self.states = DataWriter(self.dp, self.t_states, state_qos)
            # ros2 topic pub and ros2_control publish targets reliable; our reader asks for it.
            self.target = DataWriter(self.dp, self.t_target, qos_reliable(1))
            self.commands = DataReader(self.dp, self.t_commands, qos_reliable(10))
            self.waitset = WaitSet(self.dp)
            self.waitset.attach(ReadCondition(self.commands, SampleState.Any | ViewState.Any
                                              | InstanceState.Any))
        if commands_out:
            self.states_in = DataReader(self.dp, self.t_states, qos_best_effort(5))
            self.commands_out = DataWriter(self.dp, self.t_commands, qos_reliable(10))
            if self.velocity:
                self.targets_in = DataReader(self.dp, self.t_target, qos_reliable(10))

    def wait_matched(self, entities, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(len(e()) > 0 for e in entities):
                return True
            time.sleep(0.01)
        return False

    def target_msg(self, p):
        if self.velocity:
            return TwistStamped(header=Header(frame_id="world"),
                                twist=Twist(linear=Vector3(x=p[0], y=p[1], z=p[2])))
        return target_msg(p)

    def take_commands(self):
        return [list(s.data) for s in take(self.commands, 100)]


def state_msg(q, v, names=None, stamp=0.0):
    sec = int(math.floor(stamp))
    return JointState(
        header=Header(stamp=Time(sec=sec, nanosec=int((stamp - sec) * 1e9)), frame_id=""),
        name=list(names or ARM_JOINTS),
        position=list(q),
        velocity=list(v),
        effort=[],
    )


def target_msg(p):
    return PointStamped(header=Header(frame_id="world"), point=Point(x=p[0], y=p[1], z=p[2]))


def test_state(k):
    """A deterministic, varied, in-range arm state for step k."""
    q = [0.6 + 0.4 * math.sin(0.07 * k), 0.5 + 0.3 * math.cos(0.05 * k), 0.2 * math.sin(0.11 * k),
         1.0 + 0.5 * math.sin(0.03 * k)]
    v = [0.8 * math.cos(0.09 * k), -0.5 * math.sin(0.04 * k), 0.3 * math.cos(0.13 * k),
         0.4 * math.sin(0.06 * k)]
    return q, v


TARGET = [0.25, 0.0, -0.3]


def answer(loop, msg, timeout):
    """Publishes `msg` and returns the first command that arrives after it, with the time it
    took in ns (None, None on timeout)."""
    loop.take_commands()
    t0 = time.perf_counter_ns()
    loop.states.write(msg)
    end = t0 + int(timeout * 1e9)
    while True:
        got = take(loop.commands, 1)
        if got:
            return list(got[0].data), time.perf_counter_ns() - t0
        left = end - time.perf_counter_ns()
        if left <= 0:
            return None, None
        loop.waitset.wait(duration(microseconds=max(1, left // 1000)))


def start_robot(args):
    loop = Loop(args, states_out=True, commands_out=False)
    if not loop.wait_matched(
        [loop.states.get_matched_subscriptions, loop.target.get_matched_subscriptions,
         loop.commands.get_matched_publications], args.discovery_timeout):
        log("no match with the node on", loop.names)
        print(json.dumps({"error": "no match", "topics": loop.names}))
        sys.exit(2)
    log("matched on", loop.names)
    # Warm-up: target and state until the node answers with a policy (non-zero) command. The
    # target goes again each time: our side may match a writer a little after the writer saw the
    # match, and a volatile writer does not resend to readers that match later.
    q, v = test_state(0)
    live = False
    for _ in range(200):
        loop.target.write(loop.target_msg(TARGET))
        u, _ = answer(loop, state_msg(q, v), 0.05)
        if u is not None and any(x != 0.0 for x in u):
            live = True
            break
    if not live:
        print(json.dumps({"error": "the node never answered with a policy command"}))
        sys.exit(2)
    time.sleep(0.05)
    loop.take_commands()
    return loop


def mode_robot(args):
    loop = start_robot(args)
    pairs = []
    for k in range(args.count):
        q, v = test_state(k + 1)
        u, _ = answer(loop, state_msg(q, v), args.answer_timeout)
        pairs.append({"q": q, "v": v, "u": u})
    print(json.dumps({"target": TARGET, "pairs": pairs, "topics": loop.names}))


def mode_bad(args):
    loop = start_robot(args)
    q, v = test_state(1)
    nan_q = list(q)
    nan_q[1] = float("nan")
    bad = [
        ("nan_position", state_msg(nan_q, v)),
        ("nan_velocity", state_msg(q, [v[0], v[1], float("inf"), v[3]])),
        ("wrong_names", state_msg(q, v, names=["elbow", "wrist", "a", "b"])),
        ("unknown_joint", state_msg(q + [0.0], v + [0.0], names=ARM_JOINTS + ["wrist"])),
        ("missing_joint", state_msg(q[:3], v[:3], names=ARM_JOINTS[:3])),
        ("wrong_lengths", state_msg(q[:2], v, names=ARM_JOINTS)),
        ("no_velocities", state_msg(q, [], names=ARM_JOINTS)),
    ]
    answered_bad = {}
    for _ in range(args.count):
        for what, msg in bad:
            u, _ = answer(loop, msg, 0.02)
            answered_bad[what] = answered_bad.get(what, 0) + (u is not None)
        loop.target.write(target_msg([float("nan"), 0.0, 0.0]))
    time.sleep(0.1)
    # The NaN target was refused, so the last good one still holds.
    loop.target.write(target_msg(TARGET))
    time.sleep(0.1)
    loop.take_commands()
    pairs = []
    for k in range(args.count):
        q, v = test_state(k + 100)
        u, _ = answer(loop, state_msg(q, v), args.answer_timeout)
        pairs.append({"q": q, "v": v, "u": u})
    print(json.dumps({"target": TARGET, "pairs": pairs, "answered_bad": answered_bad,
                      "bad_sent": {w: args.count for w, _ in bad}}))


def controller_command(stamp_sec, stamp_nanosec):
    """The torque the peer commands for the state stamped t: a function of t only, so a
    republished state gets the same answer."""
    t = stamp_sec + stamp_nanosec * 1e-9
    return [2.0 * math.sin(3.0 * t), 1.5 * math.cos(2.0 * t), 0.5, -1.0 + math.sin(t)]


def command_msg(u):
    return Float64MultiArray(
        layout=MultiArrayLayout(dim=[MultiArrayDimension("joints", len(u), 1)]), data=list(u))


def mode_controller(args):
    loop = Loop(args, states_out=False, commands_out=True)
    if not loop.wait_matched(
        [loop.states_in.get_matched_publications, loop.commands_out.get_matched_subscriptions],
        args.discovery_timeout):
        print(json.dumps({"error": "no match", "topics": loop.names}))
        sys.exit(2)
    log("matched on", loop.names)
    seen = {}
    order = []
    bad_sent = 0
    targets = []
    end = time.monotonic() + args.seconds
    idle_since = time.monotonic()
    while time.monotonic() < end:
        got = take(loop.states_in, 10)
        if not got:
            # The simulator has finished: no state for a while after some arrived.
            if order and time.monotonic() - idle_since > 2.0:
                break
            time.sleep(0.0005)
            continue
        idle_since = time.monotonic()
        if loop.velocity:
            for t in take(loop.targets_in, 100):
                v = t.twist.linear
                targets.append([v.x, v.y, v.z])
        for s in got:
            key = (s.header.stamp.sec, s.header.stamp.nanosec)
            u = controller_command(*key)
            if loop.velocity:
                u = u[:2]
            if key not in seen:
                seen[key] = {"stamp": [key[0], key[1]], "name": list(s.name),
                             "position": list(s.position), "velocity": list(s.velocity),
                             "effort": list(s.effort), "u": u}
                order.append(key)
                if args.bad_every and (len(order) - 1) % args.bad_every == 0:
                    # Bad commands first (the simulator must refuse and count them), then the
                    # good one; the writer is reliable, so they arrive in this order.
                    loop.commands_out.write(command_msg([u[0], float("nan")] + u[2:]))
                    loop.commands_out.write(command_msg(u[:-1]))
                    bad_sent += 2
            loop.commands_out.write(command_msg(u))
    print(json.dumps({"states": [seen[k] for k in order], "bad_sent": bad_sent,
                      "targets": targets, "topics": loop.names}))


def gid_hex(g):
    """A Gid as the hex of a DDS GUID (16 bytes; Humble pads it with 8 zero bytes)."""
    return bytes(g.data[:16]).hex()


def mode_graph(args):
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsParticipant, \
        BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription

    dp = DomainParticipant(args.domain)
    topic = Topic(dp, "ros_discovery_info", discovery_types(args.gid_length))
    # rmw's own reader: reliable, transient local, keep last (the writer keeps the latest).
    reader = DataReader(dp, topic, qos_reliable(100, Policy.Durability.TransientLocal))
    pubs = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)
    subs = BuiltinDataReader(dp, BuiltinTopicDcpsSubscription)
    dcps_participants = BuiltinDataReader(dp, BuiltinTopicDcpsParticipant)
    known_participants = set()
    want = set(args.expect or [])
    participants = {}
    writers = {}
    readers = {}
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        for s in take(reader, 100):
            participants[gid_hex(s.gid)] = s
        for e in take(pubs, 100):
            writers[e.key.bytes.hex()] = e.topic_name
        for e in take(subs, 100):
            readers[e.key.bytes.hex()] = e.topic_name
        for e in take(dcps_participants, 100):
            known_participants.add(e.key.bytes.hex())
        infos = [n for p in participants.values() for n in p.node_entities_info_seq]
        names = {f"{n.node_namespace.rstrip('/')}/{n.node_name}" for n in infos}
        # Done when every expected node is announced and every endpoint it lists is known
        # from DDS discovery (so `ros2 topic info -v` could name its node).
        resolved = all(gid_hex(g) in writers for n in infos for g in n.writer_gid_seq) and all(
            gid_hex(g) in readers for n in infos for g in n.reader_gid_seq)
        resolved = resolved and all(g in known_participants for g in participants)
        if want and want <= names and resolved:
            break
        time.sleep(0.05)
    out = []
    for pgid, p in participants.items():
        for n in p.node_entities_info_seq:
            out.append({
                "participant_gid": pgid,
                # the Gid is the DDS participant's GUID, as rmw_dds_common's graph expects
                "participant_is_dds_participant": pgid in known_participants,
                "namespace": n.node_namespace,
                "name": n.node_name,
                "writers": sorted(writers.get(gid_hex(g), "?" + gid_hex(g)) for g in n.writer_gid_seq),
                "readers": sorted(readers.get(gid_hex(g), "?" + gid_hex(g)) for g in n.reader_gid_seq),
            })
    print(json.dumps({"nodes": out, "gid_length": args.gid_length}))


def mode_bench(args):
    loop = start_robot(args)
    lat = []
    missed = 0
    period = 1.0 / args.rate
    next_t = time.perf_counter()
    for k in range(args.count):
        q, v = test_state(k)
        u, dt = answer(loop, state_msg(q, v), 0.1)
        if u is None:
            missed += 1
        else:
            lat.append(dt / 1e3)
        next_t += period
        pause = next_t - time.perf_counter()
        if pause > 0:
            time.sleep(pause)
        else:
            next_t = time.perf_counter()
    lat.sort()

    def pct(p):
        return lat[min(len(lat) - 1, round((len(lat) - 1) * p))] if lat else float("nan")

    print(json.dumps({"sent": args.count, "answered": len(lat), "missed": missed,
                      "p50_us": pct(0.5), "p99_us": pct(0.99), "max_us": lat[-1] if lat else None}))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=["robot", "controller", "bad", "graph", "bench"])
    p.add_argument("--domain", type=int, required=True)
    p.add_argument("--namespace", default="")
    p.add_argument("--controller", default="effort_controller")
    p.add_argument("--reliability", choices=["reliable", "best_effort"], default="best_effort",
                   help="QoS of the joint state writer (robot, bad, bench)")
    p.add_argument("--count", type=int, default=200)
    p.add_argument("--target-velocity", action="store_true",
                   help="robot: the target as a TwistStamped on target_velocity")
    p.add_argument("--rate", type=float, default=500.0, help="bench: states per second at most")
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--discovery-timeout", type=float, default=20.0)
    p.add_argument("--answer-timeout", type=float, default=2.0)
    p.add_argument("--bad-every", type=int, default=0,
                   help="controller: before every N-th state's command, a NaN and a short one")
    p.add_argument("--expect", action="append", help="graph: a node's fully qualified name")
    p.add_argument("--gid-length", type=int, default=16,
                   help="graph: bytes of rmw_dds_common/Gid (16 since Iron, 24 in Humble)")
    args = p.parse_args()
    {"robot": mode_robot, "controller": mode_controller, "bad": mode_bad, "graph": mode_graph,
     "bench": mode_bench}[args.mode](args)


if __name__ == "__main__":
    main()
