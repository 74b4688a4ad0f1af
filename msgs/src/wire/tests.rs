//! The encodings below were derived by hand from the CDR rules (OMG CDR, little endian: each
//! primitive aligned to its own size from the start of the body; a string is a u32 length that
//! counts its NUL terminator, then the bytes and the NUL; a sequence is a u32 count, then the
//! elements) and the `.msg` field order. They are not produced by the encoder under test.

use super::*;

fn le_f64(x: f64) -> [u8; 8] {
    x.to_le_bytes()
}

#[test]
fn joint_state_matches_hand_derived_bytes() {
    let msg = JointState {
        header: Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: String::new(),
        },
        name: vec!["a".into()],
        position: vec![1.0],
        velocity: vec![],
        effort: vec![],
    };
    let mut want = CDR_LE.to_vec();
    want.extend([1, 0, 0, 0]); // 0: stamp.sec
    want.extend([2, 0, 0, 0]); // 4: stamp.nanosec
    want.extend([1, 0, 0, 0, 0]); // 8: frame_id "" = length 1, NUL
    want.extend([0, 0, 0]); // 13: pad to 16
    want.extend([1, 0, 0, 0]); // 16: name count
    want.extend([2, 0, 0, 0, b'a', 0]); // 20: "a"
    want.extend([0, 0]); // 26: pad to 28
    want.extend([1, 0, 0, 0]); // 28: position count
    want.extend(le_f64(1.0)); // 32: position[0], 8-aligned
    want.extend([0, 0, 0, 0]); // 40: velocity count
    want.extend([0, 0, 0, 0]); // 44: effort count
    assert_eq!(encode(&msg).unwrap(), want);
    assert_eq!(decode::<JointState>(&want).unwrap(), msg);
    assert_eq!(JointState::TYPE_NAME, "sensor_msgs/msg/JointState");
    assert_eq!(
        JointState::dds_type_name(),
        "sensor_msgs::msg::dds_::JointState_"
    );
}

#[test]
fn point_stamped_matches_hand_derived_bytes() {
    let msg = PointStamped {
        header: Header {
            stamp: Time::default(),
            frame_id: "world".into(),
        },
        point: Point {
            x: 0.25,
            y: -1.5,
            z: 3.0,
        },
    };
    let mut want = CDR_LE.to_vec();
    want.extend([0; 8]); // 0: stamp
    want.extend([6, 0, 0, 0]); // 8: "world" + NUL = 6
    want.extend(b"world\0"); // 12..18
    want.extend([0; 6]); // 18: pad to 24 for the f64s
    want.extend(le_f64(0.25));
    want.extend(le_f64(-1.5));
    want.extend(le_f64(3.0));
    assert_eq!(encode(&msg).unwrap(), want);
    assert_eq!(decode::<PointStamped>(&want).unwrap(), msg);
    assert_eq!(PointStamped::TYPE_NAME, "geometry_msgs/msg/PointStamped");
}

#[test]
fn twist_stamped_matches_hand_derived_bytes_and_targets_decode_by_message() {
    let msg = TwistStamped {
        header: Header {
            stamp: Time { sec: 3, nanosec: 0 },
            frame_id: "odom".into(),
        },
        twist: Twist {
            linear: Vector3 {
                x: 0.1,
                y: -0.02,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.5,
            },
        },
    };
    let mut want = CDR_LE.to_vec();
    want.extend([3, 0, 0, 0, 0, 0, 0, 0]); // 0: stamp
    want.extend([5, 0, 0, 0]); // 8: "odom" + NUL = 5
    want.extend(b"odom\0"); // 12..17
    want.extend([0; 7]); // 17: pad to 24 for the f64s
    for x in [0.1, -0.02, 0.0, 0.0, 0.0, 0.5] {
        want.extend(le_f64(x));
    }
    assert_eq!(encode(&msg).unwrap(), want);
    assert_eq!(decode::<TwistStamped>(&want).unwrap(), msg);
    assert_eq!(TwistStamped::TYPE_NAME, "geometry_msgs/msg/TwistStamped");
    assert_eq!(
        TwistStamped::dds_type_name(),
        "geometry_msgs::msg::dds_::TwistStamped_"
    );

    // A velocity target is the twist's linear part; the angular part is not read.
    let m = TargetMessage::TwistStamped;
    assert_eq!(m.decode(&want).unwrap(), ([0.1, -0.02, 0.0], 3.0));
    let header = msg.header.clone();
    let round = m.encode(header.clone(), [0.1, -0.02, 0.0]).unwrap();
    assert_eq!(
        decode::<TwistStamped>(&round).unwrap().twist.angular,
        Vector3::default()
    );
    let p = TargetMessage::PointStamped;
    let point = p.encode(header, [1.0, 2.0, 3.0]).unwrap();
    assert_eq!(p.decode(&point).unwrap(), ([1.0, 2.0, 3.0], 3.0));
    // A point is 24 bytes short of a twist: refused, not misread.
    assert!(matches!(m.decode(&point), Err(WireError::Body(_))));
    for t in [0, 4, 20, want.len() - 1] {
        assert!(m.decode(&want[..t]).is_err(), "truncated at {t}");
    }

    // Named by type, in policy files and on the command line.
    for m in TargetMessage::ALL {
        assert_eq!(TargetMessage::from_type_name(m.type_name()), Some(m));
        let json = serde_json::to_string(&m).unwrap();
        assert_eq!(json, format!("\"{}\"", m.type_name()));
        assert_eq!(serde_json::from_str::<TargetMessage>(&json).unwrap(), m);
    }
    let e = serde_json::from_str::<TargetMessage>("\"geometry_msgs/msg/Twist\"").unwrap_err();
    assert!(e.to_string().contains("not supported"), "{e}");
}

