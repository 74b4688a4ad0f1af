//! Builds a [`Chain`] from a robot description (`msgs::robot`, read once for trainer and
//! simulator).
//!
//! Supported: `revolute`, `continuous` and `prismatic` joints (one coordinate each) and `fixed`
//! joints, whose child links are merged into the moving body they hang from (masses, centres of
//! mass and inertias combined by the parallel-axis theorem). `floating`, `planar` and `spherical`
//! joints are refused with an error. Gravity is `(0, 0, −9.81)` in the root link's frame. Joint
//! `<dynamics damping>` becomes viscous damping; `friction` is not modelled. A missing or
//! non-positive `<limit effort>` (or `velocity`) means no such limit. A locked joint
//! (`msgs::robot::RobotDescription::lock`) is a fixed joint at its locked position.

use std::collections::HashMap;
use std::path::Path;

use msgs::robot::{JointType, RobotDescription, RobotError};

use super::chain::{Body, Chain, JointKind, TaskPoint};
use super::scalar::{m_mul_m, m_mul_v, rpy_matrix, v_add, IDENTITY3};

/// Why a robot description could not be turned into a model.
#[derive(Debug, thiserror::Error)]
pub enum UrdfError {
    #[error("cannot read URDF {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error(transparent)]
    Robot(#[from] RobotError),
    #[error("task link `{0}` is not a link of this robot")]
    MissingTaskLink(String),
}

/// Reads a URDF file; `task_link` is the link whose origin is the task point (hand or tip).
pub fn load_urdf(path: &Path, task_link: &str) -> Result<Chain, UrdfError> {
    let xml = std::fs::read_to_string(path).map_err(|source| UrdfError::Read {
        path: path.display().to_string(),
        source,
    })?;
    load_urdf_str(&xml, task_link)
}

/// A link's frame relative to the moving body it is fixed to.
#[derive(Clone)]
struct Frame {
    body: Option<usize>,
    rot: [[f64; 3]; 3],
    pos: [f64; 3],
}

/// Parses URDF text; see [`load_urdf`].
pub fn load_urdf_str(xml: &str, task_link: &str) -> Result<Chain, UrdfError> {
    let robot = RobotDescription::from_urdf(xml)?;
    chain_from_description(&robot, task_link, [0.0; 3])
}

/// Builds the chain of a checked description (`msgs::robot`, the one reading of a robot that
/// the simulator shares); locked joints become fixed joints. The task point is `offset` (m) in
/// `task_link`'s frame.
pub fn chain_from_description(
    robot: &RobotDescription,
    task_link: &str,
    offset: [f64; 3],
) -> Result<Chain, UrdfError> {
    let mut frames: HashMap<String, Frame> = HashMap::new();
    frames.insert(
        robot.root.clone(),
        Frame {
            body: None,
            rot: IDENTITY3,
            pos: [0.0; 3],
        },
    );
    let mut bodies: Vec<Body> = Vec::new();
    // Breadth-first from the root, so that parents come before children.
    let mut queue = vec![robot.root.clone()];
    let mut head = 0;
    while head < queue.len() {
        let parent_link = queue[head].clone();
        head += 1;
        let pf = frames[&parent_link].clone();
        for j in robot.children_of(&parent_link) {
            let o_rot = rpy_matrix(j.origin.rpy);
            let o_pos = j.origin.xyz;
            // The joint frame expressed in the parent's body frame.
            let rot = m_mul_m(&pf.rot, &o_rot);
            let pos = v_add(pf.pos, m_mul_v(&pf.rot, o_pos));
            let kind = match (j.kind, j.locked) {
                (JointType::Fixed, _) | (_, Some(_)) => None,
                (JointType::Revolute | JointType::Continuous, None) => Some(JointKind::Revolute),
                (JointType::Prismatic, None) => Some(JointKind::Prismatic),
            };
            let child_frame = match kind {
                None => match j.lock_transform() {
                    None => Frame {
                        body: pf.body,
                        rot,
                        pos,
                    },
                    Some((lr, lt)) => Frame {
                        body: pf.body,
                        rot: m_mul_m(&rot, &lr),
                        pos: v_add(pos, m_mul_v(&rot, lt)),
                    },
                },
                Some(kind) => {
                    bodies.push(Body {
                        joint: j.name.clone(),
                        parent: pf.body,
                        kind,
                        axis: j.unit_axis(),
                        rot_tree: rot,
                        pos_tree: pos,
                        mass: 0.0,
                        com: [0.0; 3],
                        inertia: [[0.0; 3]; 3],
                        damping: j.damping,
                        effort: j.effort_limit(),
                        limits: j.limits(),
                        velocity: if j.velocity > 0.0 {
                            j.velocity
                        } else {
                            f64::INFINITY
                        },
                    });
                    Frame {
                        body: Some(bodies.len() - 1),
                        rot: IDENTITY3,
                        pos: [0.0; 3],
                    }
                }
            };
            frames.insert(j.child.clone(), child_frame);
            queue.push(j.child.clone());
        }
    }

    // Lump each link's inertial into the body it belongs to.
    for link in &robot.links {
        let Some(frame) = frames.get(&link.name) else {
            continue; // unreachable links cannot exist with a single root; keep it total anyway
        };
        let Some(bi) = frame.body else {
            continue; // part of the fixed base
        };
        let ine = &link.inertial;
        let m = ine.mass;
        let [ixx, ixy, ixz, iyy, iyz, izz] = ine.inertia;
        if m == 0.0 {
            continue;
        }
        let r_in = m_mul_m(&frame.rot, &rpy_matrix(ine.origin.rpy));
        let c = v_add(frame.pos, m_mul_v(&frame.rot, ine.origin.xyz));
        let i_local = [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]];
        // R I Rᵀ: the link's inertia about its own COM, in body axes.
        let mut i_body = [[0.0; 3]; 3];
        for (a, row) in i_body.iter_mut().enumerate() {
            for (b, x) in row.iter_mut().enumerate() {
                for k in 0..3 {
                    for l in 0..3 {
                        *x += r_in[a][k] * i_local[k][l] * r_in[b][l];
                    }
                }
            }
        }
        add_inertia(&mut bodies[bi], m, c, i_body);
    }

