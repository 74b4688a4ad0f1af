//! The policy file: a trained network and everything needed to run it on a robot.
//!
//! A safetensors file (see `docs/policy-file.md`). Tensors, all `F64`:
//! `layer{i}.weight` (`outputs × inputs`, row-major), `layer{i}.bias`, `input_mean`,
//! `input_std`, `output_mean`, `output_std`. Metadata: `format` = [`FORMAT`],
//! `format_version` = [`FORMAT_VERSION`], `meta` = the JSON of [`PolicyMeta`], and `checksum`,
//! an FNV-1a-64 hash of the `meta` text followed by the tensor bytes in name order, so that a
//! flipped bit anywhere is caught.
//!
//! The network is `u = μ_u + σ_u ⊙ N((z − μ_z) / σ_z)` with `z` the input features in file
//! order and `N` fully connected with softplus hidden units and linear outputs.

mod evaluator;
mod features;
mod file;
pub mod gravity;
pub mod kinematics;

pub use evaluator::{sigmoid, softplus, EvalError, Evaluator};
pub use features::{FeatureMap, FeatureScratch, TargetState};
pub use file::PolicyError;
pub use gravity::{GravityBody, GravityModel, GravityScratch};
pub use kinematics::{ChainJoint, JointType, KinematicChain};

use serde::{Deserialize, Serialize};

use crate::wire::TargetMessage;

/// The `format` metadata value of every policy file.
pub const FORMAT: &str = "lfc-policy";
/// The file format version this code reads and writes.
pub const FORMAT_VERSION: u32 = 1;
/// The longest control period a policy may declare (s). The controller's watchdog derives its
/// stale-state timeout from the period, so the period bounds how long a torque can outlive the
/// robot's last state.
pub const MAX_PERIOD: f64 = 1.0;
/// The shortest control period a policy may declare (s): 10 kHz.
pub const MIN_PERIOD: f64 = 1e-4;
/// The largest control limit a policy may declare (the unit of its commands, N·m or N).
pub const MAX_CONTROL_LIMIT: f64 = 1e5;

/// One block of the network's input vector, in file order.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feature {
    /// The positions of every joint in `joint_names`, in that order.
    JointPositions,
    /// The velocities of every joint in `joint_names`, in that order.
    JointVelocities,
    /// The task point (hand, tip) by forward kinematics of `chain`: 3 values.
    TaskPoint,
    /// The task target: 3 values.
    Target,
    /// The task target's velocity (m/s): 3 values. The trainer knows it (a trial's target moves
    /// at a constant velocity, the task file's `target_motion`); on the robot the caller gives
    /// it ([`Evaluator::set_target_velocity`]; `policy_node` estimates it from the stamped
    /// targets it receives). A policy that sees only the target's position treats a target
    /// that moves as one that is still and trails it (decision 014).
    TargetVelocity,
    /// The task point minus the target, `p(q) − target` (by forward kinematics of `chain`):
    /// 3 values. Normalized on its own, it resolves the last millimetres of a reach that the
    /// two points, each spread over the whole workspace, blur.
    TaskError,
    /// `sin q_j, cos q_j` of each named joint, in order: 2 values per joint. For a joint whose
    /// angle wraps (the ball's heading), where the raw angle would make the same pose look
    /// different to the network. Written `{ "sin_cos": ["ball_heading"] }`.
    SinCos(Vec<String>),
    /// The positions of the named joints, in order: for a task whose other coordinates do not
    /// matter (the swimmer's position in the water). Written `{ "positions": ["joint_a"] }`.
    Positions(Vec<String>),
    /// The task error `p(q) − target` in the frame of the named chain joint after it moves
    /// (the frame of the link it drives): `R_kᵀ (p − target)`, 3 values. With the base joint
    /// named, and the base's own angle left out of the inputs, the network sees a reach the
    /// same whatever the base's heading: a planar arm's controller is then the same for every
    /// heading, and learning it for the full circle is no harder than for a narrow sector
    /// (decision 022). Written `{ "task_error_in": "joint0" }`.
    TaskErrorIn(String),
    /// The velocities of the named joints, in order: a subset, as `positions` (the swimmer's
    /// heading rate and joint rates, its base's translation rates being seen in its own frame
    /// through `planar_velocity_in`). Written `{ "velocities": ["joint_a"] }`.
    Velocities(Vec<String>),
    /// A planar base's velocity in its own frame: three joints named `[x, y, heading]` (two
    /// prismatic joints along the world's `x` and `y`, a revolute one about `z`) give
    /// `(cos θ ẋ + sin θ ẏ, −sin θ ẋ + cos θ ẏ)`, 2 values: forward and sideways speed. A
    /// swimmer's stroke looks the same to the network whatever its heading. Written
    /// `{ "planar_velocity_in": ["x", "y", "heading"] }`.
    PlanarVelocityIn(Vec<String>),
}

