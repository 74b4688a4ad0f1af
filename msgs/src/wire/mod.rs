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

#[cfg(test)]
mod tests;
