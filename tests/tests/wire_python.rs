//! The RViz messages (`tf2_msgs/TFMessage`, `geometry_msgs/TransformStamped`,
//! `std_msgs/String`, `visualization_msgs/Marker`) and the velocity target
//! (`geometry_msgs/TwistStamped`) encode to the same bytes as Eclipse Cyclone
//! DDS's CDR encoder gives for the same values (`tests/python/wire_check.py`, IDL declared from
//! the `.msg` files, independent of `cdr-encoding`), and decode back.
//!
//! Needs python3 with `cyclonedds`: without it the test prints `SKIPPED`, under CI it fails.

use std::path::Path;
use std::process::Command;

use msgs::wire::*;

fn python_hex() -> Option<serde_json::Value> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/wire_check.py");
    let out = Command::new("python3").arg(script).output().ok()?;
    if !out.status.success() {
        eprintln!("{}", String::from_utf8_lossy(&out.stderr));
        return None;
    }
    serde_json::from_slice(&out.stdout).ok()
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn round_trip<T: RosMessage + PartialEq + std::fmt::Debug>(msg: &T, want: &serde_json::Value) {
    let bytes = encode(msg).unwrap();
    assert_eq!(
        hex(&bytes),
        want.as_str().unwrap(),
        "{} differs from Cyclone DDS's encoding",
        T::TYPE_NAME
    );
    assert_eq!(&decode::<T>(&bytes).unwrap(), msg);
    // Every truncation is an error, never a panic.
    for n in 0..bytes.len() {
        assert!(
            decode::<T>(&bytes[..n]).is_err(),
            "{} truncated to {n}",
            T::TYPE_NAME
        );
    }
}

#[test]
fn rviz_messages_match_cyclone_dds_bytes() {
    let Some(want) = python_hex() else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must install the Python package cyclonedds"
        );
        println!(
            "SKIPPED rviz_messages_match_cyclone_dds_bytes: python3 with cyclonedds not found"
        );
        return;
    };
    let stamp = Time {
        sec: 7,
        nanosec: 250_000_000,
    };
    let tf = TransformStamped {
        header: Header {
            stamp,
            frame_id: "world".into(),
        },
        child_frame_id: "upper_arm".into(),
        transform: Transform {
            translation: Vector3 {
                x: 0.1,
                y: -0.2,
                z: 0.3,
            },
            rotation: Quaternion {
                x: 0.0,
                y: 0.5,
                z: 0.0,
                w: 0.8660254037844386,
            },
        },
    };
    let tf2 = TransformStamped {
        header: Header {
            stamp,
            frame_id: "upper_arm".into(),
        },
        child_frame_id: "hand_tip".into(),
        transform: Transform {
            translation: Vector3 {
                x: 0.0,
                y: 0.0,
                z: -0.35,
            },
            rotation: Quaternion::default(),
        },
    };
    round_trip(&tf, &want["transform_stamped"]);
    round_trip(
        &TFMessage {
            transforms: vec![tf, tf2],
        },
        &want["tf_message"],
    );
    round_trip(
        &StringMsg {
            data: "<robot name=\"arm\"/>".into(),
        },
        &want["string"],
    );
    let marker = Marker {
        header: Header {
            stamp,
            frame_id: "world".into(),
        },
        ns: "target".into(),
        id: 1,
        kind: Marker::SPHERE,
        action: Marker::ADD,
        pose: Pose {
            position: Point {
                x: 0.3,
                y: 0.1,
                z: 1.2,
            },
            orientation: Quaternion::default(),
        },
        scale: Vector3 {
            x: 0.05,
            y: 0.05,
            z: 0.05,
        },
        color: ColorRGBA {
            r: 1.0,
            g: 0.5,
            b: 0.0,
            a: 0.9,
        },
        lifetime: Duration::default(),
        frame_locked: false,
        points: vec![Point {
            x: 1.0,
            y: 2.0,
            z: 3.0,
        }],
        colors: vec![ColorRGBA {
            r: 0.25,
            g: 0.5,
            b: 0.75,
            a: 1.0,
        }],
        texture_resource: String::new(),
        texture: CompressedImage {
            header: Header::default(),
            format: "png".into(),
            data: vec![1, 2, 3],
        },
        uv_coordinates: vec![UVCoordinate { u: 0.5, v: 0.25 }],
        text: "target".into(),
        mesh_resource: String::new(),
        mesh_file: MeshFile {
            filename: "m".into(),
            data: vec![9],
        },
        mesh_use_embedded_materials: true,
    };
    round_trip(&marker, &want["marker"]);
    let twist = TwistStamped {
        header: Header {
            stamp,
            frame_id: "odom".into(),
        },
        twist: Twist {
            linear: Vector3 {
                x: 0.12,
                y: -0.03,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.4,
            },
        },
    };
    round_trip(&twist, &want["twist_stamped"]);
    // What policy_node reads from Cyclone's bytes: the linear part and the stamp.
    let bytes: Vec<u8> = (0..want["twist_stamped"].as_str().unwrap().len() / 2)
        .map(|i| {
            u8::from_str_radix(
                &want["twist_stamped"].as_str().unwrap()[2 * i..2 * i + 2],
                16,
            )
            .unwrap()
        })
        .collect();
    assert_eq!(
        TargetMessage::TwistStamped.decode(&bytes).unwrap(),
        ([0.12, -0.03, 0.0], 7.25)
    );
    assert_eq!(
        Marker::dds_type_name(),
        "visualization_msgs::msg::dds_::Marker_"
    );
    assert_eq!(
        TFMessage::dds_type_name(),
        "tf2_msgs::msg::dds_::TFMessage_"
    );
}