    let tf = frames
        .get(task_link)
        .ok_or_else(|| UrdfError::MissingTaskLink(task_link.to_string()))?;
    let task_point = TaskPoint {
        body: tf.body,
        offset: if offset == [0.0; 3] {
            tf.pos
        } else {
            v_add(tf.pos, m_mul_v(&tf.rot, offset))
        },
    };
    Ok(Chain::new(
        robot.name.clone(),
        bodies,
        [0.0, 0.0, -9.81],
        task_point,
    ))
}

/// Adds a point-mass-plus-inertia `(m, c, i_c)` to a body (parallel-axis theorem).
fn add_inertia(b: &mut Body, m: f64, c: [f64; 3], i_c: [[f64; 3]; 3]) {
    let m0 = b.mass;
    let mt = m0 + m;
    let com: [f64; 3] = std::array::from_fn(|k| (m0 * b.com[k] + m * c[k]) / mt);
    // Shift both inertias to the new COM: I + m (|d|² 1 − d dᵀ).
    let shift = |mass: f64, d: [f64; 3]| -> [[f64; 3]; 3] {
        let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        std::array::from_fn(|r| {
            std::array::from_fn(|s| mass * ((if r == s { d2 } else { 0.0 }) - d[r] * d[s]))
        })
    };
    let d0: [f64; 3] = std::array::from_fn(|k| b.com[k] - com[k]);
    let d1: [f64; 3] = std::array::from_fn(|k| c[k] - com[k]);
    let s0 = shift(m0, d0);
    let s1 = shift(m, d1);
    for r in 0..3 {
        for s in 0..3 {
            b.inertia[r][s] += s0[r][s] + i_c[r][s] + s1[r][s];
        }
    }
    b.mass = mt;
    b.com = com;
}