#[test]
fn float64_multi_array_matches_hand_derived_bytes() {
    let msg = Float64MultiArray::vector("joints", vec![0.5, -2.0]);
    let mut want = CDR_LE.to_vec();
    want.extend([1, 0, 0, 0]); // 0: layout.dim count
    want.extend([7, 0, 0, 0]); // 4: label length, "joints" + NUL
    want.extend(b"joints\0"); // 8..15
    want.extend([0]); // 15: pad to 16
    want.extend([2, 0, 0, 0]); // 16: size
    want.extend([2, 0, 0, 0]); // 20: stride
    want.extend([0, 0, 0, 0]); // 24: layout.data_offset
    want.extend([2, 0, 0, 0]); // 28: data count
    want.extend(le_f64(0.5)); // 32
    want.extend(le_f64(-2.0)); // 40
    assert_eq!(encode(&msg).unwrap(), want);
    assert_eq!(decode::<Float64MultiArray>(&want).unwrap(), msg);
    assert_eq!(
        Float64MultiArray::TYPE_NAME,
        "std_msgs/msg/Float64MultiArray"
    );
}

#[test]
fn big_endian_payloads_decode() {
    let mut be = CDR_BE.to_vec();
    be.extend([0, 0, 0, 0]); // dim count 0
    be.extend([0, 0, 0, 0]); // data_offset
    be.extend([0, 0, 0, 1]); // data count 1
    be.extend([0, 0, 0, 0]); // pad to 16
    be.extend(2.5f64.to_be_bytes());
    let msg: Float64MultiArray = decode(&be).unwrap();
    assert_eq!(msg.data, vec![2.5]);
}

#[test]
fn every_truncation_is_an_error_not_a_panic() {
    let msg = JointState {
        header: Header::default(),
        name: vec!["shoulder".into(), "elbow".into()],
        position: vec![0.1, 0.2],
        velocity: vec![0.0, -0.5],
        effort: vec![],
    };
    let bytes = encode(&msg).unwrap();
    for cut in 0..bytes.len() {
        assert!(
            decode::<JointState>(&bytes[..cut]).is_err(),
            "a payload cut to {cut} of {} bytes decoded",
            bytes.len()
        );
    }
    assert_eq!(decode::<JointState>(&bytes).unwrap(), msg);
}

#[test]
fn garbage_is_rejected_without_panic() {
    // A deterministic stream of pseudo-random payloads, with and without a valid header, and
    // hostile length prefixes.
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    for round in 0..2000 {
        let len = (next() % 96) as usize;
        let mut bytes: Vec<u8> = (0..len).map(|_| next() as u8).collect();
        if round % 2 == 0 && bytes.len() >= 4 {
            bytes[..4].copy_from_slice(&CDR_LE);
        }
        let _ = decode::<JointState>(&bytes);
        let _ = decode::<PointStamped>(&bytes);
        let _ = decode::<Float64MultiArray>(&bytes);
    }
    let mut hostile = CDR_LE.to_vec();
    hostile.extend([0xff, 0xff, 0xff, 0xff]);
    assert!(decode::<Float64MultiArray>(&hostile).is_err());
    assert_eq!(decode::<JointState>(&[0, 1]), Err(WireError::NoHeader(2)));
    assert!(matches!(
        decode::<JointState>(&[0x12, 0x34, 0, 0, 0, 0, 0, 0]),
        Err(WireError::Encapsulation([0x12, 0x34]))
    ));
    assert!(matches!(
        decode::<JointState>(&vec![0; MAX_PAYLOAD + 1]),
        Err(WireError::TooLarge(_))
    ));
}

#[test]
fn time_conversions() {
    let t = Time::from_secs(12.25);
    assert_eq!(
        t,
        Time {
            sec: 12,
            nanosec: 250_000_000
        }
    );
    assert!((t.as_secs() - 12.25).abs() < 1e-12);
    assert_eq!(Time::from_secs(f64::NAN), Time::default());
    assert_eq!(Time::from_secs(-3.0), Time::default());
}

#[test]
fn transform_stamped_and_string_match_hand_derived_bytes() {
    let msg = TransformStamped {
        header: Header {
            stamp: Time { sec: 3, nanosec: 0 },
            frame_id: "w".into(),
        },
        child_frame_id: "ab".into(),
        transform: Transform {
            translation: Vector3 {
                x: 1.0,
                y: 2.0,
                z: 3.0,
            },
            rotation: Quaternion::default(),
        },
    };
    let mut want = CDR_LE.to_vec();
    want.extend([3, 0, 0, 0, 0, 0, 0, 0]); // 0: stamp
    want.extend([2, 0, 0, 0, b'w', 0]); // 8: "w"
    want.extend([0, 0]); // 14: pad to 16
    want.extend([3, 0, 0, 0, b'a', b'b', 0]); // 16: child_frame_id "ab"
    want.extend([0]); // 23: pad to 24, the first f64's alignment
    for x in [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
        want.extend(le_f64(x)); // 24..80: translation, rotation (x, y, z, w)
    }
    assert_eq!(encode(&msg).unwrap(), want);
    assert_eq!(decode::<TransformStamped>(&want).unwrap(), msg);

    let s = StringMsg { data: "hi".into() };
    let mut want = CDR_LE.to_vec();
    want.extend([3, 0, 0, 0, b'h', b'i', 0]);
    assert_eq!(encode(&s).unwrap(), want);
    assert_eq!(StringMsg::TYPE_NAME, "std_msgs/msg/String");
}
