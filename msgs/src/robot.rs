//! The robot description both programs build their models from: a URDF read once, here.
//!
//! [`RobotDescription::from_urdf`] parses the text (with `urdf-rs`) and checks what every model
//! needs: each joint's links exist, there is exactly one root link, joint types are supported
//! (`revolute`, `continuous`, `prismatic`, `fixed`), moving joints have a non-zero axis, masses
//! and inertias are finite and masses non-negative. The trainer's `Chain`
//! (`trainer::model::urdf`) and the simulator's rapier multibody (`sim_node::robot`) are both
//! built from the result, so they cannot disagree on what the file says.
//!
//! **Locked joints.** [`RobotDescription::lock`] fixes moving joints at given positions (a
//! gripper's fingers, a joint the task does not use): a locked joint is a fixed joint whose
//! child frame is the joint origin followed by the joint's own motion at the locked position
//! ([`Joint::lock_transform`]). Both models treat it as fixed; the locked positions travel with
//! the policy file so that deployment rebuilds the same robot.

use std::collections::{BTreeMap, HashMap};

/// Why a robot description could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotError {
    #[error("invalid URDF: {0}")]
    Parse(String),
    #[error("URDF has {0} root links (links that are no joint's child); expected exactly one")]
    Roots(usize),
    #[error("joint `{joint}` is of type {kind}, which is not supported (revolute, continuous, prismatic and fixed are)")]
    UnsupportedJoint { joint: String, kind: String },
    #[error("joint `{joint}` has a zero axis")]
    ZeroAxis { joint: String },
    #[error("joint `{joint}` refers to link `{link}`, which the URDF does not define")]
    MissingLink { joint: String, link: String },
    #[error("link `{0}` has a negative mass or a non-finite inertial value")]
    BadInertial(String),
    #[error("joint `{joint}` has a non-finite origin, axis, limit or damping")]
    BadJoint { joint: String },
    #[error("locked joint `{0}` is not a joint of this robot")]
    UnknownLocked(String),
    #[error("locked joint `{0}` is a fixed joint; only moving joints can be locked")]
    LockFixed(String),
    #[error("locked joint `{joint}` at {value} is outside its limits [{lower}, {upper}]")]
    LockOutside {
        joint: String,
        value: f64,
        lower: f64,
        upper: f64,
    },
}

/// URDF joint types this project models.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointType {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
}

/// A frame relative to its parent: translation, then URDF roll–pitch–yaw (fixed axes x, y, z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Origin {
    pub xyz: [f64; 3],
    pub rpy: [f64; 3],
}

/// A link's mass properties, as URDF gives them (inertia about the COM, in the inertial frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inertial {
    pub origin: Origin,
    /// kg; 0 for a massless frame.
    pub mass: f64,
    /// `ixx, ixy, ixz, iyy, iyz, izz` (kg·m²).
    pub inertia: [f64; 6],
}

#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    pub name: String,
    /// Zero mass and inertia when the URDF has no `<inertial>`.
    pub inertial: Inertial,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    pub kind: JointType,
    pub parent: String,
    pub child: String,
    pub origin: Origin,
    /// As written in the URDF (not normalized); non-zero for moving joints.
    pub axis: [f64; 3],
    /// Position limits as written (URDF `lower`, `upper`; meaningless for continuous joints).
    pub lower: f64,
    pub upper: f64,
    /// URDF `effort`, `velocity`: 0 or less means no limit.
    pub effort: f64,
    pub velocity: f64,
    /// URDF `<dynamics damping>` (0 without one).
    pub damping: f64,
    /// `Some(q)`: a moving joint locked at `q` (see the module docs); its `kind` is kept.
    pub locked: Option<f64>,
}

impl Joint {
    /// Moves (not fixed and not locked).
    pub fn is_actuated(&self) -> bool {
        self.kind != JointType::Fixed && self.locked.is_none()
    }

    /// Position limits a model should enforce: infinite for continuous joints (and for a
    /// URDF that gives `upper ≤ lower`, i.e. no limits).
    pub fn limits(&self) -> (f64, f64) {
        if self.kind == JointType::Continuous || self.upper <= self.lower {
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            (self.lower, self.upper)
        }
    }

    /// The effort limit, infinite where the URDF gives none.
    pub fn effort_limit(&self) -> f64 {
        if self.effort > 0.0 {
            self.effort
        } else {
            f64::INFINITY
        }
    }