impl Feature {
    /// Whether the feature needs the forward kinematics of `chain`.
    pub fn needs_chain(&self) -> bool {
        matches!(
            self,
            Feature::TaskPoint | Feature::TaskError | Feature::TaskErrorIn(_)
        )
    }

    /// Whether the policy sees the target through this feature.
    pub fn sees_target(&self) -> bool {
        matches!(
            self,
            Feature::Target | Feature::TaskError | Feature::TaskErrorIn(_)
        )
    }
}

impl Feature {
    /// Number of inputs this feature contributes for a robot with `n` joints.
    pub fn width(&self, n: usize) -> usize {
        match self {
            Feature::JointPositions | Feature::JointVelocities => n,
            Feature::TaskPoint
            | Feature::Target
            | Feature::TargetVelocity
            | Feature::TaskError
            | Feature::TaskErrorIn(_) => 3,
            Feature::SinCos(joints) => 2 * joints.len(),
            Feature::Positions(joints) | Feature::Velocities(joints) => joints.len(),
            Feature::PlanarVelocityIn(_) => 2,
        }
    }
}

/// The hidden-unit activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `ln(1 + eˣ)`, the smooth rectifier of the paper (section IV-E).
    Softplus,
}

/// How the policy was trained (free-form numbers are kept as JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// `regression`, `regression-gains` or `admm`.
    pub method: String,
    /// Hyper-parameters, e.g. `{"alpha": 1.0, "hidden": [10, 10]}`.
    pub hyperparameters: serde_json::Value,
    /// Number of training trials and samples.
    pub trials: usize,
    pub samples: usize,
    /// Seed of the training trials.
    pub seed: u64,
    /// Final loss terms and any costs measured during training.
    pub results: serde_json::Value,
}

/// Where a policy's target comes from: the topic (relative, resolved in the node's namespace)
/// and the standard message that carries it. The three numbers the `target` feature reads are
/// the point of a `geometry_msgs/msg/PointStamped` (a reach target, the ball's goal) or the linear
/// velocity of a `geometry_msgs/msg/TwistStamped` (the swimmer's target velocity). Written
/// `{"topic": "target_velocity", "message": "geometry_msgs/msg/TwistStamped"}`; absent means
/// [`TaskInput::default`], `PointStamped` on `target` (every older file).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskInput {
    pub topic: String,
    pub message: TargetMessage,
}

impl Default for TaskInput {
    fn default() -> Self {
        TaskInput {
            topic: crate::topics::TARGET.into(),
            message: TargetMessage::PointStamped,
        }
    }
}

impl TaskInput {
    /// A target velocity, `TwistStamped` on `target_velocity`.
    pub fn target_velocity() -> TaskInput {
        TaskInput {
            topic: crate::topics::TARGET_VELOCITY.into(),
            message: TargetMessage::TwistStamped,
        }
    }

    pub fn is_default(&self) -> bool {
        *self == TaskInput::default()
    }

    /// A relative, valid, non-empty topic; a velocity target not read as a moving point.
    fn check(&self, features: &[Feature]) -> Result<(), String> {
        let t = &self.topic;
        if t.is_empty() || t.starts_with('/') || t.ends_with('/') {
            return Err(format!(
                "task_input topic {t:?} must be a non-empty relative name (no leading or trailing `/`)"
            ));
        }
        crate::topics::check_name(t).map_err(|e| format!("task_input: {e}"))?;
        if self.message == TargetMessage::TwistStamped
            && features.contains(&Feature::TargetVelocity)
        {
            return Err(
                "task_input: a target carried as a velocity (TwistStamped) has no motion for the \
                 target_velocity feature to estimate"
                    .into(),
            );
        }
        Ok(())
    }
}

