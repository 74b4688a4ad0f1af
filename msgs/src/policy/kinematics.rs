//! The forward kinematics a policy needs for its task-point feature, carried in the file.
//!
//! A serial chain from the robot's base to the body the task point is fixed to. Each joint's
//! frame is placed in its parent's by a constant rotation and translation, then moved by the
//! joint: a rotation about `axis` (revolute) or a translation along it (prismatic).

use serde::{Deserialize, Serialize};

/// How a chain joint moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointType {
    Revolute,
    Prismatic,
}

/// One joint of the chain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChainJoint {
    /// Name of the joint; its position is the state entry of this name.
    pub joint: String,
    #[serde(rename = "type")]
    pub kind: JointType,
    /// Unit axis in the joint frame.
    pub axis: [f64; 3],
    /// Joint frame origin in the parent frame.
    pub translation: [f64; 3],
    /// Joint frame orientation in the parent frame (row-major rotation matrix).
    pub rotation: [[f64; 3]; 3],
}

/// Base → … → task body, and the point's offset in the last frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KinematicChain {
    pub joints: Vec<ChainJoint>,
    pub offset: [f64; 3],
}

/// What makes a joint frame unusable, if anything: an axis that is not unit length, or a
/// number of its placement that is not finite. Shared by the kinematic chain and the gravity
/// model, which place their joints the same way.
pub(crate) fn frame_error(
    axis: &[f64; 3],
    translation: &[f64; 3],
    rotation: &[[f64; 3]; 3],
) -> Option<&'static str> {
    let n2: f64 = axis.iter().map(|x| x * x).sum();
    if !n2.is_finite() || (n2 - 1.0).abs() > 1e-9 {
        return Some("a non-unit axis");
    }
    if !translation
        .iter()
        .chain(rotation.iter().flatten())
        .all(|x| x.is_finite())
    {
        return Some("a non-finite frame");
    }
    None
}

pub(crate) fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

pub(crate) fn mat_vec(a: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| (0..3).map(|k| a[i][k] * v[k]).sum())
}

pub(crate) fn axis_angle(axis: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    let [x, y, z] = axis;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}

impl KinematicChain {
    /// The task point at joint values `q` (one per chain joint, in chain order), and its
    /// Jacobian `jac[j] = ∂p/∂q_j`: `a_j × (p − o_j)` for a revolute joint with world axis
    /// `a_j` through `o_j`, `a_j` for a prismatic one. Allocation-free (two passes: the point
    /// first, then the columns that need it).
    pub fn point_and_jacobian(&self, q: &[f64], jac: &mut [[f64; 3]]) -> [f64; 3] {
        debug_assert_eq!(q.len(), self.joints.len());
        let p = self.walk(q, |_, _, _| {});
        self.walk(q, |j, origin, axis| {
            jac[j] = match self.joints[j].kind {
                JointType::Revolute => {
                    let r = [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]];
                    [
                        axis[1] * r[2] - axis[2] * r[1],
                        axis[2] * r[0] - axis[0] * r[2],
                        axis[0] * r[1] - axis[1] * r[0],
                    ]
                }
                JointType::Prismatic => axis,
            };
        });
        p
    }

    /// The world rotation of chain joint `k`'s frame after it moves (the frame of the link it
    /// drives), and in `axes[j]`, for `j ≤ k`, joint `j`'s world axis: `∂R_k/∂q_j = [a_j]× R_k`
    /// for a revolute joint `j ≤ k`, and `R_k` depends on no other joint. Allocation-free.
    pub fn frame_rotation(&self, q: &[f64], k: usize, axes: &mut [[f64; 3]]) -> [[f64; 3]; 3] {
        debug_assert!(k < self.joints.len() && axes.len() > k);
        let mut rot = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        for (j, joint) in self.joints[..=k].iter().enumerate() {
            rot = mat_mul(&rot, &joint.rotation);
            axes[j] = mat_vec(&rot, joint.axis);
            if joint.kind == JointType::Revolute {
                rot = mat_mul(&rot, &axis_angle(joint.axis, q[j]));
            }
        }
        rot
    }

    /// Walks the chain at `q`, calling `visit(j, world origin, world axis)` for each joint
    /// before it moves, and returns the world position of the point.
    fn walk(&self, q: &[f64], mut visit: impl FnMut(usize, [f64; 3], [f64; 3])) -> [f64; 3] {
        let mut rot = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let mut pos = [0.0; 3];
        for (j, joint) in self.joints.iter().enumerate() {
            let o = mat_vec(&rot, joint.translation);
            pos = [pos[0] + o[0], pos[1] + o[1], pos[2] + o[2]];
            rot = mat_mul(&rot, &joint.rotation);
            let axis = mat_vec(&rot, joint.axis);
            visit(j, pos, axis);
            match joint.kind {
                JointType::Revolute => rot = mat_mul(&rot, &axis_angle(joint.axis, q[j])),
                JointType::Prismatic => {
                    pos = [
                        pos[0] + axis[0] * q[j],
                        pos[1] + axis[1] * q[j],
                        pos[2] + axis[2] * q[j],
                    ];
                }
            }
        }
        let d = mat_vec(&rot, self.offset);
        [pos[0] + d[0], pos[1] + d[1], pos[2] + d[2]]
    }

    /// Checks that axes are unit length and every number is finite.
    pub(crate) fn validate(&self) -> Result<(), String> {
        for j in &self.joints {
            if let Some(why) = frame_error(&j.axis, &j.translation, &j.rotation) {
                return Err(format!("chain joint `{}` has {why}", j.joint));
            }
        }
        if !self.offset.iter().all(|x| x.is_finite()) {
            return Err("chain offset is not finite".into());
        }
        Ok(())
    }
}