    /// The unit axis.
    pub fn unit_axis(&self) -> [f64; 3] {
        let a = self.axis;
        let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        [a[0] / n, a[1] / n, a[2] / n]
    }

    /// For a locked joint, the child frame relative to the joint frame at the locked position:
    /// rotation (row-major) and translation. A revolute joint turns about its axis by `q`
    /// (Rodrigues), a prismatic one slides `q` along it. `None` for a joint that is not locked.
    pub fn lock_transform(&self) -> Option<([[f64; 3]; 3], [f64; 3])> {
        let q = self.locked?;
        let a = self.unit_axis();
        Some(match self.kind {
            JointType::Prismatic => (
                [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                [a[0] * q, a[1] * q, a[2] * q],
            ),
            _ => {
                let (s, c) = q.sin_cos();
                let t = 1.0 - c;
                (
                    [
                        [
                            t * a[0] * a[0] + c,
                            t * a[0] * a[1] - s * a[2],
                            t * a[0] * a[2] + s * a[1],
                        ],
                        [
                            t * a[0] * a[1] + s * a[2],
                            t * a[1] * a[1] + c,
                            t * a[1] * a[2] - s * a[0],
                        ],
                        [
                            t * a[0] * a[2] - s * a[1],
                            t * a[1] * a[2] + s * a[0],
                            t * a[2] * a[2] + c,
                        ],
                    ],
                    [0.0; 3],
                )
            }
        })
    }
}

/// A checked robot description.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotDescription {
    pub name: String,
    pub root: String,
    pub links: Vec<Link>,
    /// In URDF order.
    pub joints: Vec<Joint>,
}

fn origin(p: &urdf_rs::Pose) -> Origin {
    Origin {
        xyz: p.xyz.0,
        rpy: p.rpy.0,
    }
}

