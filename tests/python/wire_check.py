#!/usr/bin/env python3
"""Serializes the RViz messages sim_node publishes (tf2_msgs/TFMessage,
geometry_msgs/TransformStamped, std_msgs/String, visualization_msgs/Marker) and the velocity
target policy_node reads (geometry_msgs/TwistStamped) with Eclipse Cyclone
DDS's own CDR encoder (the `cyclonedds` Python package), from IDL structs declared here from the
ROS 2 .msg files, and prints one JSON object {name: hex}. tests/tests/wire_python.rs builds the
same values in Rust and compares the bytes: an encoder independent of cdr-encoding."""

import json
import sys
from dataclasses import dataclass, field

try:
    from cyclonedds.idl import IdlStruct
    import cyclonedds.idl.annotations as annotate
    from cyclonedds.idl.types import float32, float64, int32, sequence, uint8, uint32
    from cyclonedds.idl._support import Endianness
except ImportError as e:
    print(f"wire_check.py needs cyclonedds (pip install cyclonedds): {e}", file=sys.stderr)
    sys.exit(3)


@dataclass
@annotate.final
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
@annotate.final
class Duration(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
@annotate.final
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
@annotate.final
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str = ""


@dataclass
@annotate.final
class ColorRGBA(IdlStruct, typename="std_msgs::msg::dds_::ColorRGBA_"):
    r: float32 = 0.0
    g: float32 = 0.0
    b: float32 = 0.0
    a: float32 = 0.0


@dataclass
@annotate.final
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
@annotate.final
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
@annotate.final
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
@annotate.final
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
@annotate.final
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
@annotate.final
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass
@annotate.final
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped] = field(default_factory=list)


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
class CompressedImage(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
    header: Header = field(default_factory=Header)
    format: str = ""
    data: sequence[uint8] = field(default_factory=list)


@dataclass
@annotate.final
class UVCoordinate(IdlStruct, typename="visualization_msgs::msg::dds_::UVCoordinate_"):
    u: float32 = 0.0
    v: float32 = 0.0


@dataclass
@annotate.final
class MeshFile(IdlStruct, typename="visualization_msgs::msg::dds_::MeshFile_"):
    filename: str = ""
    data: sequence[uint8] = field(default_factory=list)


@dataclass
@annotate.final
class Marker(IdlStruct, typename="visualization_msgs::msg::dds_::Marker_"):
    header: Header = field(default_factory=Header)
    ns: str = ""
    id: int32 = 0
    type: int32 = 0
    action: int32 = 0
    pose: Pose = field(default_factory=Pose)
    scale: Vector3 = field(default_factory=Vector3)
    color: ColorRGBA = field(default_factory=ColorRGBA)
    lifetime: Duration = field(default_factory=Duration)
    frame_locked: bool = False
    points: sequence[Point] = field(default_factory=list)
    colors: sequence[ColorRGBA] = field(default_factory=list)
    texture_resource: str = ""
    texture: CompressedImage = field(default_factory=CompressedImage)
    uv_coordinates: sequence[UVCoordinate] = field(default_factory=list)
    text: str = ""
    mesh_resource: str = ""
    mesh_file: MeshFile = field(default_factory=MeshFile)
    mesh_use_embedded_materials: bool = False


def hx(msg):
    return msg.serialize(endianness=Endianness.Little, use_version_2=False).hex()


def main():
    stamp = Time(sec=7, nanosec=250_000_000)
    tf = TransformStamped(
        header=Header(stamp=stamp, frame_id="world"),
        child_frame_id="upper_arm",
        transform=Transform(translation=Vector3(0.1, -0.2, 0.3),
                            rotation=Quaternion(0.0, 0.5, 0.0, 0.8660254037844386)))
    tf2 = TransformStamped(header=Header(stamp=stamp, frame_id="upper_arm"),
                           child_frame_id="hand_tip",
                           transform=Transform(translation=Vector3(0.0, 0.0, -0.35)))
    marker = Marker(
        header=Header(stamp=stamp, frame_id="world"), ns="target", id=1, type=2, action=0,
        pose=Pose(position=Point(0.3, 0.1, 1.2)), scale=Vector3(0.05, 0.05, 0.05),
        color=ColorRGBA(1.0, 0.5, 0.0, 0.9), lifetime=Duration(0, 0), frame_locked=False,
        points=[Point(1.0, 2.0, 3.0)], colors=[ColorRGBA(0.25, 0.5, 0.75, 1.0)],
        texture_resource="", texture=CompressedImage(format="png", data=[1, 2, 3]),
        uv_coordinates=[UVCoordinate(0.5, 0.25)], text="target", mesh_resource="",
        mesh_file=MeshFile(filename="m", data=[9]), mesh_use_embedded_materials=True)
    out = {
        "transform_stamped": hx(tf),
        "tf_message": hx(TFMessage(transforms=[tf, tf2])),
        "string": hx(String(data="<robot name=\"arm\"/>")),
        "marker": hx(marker),
        "twist_stamped": hx(TwistStamped(
            header=Header(stamp=stamp, frame_id="odom"),
            twist=Twist(linear=Vector3(0.12, -0.03, 0.0), angular=Vector3(0.0, 0.0, 0.4)))),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
