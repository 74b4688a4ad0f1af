//! The wire messages: ROS 2 standard types, field for field as their `.msg` definitions, and the
//! CDR encoding every rmw implementation puts on the wire.
//!
//! A serialized message is a 4-byte encapsulation header (`00 01 00 00`: plain CDR, little
//! endian; `00 00 00 00` is the big-endian form, which [`decode`] also reads) followed by the
//! CDR body, with every primitive aligned to its size relative to the start of the body. This is
//! the payload rmw_zenoh publishes and what DDS carries in a serialized-payload submessage, so
//! the zenoh and ROS 2 front ends move the same bytes.
//!
//! The encoder is `cdr-encoding`, the serde CDR implementation RustDDS (and so ros2-client)
//! uses. Decoding never panics on hostile input: truncated, oversized or garbage payloads come
//! back as a [`WireError`]. Checking the *values* (finite numbers, lengths that agree, known joint
//! names) is the receiving node's job, since only it knows what it expects.

use byteorder::{BigEndian, LittleEndian};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// Encapsulation identifier of plain CDR, little endian (OMG DDS-XTypes, table 60).
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Encapsulation identifier of plain CDR, big endian.
pub const CDR_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// Largest payload [`decode`] accepts (1 MiB): far above any joint state, small enough that a
/// hostile length prefix cannot make a node allocate without bound.
pub const MAX_PAYLOAD: usize = 1 << 20;

/// Why a payload could not be decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    #[error("payload of {0} bytes is shorter than the 4-byte CDR encapsulation header")]
    NoHeader(usize),
    #[error("payload of {0} bytes exceeds the {MAX_PAYLOAD}-byte limit")]
    TooLarge(usize),
    #[error("unsupported encapsulation {0:02x?} (expected plain CDR, 00 01 or 00 00)")]
    Encapsulation([u8; 2]),
    #[error("malformed CDR body: {0}")]
    Body(String),
    #[error("encoding failed: {0}")]
    Encode(String),
}

/// A ROS 2 message type: its fully qualified type name, as rmw implementations spell it.
pub trait RosMessage: Serialize + DeserializeOwned {
    /// `package/msg/Type`, e.g. `sensor_msgs/msg/JointState`.
    const TYPE_NAME: &'static str;
    /// The DDS type name (`package::msg::dds_::Type_`), what ROS 2 registers with DDS.
    fn dds_type_name() -> String {
        let mut parts = Self::TYPE_NAME.split('/');
        let (pkg, kind, name) = (
            parts.next().unwrap_or_default(),
            parts.next().unwrap_or_default(),
            parts.next().unwrap_or_default(),
        );
        format!("{pkg}::{kind}::dds_::{name}_")
    }
}

/// Serializes `msg` as a complete little-endian CDR payload, header included.
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, WireError> {
    let mut out = CDR_LE.to_vec();
    let body = cdr_encoding::to_vec::<T, LittleEndian>(msg)
        .map_err(|e| WireError::Encode(e.to_string()))?;
    out.extend_from_slice(&body);
    Ok(out)
}

