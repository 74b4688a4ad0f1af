//! What `sim_node --transport ros2` publishes for RViz, read back over DDS by a third
//! participant on loopback: `/tf` composed from the world to every link equals the simulator's
//! forward kinematics at the joint state with the same stamp; `robot_description` (transient
//! local) reaches a subscriber that joins late; the target marker sits on the target.

use std::collections::HashMap;
use std::time::Duration;

use msgs::wire::{JointState, Marker, PointStamped, StringMsg, TFMessage};
use sim_node::clock::RunOptions;
use sim_node::robot::{Robot, RobotOptions};
use sim_node::rviz::{qmul, rotate};
use sim_node::targets::TargetKind;
use tests::{arm_sim, lockstep_config, ros2_args, ros2_topics, shipped_policy, with_limit};
use transport::ros2::{self, sensor_data};
use transport::ros2_client::qos::{Durability, History, QosProfile, WhenFull};

const DOMAIN: u16 = 88;

fn reliable(depth: usize, durability: Durability) -> QosProfile {
    QosProfile::default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(10)))
        .durability(durability)
        .history(History::KeepLast { depth })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn tf_robot_description_and_marker_for_rviz() {
    let args = ros2_args(DOMAIN);
    let policy =
        tests::Ros2PolicyTask::start(&args, "", &shipped_policy(), lockstep_config(), None);

    // The viewer: /tf, joint_states and the marker from the start.
    let vctx = args.context().unwrap();
    let mut viewer = args.node(&vctx, "", "viewer").unwrap();
    let topic = |node: &mut transport::ros2_client::Node, name: &str, ty, qos| {
        ros2::create_topic(node, &args, name, ty, qos).unwrap()
    };
    let tf_t = topic(
        &mut viewer,
        "/tf",
        ros2::type_name::<TFMessage>(),
        reliable(100, Durability::Volatile),
    );
    let js_t = topic(
        &mut viewer,
        "joint_states",
        ros2::type_name::<JointState>(),
        sensor_data(),
    );
    let marker_t = topic(
        &mut viewer,
        "target_marker",
        ros2::type_name::<Marker>(),
        reliable(1, Durability::Volatile),
    );
    let target_t = topic(
        &mut viewer,
        "target",
        ros2::type_name::<PointStamped>(),
        ros2::target(),
    );
    let tf_sub = viewer
        .create_subscription::<TFMessage>(&tf_t, None)
        .unwrap();
    let js_sub = viewer
        .create_subscription::<JointState>(&js_t, None)
        .unwrap();
    let marker_sub = viewer
        .create_subscription::<Marker>(&marker_t, None)
        .unwrap();
    let target_sub = viewer
        .create_subscription::<PointStamped>(&target_t, None)
        .unwrap();

    let sim = arm_sim(vec![(TargetKind::Figure8, 6.0)]);
    let urdf = sim.task().urdf.clone();
    let sctx = args.context().unwrap();
    let mut node = args.node(&sctx, "", "sim_node").unwrap();
    let mut io = sim_node::ros2_front::Io::new(&mut node, &args, &ros2_topics(), &sim).unwrap();
    let options = RunOptions {
        lockstep: true,
        duration: Some(6.0),
        timeout: Duration::from_secs(20),
        republish: Duration::from_millis(50),
    };
    // The simulator's writers outlive its loop (they come back with the report) until the
    // late subscriber has had its chance: a lockstep run can end, on a fast or a loaded
    // machine, before discovery has matched the late reader, and dropping the transient-local
    // writer then would take the history with it.
    let sim_task = tokio::spawn(async move {
        let r = with_limit(
            Duration::from_secs(120),
            sim_node::ros2_front::run_borrowed(sim, &mut io, &options),
        )
        .await;
        (r, io, node, sctx)
    });

    // Read for as long as the loop runs.
    let mut tfs: HashMap<(i32, u32), TFMessage> = HashMap::new();
    let mut states: HashMap<(i32, u32), JointState> = HashMap::new();
    let mut markers = Vec::new();
    let mut targets: HashMap<(i32, u32), PointStamped> = HashMap::new();
    let mut description: Option<String> = None;
    let mut late_sub = None;
    let start = std::time::Instant::now();
    while !sim_task.is_finished() {
        while let Ok(Some((m, _))) = tf_sub.take() {
            let s = m
                .transforms
                .first()
                .map(|t| t.header.stamp)
                .unwrap_or_default();
            tfs.insert((s.sec, s.nanosec), m);
        }
        while let Ok(Some((m, _))) = js_sub.take() {
            states.insert((m.header.stamp.sec, m.header.stamp.nanosec), m);
        }
        while let Ok(Some((m, _))) = marker_sub.take() {
            markers.push(m);
        }
        while let Ok(Some((m, _))) = target_sub.take() {
            targets.insert((m.header.stamp.sec, m.header.stamp.nanosec), m);
        }
        // robot_description: subscribed only after the simulator published it once (and the
        // loop is running).
        if late_sub.is_none() && !tfs.is_empty() && start.elapsed() > Duration::from_millis(300) {
            let t = topic(
                &mut viewer,
                "robot_description",
                ros2::type_name::<StringMsg>(),
                reliable(1, Durability::TransientLocal),
            );
            late_sub = Some(viewer.create_subscription::<StringMsg>(&t, None).unwrap());
        }
        if let Some(sub) = &late_sub {
            if let Ok(Some((m, _))) = sub.take() {
                description = Some(m.data);
            }
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let (report, sim_io, sim_node, sim_ctx) = sim_task.await.unwrap();
    let report = report.expect("the loop ran");
    policy.stop().await;
    // A lockstep run can end within the first 300 ms on an idle machine, before the late
    // subscriber above joined: it joins now, after the description was published, which is
    // what it is to check (the writer is still there).
    if late_sub.is_none() {
        let t = topic(
            &mut viewer,
            "robot_description",
            ros2::type_name::<StringMsg>(),
            reliable(1, Durability::TransientLocal),
        );
        late_sub = Some(viewer.create_subscription::<StringMsg>(&t, None).unwrap());
    }
    // A late-joining subscriber may need a moment more for the transient-local history (up to
    // 10 s, for a loaded machine; the writer is still there).
    for _ in 0..500 {
        if description.is_some() {
            break;
        }
        if let Some(sub) = &late_sub {
            if let Ok(Some((m, _))) = sub.take() {
                description = Some(m.data);
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    drop(sim_io);
    drop(sim_node);
    drop(sim_ctx);
    println!(
        "{} steps; read {} tf messages, {} joint states, {} markers",
        report.steps,
        tfs.len(),
        states.len(),
        markers.len()
    );
    assert_eq!(
        description.as_deref(),
        Some(urdf.as_str()),
        "robot_description"
    );

    // The simulator's forward kinematics, on a fresh robot put in each published state.
    let mut fk = Robot::from_urdf(&urdf, 0.001, &RobotOptions::default()).unwrap();
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for (stamp, tf) in &tfs {
        let Some(js) = states.get(stamp) else {
            continue;
        };
        fk.set_state(&js.position, &js.velocity).unwrap();
        // Compose world → link along the tree.
        let mut world: HashMap<String, ([f64; 3], [f64; 4])> = HashMap::new();
        world.insert("world".into(), ([0.0; 3], [0.0, 0.0, 0.0, 1.0]));
        for t in &tf.transforms {
            let (pt, pq) = world[&t.header.frame_id];
            let tr = &t.transform;
            let local = [tr.translation.x, tr.translation.y, tr.translation.z];
            let lq = [tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w];
            let r = rotate(pq, local);
            world.insert(
                t.child_frame_id.clone(),
                ([pt[0] + r[0], pt[1] + r[1], pt[2] + r[2]], qmul(pq, lq)),
            );
        }
        assert!(world.contains_key("hand_tip"), "{:?}", world.keys());
        for (link, (p, q)) in &world {
            if link == "world" {
                continue;
            }
            let (want_p, want_q) = fk.frame_pose(link).unwrap();
            let dp = (0..3).map(|i| (p[i] - want_p[i]).abs()).fold(0.0, f64::max);
            // q and -q are the same rotation.
            let dot: f64 = (0..4).map(|i| q[i] * want_q[i]).sum();
            let dq = 1.0 - dot.abs();
            worst = worst.max(dp);
            assert!(
                dp < 1e-9 && dq < 1e-9,
                "{link}: {p:?} {q:?} vs {want_p:?} {want_q:?}"
            );
        }
        checked += 1;
    }
    println!("tf checked against the forward kinematics at {checked} states, worst {worst:.1e} m");
    assert!(
        checked >= 50,
        "only {checked} tf messages matched a joint state"
    );

    // Markers: a sphere in world, where the target with the same stamp was.
    let mut on_target = 0;
    for m in &markers {
        assert_eq!(
            (m.kind, m.header.frame_id.as_str()),
            (Marker::SPHERE, "world")
        );
        let s = m.header.stamp;
        if let Some(t) = targets.get(&(s.sec, s.nanosec)) {
            assert_eq!(m.pose.position, t.point);
            on_target += 1;
        }
    }
    assert!(on_target >= 10, "{on_target} markers matched a target");
    assert_eq!(
        description.as_deref(),
        Some(urdf.as_str()),
        "robot_description"
    );
}
