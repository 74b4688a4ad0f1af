//! The reaching tasks of paper section IV: `arm` (IV-C) and planar `nlink` (V-D).
//!
//! A task is a robot model, a cost, and the distributions its trials are drawn from.
//!
//! **Cost** (per trajectory of T steps of h seconds; the built-in tasks have h = 0.02 s and
//! T = 100, a task file sets its own in `[horizon]`):
//! `L = Σ_{t=1..T} h·(w_task·‖p(q_t) − target‖² + w_velocity·‖q̇_t‖²) + Σ_{t=0..T−1} h·w_effort·‖u_t − g(q_t)‖²
//!  + w_terminal·‖p(q_T) − target‖² + w_terminal_velocity·‖q̇_T‖²`
//! plus, only where a torque exceeds its URDF effort limit, `w_limit·(|u| − u_max)²`, and only
//! where a joint leaves its URDF position limits, `h·w_position_limit·(q_t − bound)²`, and with a
//! posture weight, `Σ_{t=1..T} h·w_posture·‖q_t − q̄‖²` (`q̄` the middle of the trial ranges,
//! [`Task::posture_reference`]; zero on the built-in tasks, 1e-2 on the Panda: decision 021),
//! and with a drag weight (the swimmer's), `Σ_{t=0..T−1} h·w_drag·Σ_s ‖F_s(q_t, q̇_t)‖²/ℓ_s` over
//! the fluid's drag forces on the body's segments ([`crate::model::Model::drag_forces`]).
//! `g(q) = ID(q, 0, 0)` is the holding torque (gravity, and any static load the model carries);
//! with `effort_reference = zero` it is left out and the effort term is the paper's `‖u_t‖²`.
//!
//! | task | w_task | w_effort | effort from | w_velocity | w_limit | w_terminal | w_terminal_velocity | w_position_limit |
//! |---|---|---|---|---|---|---|---|---|
//! | arm | 2 | 1e-4 | g(q) | 3e-3 | 1 | 1 | 0.01 | 0 |
//! | nlink | 1 | 1e-3 | g(q) (zero: the arms move in the horizontal plane) | 3e-3 | 0 | 0 | 0 | 0 |
//!
//! The effort is measured around the holding torque so that holding the hand at the target
//! costs nothing: with the plain `‖u‖²` the optimum trades centimetres of reach for less gravity
//! torque (the arm's optimal trajectories ended 34.6 mm short on average, 2.2 mm around g(q):
//! `trainer/tests/precise_cost.rs`; decision 014). The light terminal terms make the learned
//! policy hold at the target past the 2 s horizon (in rapier, 10 s holds within 1–12 mm against
//! 2–32 mm without them; decision 014). The effort weight is small so that the
//! arm's first-step torques stay moderate (1e-5 gave torque spikes of 160 N·m and policies that
//! went unstable). The small
//! joint-velocity weight is a regularizer: without it the redundant directions (the arm's elbow
//! swivel, an N-link arm's self-motion) are nearly free, the optimum is a long flat curved valley,
//! and Gauss–Newton needs hundreds of iterations instead of about ten (see
//! `docs/decisions/001-discretization-and-solver.md`). On the arm the limit penalty keeps the
//! optimal torques within the URDF effort limits, which the policy is clamped to at run time; on
//! the N-link arms it is off (their optimal torques stay inside the limits, and the penalty's kink
//! made Gauss–Newton cycle on `nlink2`).
//! The **task error** is the final distance `‖p(q_T) − target‖` (m).
//!
//! **Trials**: initial poses are at rest, each joint uniform in the task's `init_range`; targets are
//! the task point of a second pose drawn from the same ranges, so every target is reachable (or,
//! for a task file that asks for it, uniform in a box).
//!
//! **Task files** (`docs/task-file.md`, read by `msgs::task_file`) describe any URDF arm:
//! [`Task::from_spec`] builds the task from one. `tasks/arm.toml` and `tasks/nlink{2,5,10}.toml`
//! describe the built-in tasks above, and `trainer/tests/task_files.rs` shows they give the same
//! trials, optimal costs and policies.

use std::collections::BTreeMap;