/// Reads a complete CDR payload (header and body) of either byte order.
pub fn decode<T: DeserializeOwned>(payload: &[u8]) -> Result<T, WireError> {
    if payload.len() < 4 {
        return Err(WireError::NoHeader(payload.len()));
    }
    if payload.len() > MAX_PAYLOAD {
        return Err(WireError::TooLarge(payload.len()));
    }
    let (header, body) = payload.split_at(4);
    let result = match [header[0], header[1]] {
        [0x00, 0x01] => cdr_encoding::from_bytes::<T, LittleEndian>(body),
        [0x00, 0x00] => cdr_encoding::from_bytes::<T, BigEndian>(body),
        other => return Err(WireError::Encapsulation(other)),
    };
    result
        .map(|(msg, _)| msg)
        .map_err(|e| WireError::Body(e.to_string()))
}

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// The time `seconds` after the epoch (negative and non-finite inputs clamp to zero).
    pub fn from_secs(seconds: f64) -> Time {
        if !(seconds.is_finite() && seconds > 0.0) {
            return Time::default();
        }
        let sec = seconds.floor().min(i32::MAX as f64);
        let nanosec = (((seconds - sec) * 1e9).round() as u32).min(999_999_999);
        Time {
            sec: sec as i32,
            nanosec,
        }
    }

    /// Seconds since the epoch.
    pub fn as_secs(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// `std_msgs/msg/Header`: a stamp and the coordinate frame the data is in.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`: what ros2_control's joint_state_broadcaster publishes.
/// `position`, `velocity` and `effort` are either empty or as long as `name`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

impl RosMessage for JointState {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/JointState";
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Point {
    pub fn to_array(self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }
    pub fn from_array(p: [f64; 3]) -> Point {
        Point {
            x: p[0],
            y: p[1],
            z: p[2],
        }
    }
}

/// `geometry_msgs/msg/PointStamped`: the reach target.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PointStamped {
    pub header: Header,
    pub point: Point,
}

impl RosMessage for PointStamped {
    const TYPE_NAME: &'static str = "geometry_msgs/msg/PointStamped";
}

impl PointStamped {
    /// What a policy reads from it as its target ([`TargetMessage`]): the point and the stamp (s).
    pub fn target_value(&self) -> ([f64; 3], f64) {
        (self.point.to_array(), self.header.stamp.as_secs())
    }

    /// The message carrying target `value`, stamped `header` (the inverse of `target_value`).
    pub fn from_target(header: Header, value: [f64; 3]) -> PointStamped {
        PointStamped {
            header,
            point: Point::from_array(value),
        }
    }
}

/// `std_msgs/msg/MultiArrayDimension`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    pub label: String,
    pub size: u32,
    pub stride: u32,
}

/// `std_msgs/msg/MultiArrayLayout`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    pub dim: Vec<MultiArrayDimension>,
    pub data_offset: u32,
}

/// `std_msgs/msg/Float64MultiArray`: what ros2_control's forward command controllers take.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Float64MultiArray {
    pub layout: MultiArrayLayout,
    pub data: Vec<f64>,
}

impl RosMessage for Float64MultiArray {
    const TYPE_NAME: &'static str = "std_msgs/msg/Float64MultiArray";
}

impl Float64MultiArray {
    /// A one-dimensional command vector. The layout names the dimension `label` with size and
    /// stride `data.len()`, as ROS 2 tools expect of a vector (forward command controllers read
    /// `data` only, so any layout works for them).
    pub fn vector(label: &str, data: Vec<f64>) -> Float64MultiArray {
        let n = data.len() as u32;
        Float64MultiArray {
            layout: MultiArrayLayout {
                dim: vec![MultiArrayDimension {
                    label: label.to_string(),
                    size: n,
                    stride: n,
                }],
                data_offset: 0,
            },
            data,
        }
    }
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Vector3 {
    pub fn to_array(self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }

    pub fn from_array(v: [f64; 3]) -> Vector3 {
        Vector3 {
            x: v[0],
            y: v[1],
            z: v[2],
        }
    }
}

/// `geometry_msgs/msg/Twist`: linear (m/s) and angular (rad/s) velocity.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// `geometry_msgs/msg/TwistStamped`: a velocity target (the swimmer's, its linear part).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    pub header: Header,
    pub twist: Twist,
}

impl RosMessage for TwistStamped {
    const TYPE_NAME: &'static str = "geometry_msgs/msg/TwistStamped";
}

impl TwistStamped {
    /// What a policy reads from it as its target ([`TargetMessage`]): the linear velocity and the
    /// stamp (s).
    pub fn target_value(&self) -> ([f64; 3], f64) {
        (self.twist.linear.to_array(), self.header.stamp.as_secs())
    }

    /// The message carrying target velocity `value`, stamped `header`, its angular part zero
    /// (the inverse of `target_value`).
    pub fn from_target(header: Header, value: [f64; 3]) -> TwistStamped {
        TwistStamped {
            header,
            twist: Twist {
                linear: Vector3::from_array(value),
                angular: Vector3::default(),
            },
        }
    }
}

/// The standard message a task input (a policy's target) travels in, and the three numbers
/// the policy reads from it. Serialized as its type name, `geometry_msgs/msg/PointStamped`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum TargetMessage {
    /// `geometry_msgs/msg/PointStamped`: its point (a reach target, the ball's goal).
    #[default]
    PointStamped,
    /// `geometry_msgs/msg/TwistStamped`: its linear velocity (the swimmer's target velocity);
    /// the angular part is not read.
    TwistStamped,
}

impl TargetMessage {
    /// Every supported message, for error messages.
    pub const ALL: [TargetMessage; 2] = [TargetMessage::PointStamped, TargetMessage::TwistStamped];

