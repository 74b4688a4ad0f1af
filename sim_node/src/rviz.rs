//! What RViz needs to show the simulated robot, computed from the simulator (no network here;
//! [`crate::ros2_front`] publishes it): every URDF joint's transform parent → child on `/tf`
//! (`tf2_msgs/msg/TFMessage`) from the simulator's forward kinematics, plus `world` → the root
//! link; the URDF on `robot_description` (`std_msgs/msg/String`, transient local, as
//! `robot_state_publisher` does); the target as a `visualization_msgs/msg/Marker` sphere.

use msgs::wire::{
    ColorRGBA, Header, Marker, Point, Pose, Quaternion, StringMsg, TFMessage, Time, Transform,
    TransformStamped, Vector3,
};

use crate::sim::Simulator;
use crate::web::link_tree;

/// The frame the simulator's world coordinates (and the target) are in.
pub const WORLD: &str = "world";

/// The link tree of the simulated robot, for `/tf`.
#[derive(Debug, Clone)]
pub struct TfTree {
    links: Vec<String>,
    parents: Vec<Option<usize>>,
    urdf: String,
}

fn conj(q: [f64; 4]) -> [f64; 4] {
    [-q[0], -q[1], -q[2], q[3]]
}

/// Hamilton product of quaternions stored (x, y, z, w).
pub fn qmul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let [ax, ay, az, aw] = a;
    let [bx, by, bz, bw] = b;
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

/// `v` rotated by the unit quaternion `q`.
pub fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let r = qmul(qmul(q, [v[0], v[1], v[2], 0.0]), conj(q));
    [r[0], r[1], r[2]]
}

impl TfTree {
    pub fn of(sim: &Simulator) -> anyhow::Result<TfTree> {
        let urdf = urdf_rs::read_from_string(&sim.task().urdf)
            .map_err(|e| anyhow::anyhow!("URDF: {e}"))?;
        let (links, parents) = link_tree(&urdf);
        Ok(TfTree {
            links,
            parents,
            urdf: sim.task().urdf.clone(),
        })
    }

    /// The transforms of the current state: `world` → root (identity, unless the root is
    /// called `world`), then each link in its parent's frame, stamped with simulated time.
    pub fn transforms(&self, sim: &Simulator) -> TFMessage {
        let stamp = Time::from_secs(sim.time());
        let poses: Vec<([f64; 3], [f64; 4])> = self
            .links
            .iter()
            .map(|l| {
                sim.frame_pose(l)
                    .unwrap_or(([0.0; 3], [0.0, 0.0, 0.0, 1.0]))
            })
            .collect();
        let mut transforms = Vec::with_capacity(self.links.len());
        for (i, link) in self.links.iter().enumerate() {
            let (parent, (t, q)) = match self.parents[i] {
                None if link == WORLD => continue,
                None => (WORLD, poses[i]),
                Some(p) => {
                    let (tp, qp) = poses[p];
                    let (tc, qc) = poses[i];
                    let d = [tc[0] - tp[0], tc[1] - tp[1], tc[2] - tp[2]];
                    (
                        self.links[p].as_str(),
                        (rotate(conj(qp), d), qmul(conj(qp), qc)),
                    )
                }
            };
            transforms.push(TransformStamped {
                header: Header {
                    stamp,
                    frame_id: parent.to_string(),
                },
                child_frame_id: link.clone(),
                transform: Transform {
                    translation: Vector3 {
                        x: t[0],
                        y: t[1],
                        z: t[2],
                    },
                    rotation: Quaternion {
                        x: q[0],
                        y: q[1],
                        z: q[2],
                        w: q[3],
                    },
                },
            });
        }
        TFMessage { transforms }
    }

    /// The URDF, for `robot_description`.
    pub fn description(&self) -> StringMsg {
        StringMsg {
            data: self.urdf.clone(),
        }
    }
}

/// The target as an orange sphere of 4 cm in `world`.
pub fn target_marker(sim: &Simulator) -> Marker {
    let p = sim.target_point();
    Marker {
        header: Header {
            stamp: Time::from_secs(sim.time()),
            frame_id: WORLD.into(),
        },
        ns: "target".into(),
        id: 0,
        kind: Marker::SPHERE,
        action: Marker::ADD,
        pose: Pose {
            position: Point::from_array(p),
            orientation: Quaternion::default(),
        },
        scale: Vector3 {
            x: 0.04,
            y: 0.04,
            z: 0.04,
        },
        color: ColorRGBA {
            r: 1.0,
            g: 0.5,
            b: 0.05,
            a: 0.9,
        },
        ..Marker::default()
    }
}