use msgs::policy::Feature;
pub use msgs::task_file::EffortReference;
use msgs::task_file::{
    default_features, CostSection, HorizonSection, ModelSection, ModelTaskSpec, NetworkSection,
    TargetMotionSection, TargetSpec, TaskFileError, TaskSpec, TrainingSection,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::model::urdf::chain_from_description;
use crate::model::{load_urdf_str, Model, TaskModel};
use crate::robots;
use crate::trajopt::Problem;

/// Discrete time step (s) of the built-in tasks, as in the paper, and a task file's default
/// (`horizon.h`); a task's own is [`Task::h`].
pub const H: f64 = 0.02;
/// Horizon (steps) of the built-in tasks, as in the paper (2 s), and a task file's default
/// (`horizon.steps`); a task's own is [`Task::horizon`].
pub const T: usize = 100;

/// Which task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "task", rename_all = "lowercase")]
pub enum TaskKind {
    /// 3D humanoid arm, 4 DOF.
    Arm,
    /// Planar arm with `links` equal links.
    Nlink { links: usize },
    /// The rolling ball of section IV-A (`docs/tasks.md`): no URDF, the trainer's own model.
    Ball,
    /// The swimmer of section IV-B (`docs/tasks.md`): no URDF, the trainer's own model.
    Swimmer,
}

/// Weights of the cost terms (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CostWeights {
    /// Weight of the squared hand–target distance, per second.
    pub task: f64,
    /// Weight of the squared joint torques, per second.
    pub effort: f64,
    /// Weight of the squared joint velocities, per second: a small regularizer that gives the
    /// redundant (self-motion) directions of the arm some curvature.
    pub velocity: f64,
    /// Weight of the squared torque-limit violation, per step.
    pub limit: f64,
    /// What the effort term measures torques from: `g(q) = ID(q, 0, 0)` or zero.
    #[serde(default)]
    pub effort_reference: EffortReference,
    /// Weight of the squared final task-point–target distance, once per trajectory (1/m²).
    #[serde(default)]
    pub terminal: f64,
    /// Weight of the squared final joint velocities, once per trajectory (s²/rad²).
    #[serde(default)]
    pub terminal_velocity: f64,
    /// Weight of the squared joint-position-limit violation, per second (1/(rad²·s)): where
    /// `q_t` leaves the URDF limits, `w·h·(q_t − bound)²`. Left out of the JSON when zero, so
    /// the metadata of policies trained without it is unchanged.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub position_limit: f64,
    /// Weight of the squared distance of every joint from the task's posture reference (the
    /// middle of its trial range, [`Task::posture_reference`]), per second (1/(rad²·s)):
    /// `h·w·‖q_t − q̄‖²`. It gives a redundant arm's self-motion a restoring force (the Panda's
    /// 7 joints leave 4 directions the task point does not see). Left out of the JSON when
    /// zero.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub posture: f64,
    /// Weight of the squared drag forces of the fluid, per second (m/(N²·s)):
    /// `h·w·Σ_s ‖F_s‖²/ℓ_s` at each stage's `(q_t, q̇_t)` ([`crate::model::Model::drag_forces`]).
    /// The swimmer's penalty on high drag forces. Left out of the JSON when zero.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub drag: f64,
    /// What the task term measures: the task point's position against the target (the reaches)
    /// or its velocity (the swimmer). Left out of the JSON for positions.
    #[serde(default, skip_serializing_if = "TaskTerm::is_position")]
    pub task_term: TaskTerm,
}

/// The quantity the task term (`w_task`, `w_terminal`) compares with the target: the task
/// file's `cost.task_term`.
pub use msgs::task_file::TaskTerm;

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl CostWeights {
    /// Whether the effort term is measured around the holding torque `g(q)`.
    pub fn gravity_referenced(&self) -> bool {
        self.effort_reference == EffortReference::Gravity
    }
}

/// One trial: an initial state and a target, still or moving at a constant velocity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    pub q0: Vec<f64>,
    pub v0: Vec<f64>,
    /// Where the target is at the start.
    pub target: [f64; 3],
    /// Its velocity (m/s; the task file's `target_motion`), zero for a still target.
    #[serde(default, skip_serializing_if = "is_still")]
    pub target_velocity: [f64; 3],
}