    /// `package/msg/Type`.
    pub fn type_name(self) -> &'static str {
        match self {
            TargetMessage::PointStamped => PointStamped::TYPE_NAME,
            TargetMessage::TwistStamped => TwistStamped::TYPE_NAME,
        }
    }

    /// The message type named `name` (`package/msg/Type`), if supported.
    pub fn from_type_name(name: &str) -> Option<TargetMessage> {
        Self::ALL.into_iter().find(|m| m.type_name() == name)
    }

    /// Decodes a payload of this message: the three numbers the policy reads and the stamp (s).
    /// Values are not checked (the receiver refuses non-finite ones).
    pub fn decode(self, payload: &[u8]) -> Result<([f64; 3], f64), WireError> {
        Ok(match self {
            TargetMessage::PointStamped => decode::<PointStamped>(payload)?.target_value(),
            TargetMessage::TwistStamped => decode::<TwistStamped>(payload)?.target_value(),
        })
    }

    /// Encodes `value` as this message, stamped `header` (the twist's angular part zero).
    pub fn encode(self, header: Header, value: [f64; 3]) -> Result<Vec<u8>, WireError> {
        match self {
            TargetMessage::PointStamped => encode(&PointStamped::from_target(header, value)),
            TargetMessage::TwistStamped => encode(&TwistStamped::from_target(header, value)),
        }
    }
}

impl TryFrom<String> for TargetMessage {
    type Error = String;

    fn try_from(name: String) -> Result<Self, String> {
        TargetMessage::from_type_name(&name).ok_or_else(|| {
            format!(
                "target message {name:?} is not supported (supported: {})",
                TargetMessage::ALL.map(TargetMessage::type_name).join(", ")
            )
        })
    }
}

impl From<TargetMessage> for String {
    fn from(m: TargetMessage) -> String {
        m.type_name().into()
    }
}

impl std::fmt::Display for TargetMessage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.type_name())
    }
}

/// `geometry_msgs/msg/Quaternion` (x, y, z, w; the identity is w = 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`: the pose of `child_frame_id` in `header.frame_id`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

impl RosMessage for TransformStamped {
    const TYPE_NAME: &'static str = "geometry_msgs/msg/TransformStamped";
}

/// `tf2_msgs/msg/TFMessage`: what `/tf` and `/tf_static` carry.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TFMessage {
    pub transforms: Vec<TransformStamped>,
}

impl RosMessage for TFMessage {
    const TYPE_NAME: &'static str = "tf2_msgs/msg/TFMessage";
}

/// `std_msgs/msg/String` (`/robot_description` carries the URDF in one).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StringMsg {
    pub data: String,
}

impl RosMessage for StringMsg {
    const TYPE_NAME: &'static str = "std_msgs/msg/String";
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

/// `std_msgs/msg/ColorRGBA` (0 to 1).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRGBA {
    pub r: f32,
    pub g: f32,
    pub b: f32,
    pub a: f32,
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}

/// `sensor_msgs/msg/CompressedImage` (a marker's texture; empty here).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/UVCoordinate`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UVCoordinate {
    pub u: f32,
    pub v: f32,
}

/// `visualization_msgs/msg/MeshFile`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MeshFile {
    pub filename: String,
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/Marker`, with the texture and mesh-file fields ROS 2 has had since
/// Humble (the layout of Humble and Jazzy alike).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    pub header: Header,
    pub ns: String,
    pub id: i32,
    pub kind: i32,
    pub action: i32,
    pub pose: Pose,
    pub scale: Vector3,
    pub color: ColorRGBA,
    pub lifetime: Duration,
    pub frame_locked: bool,
    pub points: Vec<Point>,
    pub colors: Vec<ColorRGBA>,
    pub texture_resource: String,
    pub texture: CompressedImage,
    pub uv_coordinates: Vec<UVCoordinate>,
    pub text: String,
    pub mesh_resource: String,
    pub mesh_file: MeshFile,
    pub mesh_use_embedded_materials: bool,
}

impl Marker {
    /// `type` (a Rust keyword, so the field is `kind`): a sphere.
    pub const SPHERE: i32 = 2;
    /// `action`: add or modify.
    pub const ADD: i32 = 0;
}

impl RosMessage for Marker {
    const TYPE_NAME: &'static str = "visualization_msgs/msg/Marker";
}

#[cfg(test)]
mod tests;