/// The metadata of a policy file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyMeta {
    /// Task name, e.g. `arm` or `nlink5`.
    pub task: String,
    /// Robot name (the URDF `<robot name>`).
    pub robot: String,
    /// The joints whose positions and velocities the policy reads, in input order.
    pub joint_names: Vec<String>,
    /// The commanded joints, in output order (a forward command controller's `joints`).
    pub command_names: Vec<String>,
    /// The input features, in order.
    pub features: Vec<Feature>,
    pub activation: Activation,
    /// Symmetric limit of each output: commands are clamped to `±limit`.
    pub control_limits: Vec<f64>,
    /// The control period the policy was trained for (s).
    pub period: f64,
    /// Kinematics of the task point; required if `features` has `task_point`.
    pub chain: Option<KinematicChain>,
    pub training: Provenance,
    /// Joints the policy assumes held fixed (joint name → position, rad or m): a task file's
    /// locked joints. Absent (empty) in files of tasks without any, and in older files.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub locked: std::collections::BTreeMap<String, f64>,
    /// FNV-1a 64 (hex) of the task file and its robot file (`msgs::task_file::TaskSpec::hash`);
    /// absent for the built-in tasks and in older files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task_hash: Option<String>,
    /// Gravity compensation: when present, every command is the network's output plus the
    /// holding torque `g(q)` of this tree of bodies for its joint ([`gravity`]), so the network
    /// learns only the part of the control that moves the robot. Absent in older files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gravity_compensation: Option<GravityModel>,
    /// The topic and message the target arrives in ([`TaskInput`]); absent: `PointStamped` on
    /// `target`.
    #[serde(default, skip_serializing_if = "TaskInput::is_default")]
    pub task_input: TaskInput,
}

/// One fully connected layer: `y = W x + b`.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    pub inputs: usize,
    pub outputs: usize,
    /// `outputs × inputs`, row-major.
    pub weight: Vec<f64>,
    pub bias: Vec<f64>,
}

/// Input and output normalization.
#[derive(Debug, Clone, PartialEq)]
pub struct Normalization {
    pub input_mean: Vec<f64>,
    pub input_std: Vec<f64>,
    pub output_mean: Vec<f64>,
    pub output_std: Vec<f64>,
}

/// A validated policy: build one with [`Policy::new`] or [`Policy::from_bytes`].
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    meta: PolicyMeta,
    layers: Vec<Layer>,
    norm: Normalization,
    features: FeatureMap,
    gravity: Option<GravityMap>,
}

/// Where the gravity model's joints are among the state joints, and which of its bodies each
/// command compensates.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct GravityMap {
    /// For each body, the state index of its joint.
    pub(crate) state_index: Vec<usize>,
    /// For each command, the index of its joint's body.
    pub(crate) command_body: Vec<usize>,
}