/// Whether a target velocity is zero (serde leaves it out of files then).
pub(crate) fn is_still(v: &[f64; 3]) -> bool {
    *v == [0.0; 3]
}

impl Trial {
    /// A trial whose target stays at `target`.
    pub fn still(q0: Vec<f64>, v0: Vec<f64>, target: [f64; 3]) -> Trial {
        Trial {
            q0,
            v0,
            target,
            target_velocity: [0.0; 3],
        }
    }

    /// Whether every number of the trial is finite (the solver refuses one that is not).
    pub fn is_finite(&self) -> bool {
        self.q0
            .iter()
            .chain(&self.v0)
            .chain(&self.target)
            .chain(&self.target_velocity)
            .all(|x| x.is_finite())
    }

    /// Where the target is after `step` steps of `h` seconds.
    pub fn target_at(&self, h: f64, step: usize) -> [f64; 3] {
        crate::trajopt::moving_target(self.target, self.target_velocity, h, step)
    }

    /// Where the target is after `step` steps of `h` seconds, and its velocity: what a policy
    /// reads there.
    pub fn goal_at(&self, h: f64, step: usize) -> msgs::policy::TargetState {
        msgs::policy::TargetState {
            position: self.target_at(h, step),
            velocity: self.target_velocity,
        }
    }
}