impl RobotDescription {
    /// Parses and checks URDF text (see the module docs).
    pub fn from_urdf(xml: &str) -> Result<RobotDescription, RobotError> {
        let urdf = urdf_rs::read_from_string(xml).map_err(|e| RobotError::Parse(e.to_string()))?;
        let mut links = Vec::with_capacity(urdf.links.len());
        for l in &urdf.links {
            let i = &l.inertial;
            let inertia = [
                i.inertia.ixx,
                i.inertia.ixy,
                i.inertia.ixz,
                i.inertia.iyy,
                i.inertia.iyz,
                i.inertia.izz,
            ];
            let o = origin(&i.origin);
            let finite = inertia
                .iter()
                .chain(&o.xyz)
                .chain(&o.rpy)
                .chain(std::iter::once(&i.mass.value))
                .all(|v| v.is_finite());
            if !finite || i.mass.value < 0.0 {
                return Err(RobotError::BadInertial(l.name.clone()));
            }
            links.push(Link {
                name: l.name.clone(),
                inertial: Inertial {
                    origin: o,
                    mass: i.mass.value,
                    inertia,
                },
            });
        }
        let names: HashMap<&str, ()> = links.iter().map(|l| (l.name.as_str(), ())).collect();
        let mut joints = Vec::with_capacity(urdf.joints.len());
        for j in &urdf.joints {
            for link in [&j.parent.link, &j.child.link] {
                if !names.contains_key(link.as_str()) {
                    return Err(RobotError::MissingLink {
                        joint: j.name.clone(),
                        link: link.clone(),
                    });
                }
            }
            use urdf_rs::JointType as JT;
            let kind = match j.joint_type {
                JT::Revolute => JointType::Revolute,
                JT::Continuous => JointType::Continuous,
                JT::Prismatic => JointType::Prismatic,
                JT::Fixed => JointType::Fixed,
                ref other => {
                    return Err(RobotError::UnsupportedJoint {
                        joint: j.name.clone(),
                        kind: format!("{other:?}").to_lowercase(),
                    })
                }
            };
            let axis = j.axis.xyz.0;
            let damping = j.dynamics.as_ref().map_or(0.0, |d| d.damping);
            let o = origin(&j.origin);
            let finite = o
                .xyz
                .iter()
                .chain(&o.rpy)
                .chain(&axis)
                .chain(&[damping, j.limit.effort, j.limit.velocity])
                .all(|v| v.is_finite())
                && !j.limit.lower.is_nan()
                && !j.limit.upper.is_nan();
            if !finite {
                return Err(RobotError::BadJoint {
                    joint: j.name.clone(),
                });
            }
            if kind != JointType::Fixed {
                let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
                if n <= 1e-12 {
                    return Err(RobotError::ZeroAxis {
                        joint: j.name.clone(),
                    });
                }
            }
            joints.push(Joint {
                name: j.name.clone(),
                kind,
                parent: j.parent.link.clone(),
                child: j.child.link.clone(),
                origin: o,
                axis,
                lower: j.limit.lower,
                upper: j.limit.upper,
                effort: j.limit.effort,
                velocity: j.limit.velocity,
                damping,
                locked: None,
            });
        }
        let roots: Vec<&str> = links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !joints.iter().any(|j| j.child == *n))
            .collect();
        if roots.len() != 1 {
            return Err(RobotError::Roots(roots.len()));
        }
        Ok(RobotDescription {
            name: urdf.name.clone(),
            root: roots[0].to_string(),
            links,
            joints,
        })
    }

    /// Locks the named moving joints at the given positions (within their limits, where the
    /// joint has limits).
    pub fn lock(&mut self, locked: &BTreeMap<String, f64>) -> Result<(), RobotError> {
        for (name, &value) in locked {
            let j = self
                .joints
                .iter_mut()
                .find(|j| &j.name == name)
                .ok_or_else(|| RobotError::UnknownLocked(name.clone()))?;
            if j.kind == JointType::Fixed {
                return Err(RobotError::LockFixed(name.clone()));
            }
            let (lower, upper) = j.limits();
            if !(value.is_finite() && value >= lower && value <= upper) {
                return Err(RobotError::LockOutside {
                    joint: name.clone(),
                    value,
                    lower,
                    upper,
                });
            }
            j.locked = Some(value);
        }
        Ok(())
    }

    /// The locked joints and their positions.
    pub fn locked(&self) -> BTreeMap<String, f64> {
        self.joints
            .iter()
            .filter_map(|j| j.locked.map(|q| (j.name.clone(), q)))
            .collect()
    }

    pub fn link(&self, name: &str) -> Option<&Link> {
        self.links.iter().find(|l| l.name == name)
    }

    pub fn joint(&self, name: &str) -> Option<&Joint> {
        self.joints.iter().find(|j| j.name == name)
    }

    /// The joints whose parent is `link`, in URDF order.
    pub fn children_of<'a>(&'a self, link: &'a str) -> impl Iterator<Item = &'a Joint> + 'a {
        self.joints.iter().filter(move |j| j.parent == link)
    }

    /// The actuated joints in the order the models number them: breadth-first from the root,
    /// each link's child joints in URDF order.
    pub fn actuated_joints(&self) -> Vec<&Joint> {
        let mut out = Vec::new();
        let mut queue = vec![self.root.as_str()];
        let mut head = 0;
        while head < queue.len() {
            let link = queue[head];
            head += 1;
            for j in self.children_of(link) {
                if j.is_actuated() {
                    out.push(j);
                }
                queue.push(j.child.as_str());
            }
        }
        out
    }

    /// An upper bound (m) on the distance from the root frame's origin to any point fixed at
    /// `offset` in `link`, over every pose: the lengths of the joint origins on the path from
    /// the root, plus prismatic travel, plus the offset. `None` for an unknown link.
    pub fn reach_bound(&self, link: &str, offset: [f64; 3]) -> Option<f64> {
        self.link(link)?;
        let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let mut total = norm(offset);
        for j in self.joints_to_root(link) {
            total += norm(j.origin.xyz);
            if j.kind == JointType::Prismatic {
                total += match j.locked {
                    Some(q) => q.abs(),
                    None => {
                        let (lo, hi) = j.limits();
                        lo.abs().max(hi.abs())
                    }
                };
            }
        }
        Some(total)
    }

    /// Whether `link` is rigidly attached to the root (through fixed or locked joints only).
    pub fn fixed_to_root(&self, link: &str) -> bool {
        self.link(link).is_some() && self.joints_to_root(link).all(|j| !j.is_actuated())
    }

    /// The joints on the path from `link` up to the root, nearest first (none for the root or
    /// an unknown link). `from_urdf` admits one root only, so every other link has a parent
    /// joint and the path ends there.
    pub fn joints_to_root<'a>(&'a self, link: &str) -> impl Iterator<Item = &'a Joint> + 'a {
        let first = self.joints.iter().find(|j| j.child == link);
        std::iter::successors(first, move |j| {
            self.joints.iter().find(|p| p.child == j.parent)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO: &str = r#"<robot name="two">
      <link name="base"/>
      <joint name="a" type="revolute"><parent link="base"/><child link="l1"/>
        <origin xyz="0 0 0.5" rpy="0 0 0"/><axis xyz="0 0 2"/>
        <limit lower="-1" upper="1" effort="5" velocity="2"/></joint>
      <link name="l1"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
      <joint name="b" type="prismatic"><parent link="l1"/><child link="l2"/>
        <origin xyz="0.3 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
        <limit lower="0" upper="0.2" effort="5" velocity="2"/></joint>
      <link name="l2"/>
    </robot>"#;

    #[test]
    fn reads_joints_and_locks() {
        let mut d = RobotDescription::from_urdf(TWO).unwrap();
        assert_eq!(d.root, "base");
        let names: Vec<_> = d.actuated_joints().iter().map(|j| j.name.clone()).collect();
        assert_eq!(names, ["a", "b"]);
        d.lock(&BTreeMap::from([("b".to_string(), 0.1)])).unwrap();
        let names: Vec<_> = d.actuated_joints().iter().map(|j| j.name.clone()).collect();
        assert_eq!(names, ["a"]);
        let (r, t) = d.joint("b").unwrap().lock_transform().unwrap();
        assert_eq!(r[0][0], 1.0);
        assert!((t[0] - 0.1).abs() < 1e-15);
        // Revolute lock: half a radian about z.
        let mut e = RobotDescription::from_urdf(TWO).unwrap();
        e.lock(&BTreeMap::from([("a".to_string(), 0.5)])).unwrap();
        let (r, _) = e.joint("a").unwrap().lock_transform().unwrap();
        assert!((r[1][0] - 0.5f64.sin()).abs() < 1e-15 && (r[0][0] - 0.5f64.cos()).abs() < 1e-15);
        assert!(e.fixed_to_root("l1") && !e.fixed_to_root("l2"));
        // 0.5 + 0.3 + 0.2 of travel; locked at 0.1, 0.1 of it.
        assert!((e.reach_bound("l2", [0.0; 3]).unwrap() - 1.0).abs() < 1e-12);
        assert!((d.reach_bound("l2", [0.0; 3]).unwrap() - 0.9).abs() < 1e-12);
    }

    #[test]
    fn refusals() {
        let mut d = RobotDescription::from_urdf(TWO).unwrap();
        let lock = |d: &mut RobotDescription, n: &str, v: f64| {
            d.lock(&BTreeMap::from([(n.to_string(), v)])).unwrap_err()
        };
        assert_eq!(
            lock(&mut d, "zz", 0.0),
            RobotError::UnknownLocked("zz".into())
        );
        assert!(matches!(
            lock(&mut d, "a", 2.0),
            RobotError::LockOutside { .. }
        ));
        assert!(matches!(
            lock(&mut d, "a", f64::NAN),
            RobotError::LockOutside { .. }
        ));
        let bad = TWO.replace("axis xyz=\"0 0 2\"", "axis xyz=\"0 0 0\"");
        assert_eq!(
            RobotDescription::from_urdf(&bad).unwrap_err(),
            RobotError::ZeroAxis { joint: "a".into() }
        );
        let bad = TWO.replace("<child link=\"l2\"/>", "<child link=\"nope\"/>");
        assert!(matches!(
            RobotDescription::from_urdf(&bad).unwrap_err(),
            RobotError::MissingLink { .. }
        ));
        let bad = TWO.replace("type=\"prismatic\"", "type=\"floating\"");
        assert!(matches!(
            RobotDescription::from_urdf(&bad).unwrap_err(),
            RobotError::UnsupportedJoint { .. }
        ));
        let bad = TWO.replace("<mass value=\"1\"/>", "<mass value=\"-1\"/>");
        assert_eq!(
            RobotDescription::from_urdf(&bad).unwrap_err(),
            RobotError::BadInertial("l1".into())
        );
        assert!(matches!(
            RobotDescription::from_urdf("<robot").unwrap_err(),
            RobotError::Parse(_)
        ));
    }
}