impl GravityMap {
    fn new(model: &GravityModel, joints: &[String], commands: &[String]) -> Result<Self, String> {
        model.validate()?;
        let state_index = model
            .bodies
            .iter()
            .map(|b| {
                joints.iter().position(|j| *j == b.joint).ok_or_else(|| {
                    format!(
                        "gravity compensation: joint `{}` is not an input joint",
                        b.joint
                    )
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let command_body = commands
            .iter()
            .map(|c| {
                model
                    .bodies
                    .iter()
                    .position(|b| b.joint == *c)
                    .ok_or_else(|| {
                        format!("gravity compensation has no body for commanded joint `{c}`")
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(GravityMap {
            state_index,
            command_body,
        })
    }
}

impl Policy {
    /// Checks every size, name and number, and builds the policy.
    pub fn new(
        meta: PolicyMeta,
        layers: Vec<Layer>,
        norm: Normalization,
    ) -> Result<Policy, PolicyError> {
        let bad = |s: String| Err(PolicyError::Invalid(s));
        let n = meta.joint_names.len();
        if n == 0 {
            return bad("no joints".into());
        }
        let mut seen = std::collections::HashSet::new();
        for name in meta.joint_names.iter().chain(&meta.command_names) {
            if name.is_empty() {
                return bad("empty joint name".into());
            }
        }
        for name in &meta.joint_names {
            if !seen.insert(name) {
                return bad(format!("joint `{name}` listed twice"));
            }
        }
        let mut commanded = std::collections::HashSet::new();
        for name in &meta.command_names {
            if !commanded.insert(name) {
                return bad(format!("commanded joint `{name}` listed twice"));
            }
        }
        for (name, q) in &meta.locked {
            if name.is_empty() || seen.contains(name) || commanded.contains(name) {
                return bad(format!(
                    "locked joint `{name}` is empty or also a policy joint"
                ));
            }
            if !q.is_finite() {
                return bad(format!("locked joint `{name}` at a non-finite position"));
            }
        }
        if meta.locked.len() > 1024 {
            return bad("more than 1024 locked joints".into());
        }
        if let Some(h) = &meta.task_hash {
            if h.len() != 16 || !h.chars().all(|c| c.is_ascii_hexdigit()) {
                return bad(format!("task_hash `{h}` is not 16 hex digits"));
            }
        }
        if meta.features.is_empty() {
            return bad("no input features".into());
        }
        meta.task_input
            .check(&meta.features)
            .map_err(PolicyError::Invalid)?;
        let n_in: usize = meta.features.iter().map(|f| f.width(n)).sum();
        let n_out = meta.command_names.len();
        if n_out == 0 {
            return bad("no commanded joints".into());
        }
        if meta.control_limits.len() != n_out {
            return bad(format!(
                "{} control limits for {n_out} commands",
                meta.control_limits.len()
            ));
        }
        if let Some(l) = meta
            .control_limits
            .iter()
            .find(|l| !(**l > 0.0 && **l <= MAX_CONTROL_LIMIT))
        {
            return bad(format!(
                "control limits must be positive and at most {MAX_CONTROL_LIMIT} (got {l})"
            ));
        }
        if !(MIN_PERIOD..=MAX_PERIOD).contains(&meta.period) {
            return bad(format!(
                "period must be between {MIN_PERIOD} and {MAX_PERIOD} s (got {})",
                meta.period
            ));
        }
        let features =
            FeatureMap::for_joints(&meta.joint_names, meta.features.clone(), meta.chain.clone())
                .map_err(PolicyError::Invalid)?;
        let gravity = meta
            .gravity_compensation
            .as_ref()
            .map(|g| GravityMap::new(g, &meta.joint_names, &meta.command_names))
            .transpose()
            .map_err(PolicyError::Invalid)?;
        if layers.is_empty() {
            return bad("no layers".into());
        }
        let mut width = n_in;
        for (i, l) in layers.iter().enumerate() {
            if l.inputs != width
                || l.weight.len() != l.inputs * l.outputs
                || l.bias.len() != l.outputs
                || l.outputs == 0
            {
                return Err(PolicyError::Shape(format!(
                    "layer {i} is {}×{} with {} weights and {} biases, after a layer of width {width}",
                    l.outputs,
                    l.inputs,
                    l.weight.len(),
                    l.bias.len()
                )));
            }
            if l.weight.iter().chain(&l.bias).any(|x| !x.is_finite()) {
                return Err(PolicyError::NonFinite(format!("layer{i}")));
            }
            width = l.outputs;
        }
        if width != n_out {
            return Err(PolicyError::Shape(format!(
                "network has {width} outputs for {n_out} commands"
            )));
        }
        let sizes = [
            ("input_mean", &norm.input_mean, n_in),
            ("input_std", &norm.input_std, n_in),
            ("output_mean", &norm.output_mean, n_out),
            ("output_std", &norm.output_std, n_out),
        ];
        for (name, v, want) in sizes {
            if v.len() != want {
                return Err(PolicyError::Shape(format!(
                    "{name} has {} entries, expected {want}",
                    v.len()
                )));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(PolicyError::NonFinite(name.into()));
            }
        }
        if norm
            .input_std
            .iter()
            .chain(&norm.output_std)
            .any(|s| *s <= 0.0)
        {
            return bad("normalization scales must be positive".into());
        }
        Ok(Policy {
            meta,
            layers,
            norm,
            features,
            gravity,
        })
    }

    pub fn meta(&self) -> &PolicyMeta {
        &self.meta
    }
    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }
    pub fn normalization(&self) -> &Normalization {
        &self.norm
    }
    /// The input features.
    pub fn feature_map(&self) -> &FeatureMap {
        &self.features
    }
    /// Number of network inputs.
    pub fn inputs(&self) -> usize {
        self.layers[0].inputs
    }
    /// Number of commands.
    pub fn outputs(&self) -> usize {
        self.meta.command_names.len()
    }
    /// Number of state joints.
    pub fn joints(&self) -> usize {
        self.meta.joint_names.len()
    }

    /// Refuses a policy made for another robot: the robot must have every joint the policy
    /// reads and commands (in any order).
    pub fn check_robot(&self, robot_joints: &[String]) -> Result<(), PolicyError> {
        let missing: Vec<&String> = self
            .meta
            .joint_names
            .iter()
            .chain(&self.meta.command_names)
            .filter(|j| !robot_joints.contains(j))
            .collect();
        if missing.is_empty() {
            Ok(())
        } else {
            Err(PolicyError::WrongRobot(format!(
                "policy for robot `{}` needs joints {:?} that this robot lacks",
                self.meta.robot, missing
            )))
        }
    }
}

/// For each chain joint, its index among `joints`; checks the chain is there when needed.
/// For each joint the `sin_cos` and `positions` features name, in feature order, its index
/// among `joints`.
pub fn named_indices(joints: &[String], features: &[Feature]) -> Result<Vec<usize>, String> {
    let mut out = Vec::new();
    for f in features {
        if let Feature::SinCos(names)
        | Feature::Positions(names)
        | Feature::Velocities(names)
        | Feature::PlanarVelocityIn(names) = f
        {
            if names.is_empty() {
                return Err(format!(
                    "feature {} names no joint",
                    serde_json::to_string(f).unwrap_or_default()
                ));
            }
            if matches!(f, Feature::PlanarVelocityIn(_)) && names.len() != 3 {
                return Err(format!(
                    "feature {} names {} joints, not 3 (x, y, heading)",
                    serde_json::to_string(f).unwrap_or_default(),
                    names.len()
                ));
            }
            for name in names {
                let i = joints
                    .iter()
                    .position(|j| j == name)
                    .ok_or_else(|| format!("feature joint `{name}` is not an input joint"))?;
                out.push(i);
            }
        }
    }
    Ok(out)
}

pub fn chain_indices(
    joints: &[String],
    features: &[Feature],
    chain: Option<&KinematicChain>,
) -> Result<Vec<usize>, String> {
    let Some(f) = features.iter().find(|f| f.needs_chain()) else {
        return Ok(Vec::new());
    };
    let chain = chain.ok_or_else(|| {
        format!(
            "feature {} needs a kinematic chain",
            serde_json::to_string(f).unwrap_or_default()
        )
    })?;
    chain.validate()?;
    chain
        .joints
        .iter()
        .map(|j| {
            joints
                .iter()
                .position(|x| *x == j.joint)
                .ok_or_else(|| format!("chain joint `{}` is not an input joint", j.joint))
        })
        .collect()
}

/// For each `task_error_in` feature, in feature order, the position of the joint it names in
/// the chain.
pub fn frame_indices(features: &[Feature], chain: &KinematicChain) -> Result<Vec<usize>, String> {
    features
        .iter()
        .filter_map(|f| match f {
            Feature::TaskErrorIn(name) => Some(name),
            _ => None,
        })
        .map(|name| {
            chain
                .joints
                .iter()
                .position(|j| j.joint == *name)
                .ok_or_else(|| {
                    format!("feature task_error_in names `{name}`, which is not a chain joint")
                })
        })
        .collect()
}

#[cfg(test)]
mod tests;