/// Why a task could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    #[error("an N-link arm needs at least 1 link (got {0})")]
    NoLinks(usize),
    #[error("an N-link arm has at most {max} links here (got {0})", max = MAX_LINKS)]
    TooManyLinks(usize),
    #[error(transparent)]
    Urdf(#[from] crate::model::urdf::UrdfError),
    #[error(transparent)]
    File(#[from] TaskFileError),
    #[error("task `{0}` is the trainer's own model, not a URDF robot: it takes no --urdf")]
    NoUrdf(String),
    #[error(transparent)]
    Ball(#[from] crate::model::BallError),
    #[error(transparent)]
    Swimmer(#[from] crate::model::SwimmerError),
    #[error("robot has {got} joints but task `{task}` expects {want}")]
    WrongDof {
        task: String,
        got: usize,
        want: usize,
    },
}

/// The largest N-link arm accepted.
pub const MAX_LINKS: usize = 50;

/// A reaching task: robot, cost weights and trial distributions.
#[derive(Debug, Clone)]
pub struct Task {
    /// `arm`, `nlink5`, or the task file's name.
    pub name: String,
    pub model: TaskModel,
    pub weights: CostWeights,
    /// Time step (s): of the trajectory problems, the evaluation rollouts and the policy's
    /// control period.
    pub h: f64,
    /// Horizon `T` (steps) of the trajectory problems and the evaluation rollouts.
    pub horizon: usize,
    /// Per-joint range of the initial (and target-generating) poses.
    pub init_range: Vec<(f64, f64)>,
    /// The link the task point is fixed to.
    pub task_link: String,
    /// Where trial targets come from.
    pub targets: TargetSpec,
    /// How trial targets move (the task file's `target_motion`; still by default).
    pub target_motion: TargetMotionSection,
    /// Joints held fixed at these positions (rad or m), not in the model's coordinates.
    pub locked: BTreeMap<String, f64>,
    /// The task file's hash (`msgs::task_file::TaskSpec::hash`); `None` for a built-in task.
    pub file_hash: Option<String>,
    /// Network and training defaults (`trainer train` flags override them).
    pub hidden: Vec<usize>,
    /// The network's input blocks.
    pub features: Vec<Feature>,
    /// Whether the policy adds the holding torque `g(q)` to its network's output (the task
    /// file's `network.gravity_compensation`); the network learns the controls and gains less
    /// `g` and `∂g/∂q` ([`crate::train::subtract_feedforward`]).
    pub gravity_compensation: bool,
    pub training: TrainingSection,
    /// The largest fraction of a run's training trials that may fail and be skipped
    /// ([`crate::train::MAX_FAILED_FRACTION`], the swimmer's more: decision 020).
    pub max_failed_fraction: f64,
    /// Where training trials' solutions are kept between runs (`trainer train --trajectories
    /// DIR`; [`crate::trajectory_cache`]); `None`: every trial is solved.
    pub trajectory_cache: Option<crate::trajectory_cache::TrajectoryCache>,
}

impl Task {
    /// The task with its shipped robot.
    pub fn new(kind: TaskKind) -> Result<Task, TaskError> {
        let (xml, link) = match kind {
            TaskKind::Arm => (robots::ARM_URDF.to_string(), robots::ARM_TASK_LINK),
            TaskKind::Nlink { links } => {
                check_links(links)?;
                (robots::nlink_urdf_text(links), robots::NLINK_TASK_LINK)
            }
            TaskKind::Ball => return Task::ball(),
            TaskKind::Swimmer => return Task::swimmer(),
        };
        let task = Task::with_urdf(kind, &xml)?;
        debug_assert_eq!(task.task_link(), link);
        Ok(task)
    }

    /// The task on another description of its robot (same joints, other numbers).
    pub fn with_urdf(kind: TaskKind, xml: &str) -> Result<Task, TaskError> {
        let (want, link) = match kind {
            TaskKind::Arm => (4, robots::ARM_TASK_LINK),
            TaskKind::Nlink { links } => {
                check_links(links)?;
                (links, robots::NLINK_TASK_LINK)
            }
            TaskKind::Ball | TaskKind::Swimmer => return Err(TaskError::NoUrdf(kind.name())),
        };
        let model = load_urdf_str(xml, link)?;
        if model.dof() != want {
            return Err(TaskError::WrongDof {
                task: kind.name(),
                got: model.dof(),
                want,
            });
        }
        let mut task = Task::nlink_settings(kind.name(), model.into(), link);
        match kind {
            TaskKind::Nlink { links } => task.init_range = robots::nlink_pose_ranges(links),
            // The arm's cost, trials, inputs and training are its shipped task file's
            // (`tasks/arm.toml`; decisions 014 and 019 measure them), on this description of it.
            _ => task.set_from_spec(&TaskSpec::shipped("arm").expect("compiled in")?),
        }
        Ok(task)
    }

    /// The rolling ball (paper section IV-A; every number in `docs/tasks.md`): its shipped task
    /// file `tasks/ball.toml` (compiled in). Roll the centre to a goal on the ground,
    /// `L = Σ h (‖p − goal‖² + 0.01 ‖u‖² + 10⁻³ ‖q̇‖²)`. Trials start at rest on the ground, `x, y`
    /// uniform in ±1 m, heading uniform in ±π, spin 0; the goal (a task parameter the network
    /// sees) is uniform in ±0.5 m at the rest height. The contact is the rigid law
    /// ([`crate::model::ContactLaw::Rigid`], decision 029) at the task's step. The network sees
    /// what the cost and the dynamics depend on, in the ball's own frame (turned by its
    /// heading): the goal error, the forward and sideways speed, and the heading and spin rates;
    /// so a reach looks the same whatever the heading and wherever the ball is.
    pub fn ball() -> Result<Task, TaskError> {
        Task::shipped_model("ball")
    }

    /// The swimmer (paper section IV-B; every number in `docs/tasks.md`): its shipped task file
    /// `tasks/swimmer.toml` (compiled in). Reach and hold a target forward velocity of the
    /// centre of mass against the current, `L = Σ h (100 ‖ṗ − (v*, 0)‖² + 0.5 ‖u‖² +
    /// 10⁻³ ‖q̇‖²)` with `ṗ` the centre of mass's velocity over each step. With a velocity weight
    /// of 1 and effort 0.01 (the ball's), a 0.1 m/s error cost as much as 1 N·m of stroke and
    /// the optimum often did not swim; with effort 0.01 against 100, every optimum pressed its
    /// torques onto the (then 2 N·m) limit, whose penalty's kink then broke the gains (decision
    /// 020). The water's current pushes with a body force too (0.3 N), so a glide loses speed and
    /// the optima stroke cyclically instead of kicking and coasting (decision 027). The joints'
    /// ±1.75 rad range is in the cost (`position_limit` 1000): without it most optima folded a
    /// joint to 2–4 rad, which the evaluation rollout's stops (and a real swimmer's body) do not
    /// allow, so no policy could follow them (decision 026). Trials start at rest at the origin,
    /// heading uniform in ±π, joints uniform in ±1 rad; the target velocity `v*` (a task
    /// parameter the network sees) is uniform in 0–0.15 m/s along `+x`. The network sees the
    /// target, the heading as `sin, cos`, the joint angles and every velocity, not the position
    /// in the water, on which nothing depends. 64×64 at α = 0.1: the optima's impulsive strokes
    /// are fitted far better than by 20×20 at α = 1 (control loss 0.63 against 1.53; decision
    /// 026). Up to 30 % of a run's trials may fail: about one in five ends on the torque limit
    /// without gains (decision 020).
    pub fn swimmer() -> Result<Task, TaskError> {
        Task::shipped_model("swimmer")
    }

    /// A shipped model task, as the built-in `ball` and `swimmer`: no file hash, so that their
    /// policies' metadata are those of the built-in tasks.
    fn shipped_model(name: &str) -> Result<Task, TaskError> {
        let spec = ModelTaskSpec::shipped(name).expect("compiled in")?;
        let mut task = Task::from_model_spec(&spec)?;
        task.file_hash = None;
        Ok(task)
    }

    /// The task a checked task file on one of the trainer's own models describes
    /// (`[model]`: the ball or the swimmer).
    pub fn from_model_spec(spec: &ModelTaskSpec) -> Result<Task, TaskError> {
        let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        // The model's own refusal of a number, as the file's: one line naming it.
        let refused = |e: String| {
            TaskError::File(TaskFileError {
                file: spec.source.clone(),
                field: "model".into(),
                message: e,
            })
        };
        let (model, task_link, lift) = match &spec.model {
            ModelSection::Ball(n) => {
                let defaults = crate::model::BallParams::default();
                let ball = crate::model::Ball::new(crate::model::BallParams {
                    radius: n.radius,
                    mass: n.mass,
                    contact: crate::model::contact::SoftContact {
                        friction: n.friction,
                        ..defaults.contact
                    },
                    turn_effort: n.turn_effort,
                    spin_effort: n.spin_effort,
                    law: crate::model::ContactLaw::Rigid {
                        time_step: spec.horizon.h,
                    },
                    ..defaults
                })
                .map_err(|e| refused(e.to_string()))?;
                // The file's height is above the rest height.
                let z = ball.rest_height();
                (TaskModel::Ball(ball), "ball", [0.0, 0.0, z])
            }
            ModelSection::Swimmer(n) => (
                TaskModel::Swimmer(
                    crate::model::Swimmer::new(*n).map_err(|e| refused(e.to_string()))?,
                ),
                "swimmer",
                [0.0; 3],
            ),
        };
        debug_assert_eq!(model.joint_names(), spec.coordinates.as_slice());
        let mut init_range = spec.ranges.clone();
        for (r, l) in init_range.iter_mut().zip(lift) {
            *r = (r.0 + l, r.1 + l);
        }
        let (min, max) = spec.targets;
        let mut task = Task::nlink_settings(spec.name.clone(), model, task_link);
        task.init_range = init_range;
        task.targets = TargetSpec::Box {
            frame: "world".into(),
            rot: identity,
            pos: [0.0; 3],
            min: std::array::from_fn(|k| min[k] + lift[k]),
            max: std::array::from_fn(|k| max[k] + lift[k]),
        };
        task.file_hash = Some(spec.hash.clone());
        task.set_sections(
            &spec.cost,
            &spec.horizon,
            spec.target_motion,
            &spec.network,
            spec.training,
        );
        // The features against the model's chain (the task point and the joint frames
        // `task_error_in` needs: the ball's chain is its centre and heading, the swimmer has
        // none), here rather than when a trained network is packed.
        crate::policy::try_feature_map(&task).map_err(|message| {
            TaskError::File(TaskFileError {
                file: spec.source.clone(),
                field: "network.features".into(),
                message,
            })
        })?;
        Ok(task)
    }

    /// The task a checked task file describes (locked joints become fixed joints of the chain).
    pub fn from_spec(spec: &TaskSpec) -> Result<Task, TaskError> {
        let model = chain_from_description(&spec.robot, &spec.task_link, spec.task_offset)?;
        debug_assert_eq!(model.joint_names(), spec.joints.as_slice());
        let mut task = Task::nlink_settings(spec.name.clone(), model.into(), &spec.task_link);
        task.locked = spec.robot.locked();
        task.file_hash = Some(spec.hash.clone());
        task.set_from_spec(spec);
        Ok(task)
    }

    /// A task on `model` with the built-in N-link arm's cost, horizon, inputs and training, and
    /// no trial ranges yet.
    fn nlink_settings(name: String, model: TaskModel, task_link: &str) -> Task {
        Task {
            name,
            model,
            weights: CostWeights {
                task: 1.0,
                effort: 1e-3,
                velocity: 3e-3,
                limit: 0.0,
                effort_reference: EffortReference::Gravity,
                terminal: 0.0,
                terminal_velocity: 0.0,
                position_limit: msgs::task_file::DEFAULT_POSITION_LIMIT_WEIGHT,
                posture: 0.0,
                drag: 0.0,
                task_term: TaskTerm::Position,
            },
            h: H,
            horizon: T,
            init_range: Vec::new(),
            task_link: task_link.to_string(),
            targets: TargetSpec::Reachable,
            target_motion: TargetMotionSection::default(),
            locked: BTreeMap::new(),
            file_hash: None,
            hidden: vec![10, 10],
            features: default_features(),
            training: TrainingSection::default(),
            max_failed_fraction: crate::train::MAX_FAILED_FRACTION,
            gravity_compensation: false,
            trajectory_cache: None,
        }
    }

    /// The cost, horizon, trial distributions, inputs and training of a task file.
    fn set_from_spec(&mut self, spec: &TaskSpec) {
        self.init_range = spec.ranges.clone();
        self.targets = spec.targets.clone();
        self.set_sections(
            &spec.cost,
            &spec.horizon,
            spec.target_motion,
            &spec.network,
            spec.training,
        );
    }

    /// The sections every task file has: cost, horizon, target motion, network, training.
    fn set_sections(
        &mut self,
        c: &CostSection,
        horizon: &HorizonSection,
        target_motion: TargetMotionSection,
        network: &NetworkSection,
        training: TrainingSection,
    ) {
        self.weights = CostWeights {
            task: c.task,
            effort: c.effort,
            velocity: c.velocity,
            limit: c.limit,
            effort_reference: c.effort_reference,
            terminal: c.terminal,
            terminal_velocity: c.terminal_velocity,
            position_limit: c.position_limit,
            posture: c.posture,
            drag: c.drag,
            task_term: c.task_term,
        };
        self.h = horizon.h;
        self.horizon = horizon.steps;
        self.target_motion = target_motion;
        self.hidden = network.hidden.clone();
        self.features = network.features.clone();
        self.training = training;
        self.max_failed_fraction = training
            .max_failed_fraction
            .unwrap_or(crate::train::MAX_FAILED_FRACTION);
        self.gravity_compensation = network.gravity_compensation;
    }

    /// The trajectory problem of one trial: this task's model, weights, time step and horizon.
    pub fn problem(&self, trial: &Trial) -> Problem<'_, TaskModel> {
        let mut p = Problem::for_trial(&self.model, trial, self.weights, self.h, self.horizon);
        if self.weights.posture > 0.0 {
            p.posture = Some(self.posture_reference());
        }
        p
    }

    /// The pose the posture term pulls towards: the middle of each joint's trial range.
    pub fn posture_reference(&self) -> Vec<f64> {
        self.init_range
            .iter()
            .map(|(lo, hi)| 0.5 * (lo + hi))
            .collect()
    }

    /// The link the task point is attached to.
    pub fn task_link(&self) -> &str {
        &self.task_link
    }

    /// `count` trials drawn from the task's distributions; the same seed gives the same trials.
    pub fn sample_trials(&self, seed: u64, count: usize) -> Vec<Trial> {
        self.sample_trials_in(&self.init_range, seed, count)
    }

    /// Where a policy of this task gets its target on the robot: a position target as a
    /// `PointStamped` on `target`, a velocity target (the swimmer's, [`TaskTerm::Velocity`]) as
    /// the linear part of a `TwistStamped` on `target_velocity`. Written into the policy file.
    pub fn task_input(&self) -> msgs::policy::TaskInput {
        match self.weights.task_term {
            TaskTerm::Position => msgs::policy::TaskInput::default(),
            TaskTerm::Velocity => msgs::policy::TaskInput::target_velocity(),
        }
    }

    /// `count` training trials: as [`Task::sample_trials`], with the pose ranges of
    /// [`Task::training_ranges`]. The same as the test trials where the task has no
    /// `training.widen_ranges`.
    pub fn sample_training_trials(&self, seed: u64, count: usize) -> Vec<Trial> {
        self.sample_trials_in(&self.training_ranges(), seed, count)
    }

    /// The pose ranges of the training trials: each trial range widened on both sides by
    /// `training.widen_ranges` times its width, clipped to the joint's position limits (never
    /// narrower than the range itself, should a range pass its limits).
    pub fn training_ranges(&self) -> Vec<(f64, f64)> {
        let m = self.training.widen_ranges;
        if m == 0.0 {
            return self.init_range.clone();
        }
        let limits = self.model.position_limits();
        self.init_range
            .iter()
            .zip(limits)
            .map(|(&(lo, hi), &(a, b))| {
                let w = m * (hi - lo);
                ((lo - w).max(a).min(lo), (hi + w).min(b).max(hi))
            })
            .collect()
    }

    fn sample_trials_in(&self, ranges: &[(f64, f64)], seed: u64, count: usize) -> Vec<Trial> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..count)
            .map(|_| {
                let q0 = Self::sample_pose(ranges, &mut rng);
                let target = self.sample_target(ranges, &mut rng);
                // Drawn only for a task whose targets move, so that a still task's trials are
                // the same numbers as before the option existed.
                let m = &self.target_motion;
                let target_velocity = if m.speed > 0.0 && rng.random_bool(m.fraction) {
                    // Towards a second target, drawn like the first, covering a uniform share
                    // of the way in the horizon and no faster than the task's speed: the
                    // target stays between two points of the target distribution.
                    let towards = self.sample_target(ranges, &mut rng);
                    let share = rng.random_range(0.0..=1.0);
                    let time = self.horizon as f64 * self.h;
                    let v: [f64; 3] =
                        std::array::from_fn(|k| share * (towards[k] - target[k]) / time);
                    let speed = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                    if speed > m.speed {
                        v.map(|x| x * m.speed / speed)
                    } else {
                        v
                    }
                } else {
                    [0.0; 3]
                };
                Trial {
                    v0: vec![0.0; q0.len()],
                    q0,
                    target,
                    target_velocity,
                }
            })
            .collect()
    }

    /// One target from the task's target distribution.
    fn sample_target(&self, ranges: &[(f64, f64)], rng: &mut ChaCha8Rng) -> [f64; 3] {
        match &self.targets {
            TargetSpec::Reachable => {
                let qt = Self::sample_pose(ranges, rng);
                self.model.task_point(&qt)
            }
            TargetSpec::Box {
                rot, pos, min, max, ..
            } => {
                let local: [f64; 3] = std::array::from_fn(|k| rng.random_range(min[k]..=max[k]));
                std::array::from_fn(|r| pos[r] + (0..3).map(|k| rot[r][k] * local[k]).sum::<f64>())
            }
        }
    }

    fn sample_pose(ranges: &[(f64, f64)], rng: &mut ChaCha8Rng) -> Vec<f64> {
        ranges
            .iter()
            .map(|&(lo, hi)| rng.random_range(lo..=hi))
            .collect()
    }
}

impl TaskKind {
    /// `arm`, or `nlink` with its size: `nlink5`.
    pub fn name(&self) -> String {
        match self {
            TaskKind::Arm => "arm".into(),
            TaskKind::Nlink { links } => format!("nlink{links}"),
            TaskKind::Ball => "ball".into(),
            TaskKind::Swimmer => "swimmer".into(),
        }
    }
}

fn check_links(links: usize) -> Result<(), TaskError> {
    if links < 1 {
        Err(TaskError::NoLinks(links))
    } else if links > MAX_LINKS {
        Err(TaskError::TooManyLinks(links))
    } else {
        Ok(())
    }
}
