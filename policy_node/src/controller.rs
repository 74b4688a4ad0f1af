//! The controller core: latest state and target in, command out, with the safety rules of a real
//! controller. No network: the front ends feed it bytes and publish what it returns; tests drive
//! it directly.
//!
//! - **Inputs.** A joint state is matched to the policy's joints *by name*, in any order. It is
//!   refused (kept out, counted, the error returned for the front end to log) when it does not
//!   decode, when its arrays disagree in length, when a value the policy reads is not finite,
//!   when a joint the policy needs is missing, when a name repeats, or, unless extra joints are
//!   allowed, when it names a joint the policy does not know. A state naming more than
//!   [`MAX_STATE_JOINTS`] joints is refused before any matching. A state that does not supply
//!   every joint the policy reads is refused, whatever the last state was (an empty state never
//!   runs the policy on an invented pose). A state whose sequence number is older than the last
//!   accepted one is refused while that one is fresh (two publishers cannot interleave; a
//!   restarted source takes over once the old one has gone stale). With
//!   [`ControllerConfig::max_stamp_skew`], a state whose header stamp is further than that from
//!   this node's clock is refused too (a state queued or replayed from long ago). A target must
//!   be finite. A policy that reads the target's velocity gets it estimated from the targets'
//!   stamps ([`crate::target_velocity`]); a jump or a stalled target reads as a still one.
//! - **Watchdog.** Until a valid state and a target have arrived, and whenever the last valid
//!   state is older than the timeout, the command is the safe output (zero torque, or the last
//!   command held for at most [`ControllerConfig::hold_for`], then zero) and says why. Good input
//!   brings the policy back by itself.
//! - **Hot reload.** [`Controller::swap_policy`] validates a new policy against the commanded
//!   joints and replaces policy and evaluator together; the front end calls it between two
//!   control updates, so no update ever sees half of each.

use std::collections::HashSet;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use msgs::policy::TaskInput;
use msgs::policy::{Evaluator, Policy, PolicyError};
use msgs::wire::{self, Float64MultiArray, JointState, PointStamped, TargetMessage, Time};
use serde::Serialize;

use crate::target_velocity::TargetVelocity;

/// The most joint names a state may carry: a robot's joint state lists its joints, tens at most;
/// anything longer is refused before any name is compared.
pub const MAX_STATE_JOINTS: usize = 1024;

/// How long [`SafeOutput::Hold`] holds the last command by default before it turns to zero.
pub const DEFAULT_HOLD: Duration = Duration::from_millis(500);

/// The stale-state timeout for a policy's control period: 1.5 periods.
pub fn default_timeout(period: f64) -> Result<Duration, PolicyError> {
    Duration::try_from_secs_f64(1.5 * period)
        .map_err(|e| PolicyError::Invalid(format!("period {period} s: {e}")))
}

/// What the controller outputs when it cannot run the policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SafeOutput {
    /// Zero torque on every joint.
    Zero,
    /// The last command the policy produced (zero before the first), for at most
    /// [`ControllerConfig::hold_for`] after the state went stale, then zero.
    Hold,
}

/// Controller settings.
#[derive(Debug, Clone)]
pub struct ControllerConfig {
    /// A state older than this is stale. `None`: 1.5 control periods of the policy.
    pub timeout: Option<Duration>,
    pub safe_output: SafeOutput,
    /// Accept states that also name joints the policy does not use.
    pub allow_extra_joints: bool,
    /// The joint order of the published command (a forward command controller's `joints`
    /// parameter); `None`: the policy's command order.
    pub command_order: Option<Vec<String>>,
    /// How long [`SafeOutput::Hold`] holds the last command before commanding zero.
    pub hold_for: Duration,
    /// Refuse a state whose header stamp differs from this node's clock (`SystemTime`) by more
    /// than this. `None` (the default): stamps are not read (sim_node stamps simulated time, and
    /// many publishers leave them zero); set it only when the publisher stamps with a clock
    /// synchronized to this one.
    pub max_stamp_skew: Option<Duration>,
    /// The robot's torque interface adds the holding torque `g(q)` itself (a Franka's does):
    /// the commands leave out the policy file's `gravity_compensation`. A policy without that
    /// model is refused, at start and on reload: its network output carries the holding torque
    /// it learned, and the robot would add it a second time.
    pub robot_compensates_gravity: bool,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            timeout: None,
            safe_output: SafeOutput::Zero,
            allow_extra_joints: false,
            command_order: None,
            hold_for: DEFAULT_HOLD,
            max_stamp_skew: None,
            robot_compensates_gravity: false,
        }
    }
}

/// The refusal of a policy without a gravity model on a robot that compensates gravity itself.
fn check_gravity_pairing(policy: &Policy, config: &ControllerConfig) -> Result<(), PolicyError> {
    if config.robot_compensates_gravity && policy.meta().gravity_compensation.is_none() {
        return Err(PolicyError::WrongRobot(
            "the robot compensates gravity itself, but this policy has no gravity_compensation \
             model: its commands include the holding torque it learned, which the robot would \
             add again (train it with network.gravity_compensation = true, or run without \
             --robot-compensates-gravity)"
                .into(),
        ));
    }
    Ok(())
}

/// The evaluator of `policy` under `config`.
fn evaluator(policy: Policy, config: &ControllerConfig) -> Evaluator<Arc<Policy>> {
    let mut eval = Evaluator::new(Arc::new(policy));
    eval.leave_out_gravity(config.robot_compensates_gravity);
    eval
}

/// How far (rad or m) a published position of a joint the policy assumes locked may be from
/// the locked position.
pub const LOCKED_TOLERANCE: f64 = 1e-3;

/// Why an input was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    #[error("undecodable {what}: {error}")]
    Decode {
        what: &'static str,
        error: wire::WireError,
    },
    #[error("joint state has {names} names but {positions} positions and {velocities} velocities")]
    Lengths {
        names: usize,
        positions: usize,
        velocities: usize,
    },
    #[error("joint state lacks joint {0:?} that the policy reads")]
    MissingJoint(String),
    #[error("joint state names joint {0:?}, which the policy does not know")]
    UnknownJoint(String),
    #[error("joint state names joint {0:?} twice")]
    DuplicateJoint(String),
    #[error("joint state puts locked joint {joint:?} at {published}, but the policy was trained with it locked at {assumed} (tolerance {LOCKED_TOLERANCE}): a different robot set-up")]
    LockedJoint {
        joint: String,
        published: f64,
        assumed: f64,
    },
    #[error("joint state names {0} joints (at most {MAX_STATE_JOINTS} are read)")]
    TooManyJoints(usize),
    #[error("joint state {seq} is older than the last accepted one, {last}, which is still fresh (a second publisher, or reordering)")]
    OutOfOrder { seq: u64, last: u64 },
    #[error("joint state from a second publisher while the first one's states are fresh")]
    ForeignSource,
    #[error("joint state payload of {0} bytes is larger than any joint state the node reads")]
    TooLarge(usize),
    #[error("a {got} target for a policy that takes its target as {want}")]
    TargetMessage {
        got: TargetMessage,
        want: TargetMessage,
    },
    #[error("{what} of joint {joint:?} is {value} (not finite)")]
    NonFinite {
        what: &'static str,
        joint: String,
        value: f64,
    },
    #[error("joint state stamped {skew:?} {} this node's clock (at most {max:?} allowed)", if *.ahead { "ahead of" } else { "behind" })]
    Stamp {
        skew: Duration,
        ahead: bool,
        max: Duration,
    },
    #[error("target coordinate {axis} is {value} (not finite)")]
    NonFiniteTarget { axis: char, value: f64 },
}

/// Why the safe output is being commanded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SafeReason {
    /// No valid joint state yet.
    NoState,
    /// The last valid state is older than the timeout.
    StaleState,
    /// No valid target yet.
    NoTarget,
    /// The network produced a non-finite command (cannot happen with a validated policy on
    /// finite inputs; kept as a last line of defence).
    EvaluationFailed,
}

/// One command, ready to publish.
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    /// In the published joint order.
    pub data: Vec<f64>,
    /// Set when this is the safe output.
    pub safe: Option<SafeReason>,
    /// Sequence number of the state it was computed from, when the front end supplied one.
    pub answers: Option<u64>,
    /// The how-manieth command this controller computed (from 1): a front end publishing from
    /// several tasks drops a command older than one already sent.
    pub number: u64,
}

/// Counters of everything the controller has seen.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Counters {
    pub states: u64,
    pub targets: u64,
    pub bad_states: u64,
    pub bad_targets: u64,
    pub undecodable: u64,
    pub wrong_lengths: u64,
    pub missing_joints: u64,
    pub unknown_joints: u64,
    pub duplicate_joints: u64,
    pub too_many_joints: u64,
    pub out_of_order: u64,
    pub too_large: u64,
    pub foreign_states: u64,
    pub non_finite: u64,
    /// States refused by [`ControllerConfig::max_stamp_skew`].
    pub bad_stamps: u64,
    pub commands: u64,
    pub safe_commands: u64,
    pub reloads: u64,
    pub refused_reloads: u64,
    /// Commands computed but not published because their state had gone stale by the time
    /// they would have gone out (the front end counts these).
    pub late_dropped: u64,
}

/// Why a new policy was refused by [`Controller::swap_policy`].
#[derive(Debug, thiserror::Error)]
pub enum ReloadError {
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error("new policy commands joints {new:?}, the running one {old:?}: the robot's controller cannot change")]
    Commands { old: Vec<String>, new: Vec<String> },
    #[error("new policy takes its target as {new_message} on `{new_topic}`, the running one as {old_message} on `{old_topic}`: the node's subscription cannot change (restart it)")]
    TaskInput {
        old_topic: String,
        old_message: TargetMessage,
        new_topic: String,
        new_message: TargetMessage,
    },
}

/// The controller.
pub struct Controller {
    eval: Evaluator<Arc<Policy>>,
    config: ControllerConfig,
    timeout: Duration,
    /// For each published command slot, the policy output it takes.
    out_index: Vec<usize>,
    command_names: Vec<String>,
    /// The last state's name list and, for each policy joint, its index there; `mapped` says
    /// whether `index` belongs to `names` and the running policy (false at start and after a
    /// swap, so the first state is always matched and checked).
    names: Vec<String>,
    mapped: bool,
    index: Vec<usize>,
    q: Vec<f64>,
    v: Vec<f64>,
    state_at: Option<Instant>,
    state_seq: Option<u64>,
    /// The last valid state's positions and velocities in its own order (`names`), kept in
    /// reused buffers so a policy swap can re-read it without a copy of every message.
    raw_q: Vec<f64>,
    raw_v: Vec<f64>,
    target: Option<[f64; 3]>,
    target_velocity: TargetVelocity,
    u: Vec<f64>,
    last: Vec<f64>,
    safe: Option<SafeReason>,
    /// When the current run of safe outputs began (bounds [`SafeOutput::Hold`]).
    safe_since: Option<Instant>,
    counters: Counters,
}

fn output_order(policy: &Policy, order: Option<&[String]>) -> Result<Vec<usize>, PolicyError> {
    let names = &policy.meta().command_names;
    let Some(order) = order else {
        return Ok((0..names.len()).collect());
    };
    let mut sorted_a = names.clone();
    let mut sorted_b = order.to_vec();
    sorted_a.sort();
    sorted_b.sort();
    if sorted_a != sorted_b {
        return Err(PolicyError::WrongRobot(format!(
            "command joints {order:?} are not the policy's commanded joints {names:?}"
        )));
    }
    Ok(order
        .iter()
        .map(|n| names.iter().position(|m| m == n).expect("same set"))
        .collect())
}

impl Controller {
    /// A controller running `policy`. Fails when `config.command_order` is not a permutation of
    /// the policy's commanded joints.
    pub fn new(policy: Policy, config: ControllerConfig) -> Result<Controller, PolicyError> {
        check_gravity_pairing(&policy, &config)?;
        let out_index = output_order(&policy, config.command_order.as_deref())?;
        let timeout = match config.timeout {
            Some(t) => t,
            None => default_timeout(policy.meta().period)?,
        };
        let n = policy.joints();
        let m = policy.outputs();
        let command_names = out_index
            .iter()
            .map(|&i| policy.meta().command_names[i].clone())
            .collect();
        Ok(Controller {
            eval: evaluator(policy, &config),
            config,
            timeout,
            out_index,
            command_names,
            names: Vec::new(),
            mapped: false,
            index: Vec::new(),
            q: vec![0.0; n],
            v: vec![0.0; n],
            state_at: None,
            state_seq: None,
            raw_q: Vec::new(),
            raw_v: Vec::new(),
            target: None,
            target_velocity: TargetVelocity::default(),
            u: vec![0.0; m],
            last: vec![0.0; m],
            safe: Some(SafeReason::NoState),
            safe_since: None,
            counters: Counters::default(),
        })
    }

    pub fn policy(&self) -> &Policy {
        self.eval.policy()
    }

    /// The published joint order.
    pub fn command_names(&self) -> &[String] {
        &self.command_names
    }

    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Why the last command was the safe output, if it was.
    pub fn safe_reason(&self) -> Option<SafeReason> {
        self.safe
    }

    /// Takes a serialized `JointState` received at `now`, with the sender's sequence number if
    /// it sent one.
    pub fn on_state_bytes(
        &mut self,
        payload: &[u8],
        now: Instant,
        seq: Option<u64>,
    ) -> Result<(), InputError> {
        match wire::decode::<JointState>(payload) {
            Ok(msg) => self.on_state(&msg, now, seq),
            Err(error) => {
                self.refuse_undecodable_state();
                Err(InputError::Decode {
                    what: "joint state",
                    error,
                })
            }
        }
    }

    /// Counts a joint state whose payload a transport could not decode (the ROS 2 front end
    /// receives decoded messages or the decoder's error, never bytes).
    pub fn refuse_undecodable_state(&mut self) {
        self.counters.bad_states += 1;
        self.counters.undecodable += 1;
    }

    /// Counts an undecodable target payload.
    pub fn refuse_undecodable_target(&mut self) {
        self.counters.bad_targets += 1;
        self.counters.undecodable += 1;
    }

    /// Counts a joint state payload refused by its size before decoding (the front ends check
    /// the length before they copy or decode anything).
    pub fn refuse_oversized_state(&mut self, bytes: usize) -> InputError {
        self.counters.bad_states += 1;
        self.counters.too_large += 1;
        InputError::TooLarge(bytes)
    }

    /// Refuses a state from a second publisher while the first one's are fresh (a front end
    /// that can tell publishers apart pins the states to one); a state that is bad anyway is
    /// refused and counted for what is wrong with it.
    pub fn on_foreign_state(&mut self, msg: &JointState) -> InputError {
        let e = match self.validate(msg) {
            Ok(()) => InputError::ForeignSource,
            Err(e) => e,
        };
        self.count_refusal(e)
    }

    /// Takes a joint state received at `now`.
    pub fn on_state(
        &mut self,
        msg: &JointState,
        now: Instant,
        seq: Option<u64>,
    ) -> Result<(), InputError> {
        let result = self
            .validate(msg)
            .and_then(|()| self.check_order(seq, now))
            .and_then(|()| self.check_stamp(&msg.header.stamp, SystemTime::now()));
        match result {
            Ok(()) => {
                self.copy_state(msg);
                self.counters.states += 1;
                self.state_at = Some(now);
                self.state_seq = seq;
                self.raw_q.clear();
                self.raw_q.extend_from_slice(&msg.position);
                self.raw_v.clear();
                self.raw_v.extend_from_slice(&msg.velocity);
                Ok(())
            }
            Err(e) => Err(self.count_refusal(e)),
        }
    }

    fn count_refusal(&mut self, e: InputError) -> InputError {
        self.counters.bad_states += 1;
        let c = &mut self.counters;
        match &e {
            InputError::Lengths { .. } => c.wrong_lengths += 1,
            InputError::MissingJoint(_) => c.missing_joints += 1,
            InputError::UnknownJoint(_) => c.unknown_joints += 1,
            InputError::DuplicateJoint(_) => c.duplicate_joints += 1,
            InputError::TooManyJoints(_) => c.too_many_joints += 1,
            InputError::OutOfOrder { .. } => c.out_of_order += 1,
            InputError::ForeignSource => c.foreign_states += 1,
            InputError::NonFinite { .. } => c.non_finite += 1,
            InputError::Stamp { .. } => c.bad_stamps += 1,
            _ => {}
        }
        e
    }

    /// Refuses a sequence number older than the last accepted state's while that state is fresh
    /// (a repeat of the same number is a republished state and is taken).
    fn check_order(&self, seq: Option<u64>, now: Instant) -> Result<(), InputError> {
        if let (Some(seq), Some(last), Some(at)) = (seq, self.state_seq, self.state_at) {
            if seq < last && now.saturating_duration_since(at) <= self.timeout {
                return Err(InputError::OutOfOrder { seq, last });
            }
        }
        Ok(())
    }

    /// With [`ControllerConfig::max_stamp_skew`], refuses a stamp further than that from
    /// `wall` (this node's clock when the state arrived), either way.
    pub fn check_stamp(&self, stamp: &Time, wall: SystemTime) -> Result<(), InputError> {
        let Some(max) = self.config.max_stamp_skew else {
            return Ok(());
        };
        // A negative stamp (before 1970) is as far behind as the epoch, at least.
        let stamped = SystemTime::UNIX_EPOCH
            + Duration::new(
                u64::try_from(stamp.sec).unwrap_or(0),
                stamp.nanosec.min(999_999_999),
            );
        let (skew, ahead) = match stamped.duration_since(wall) {
            Ok(d) => (d, true),
            Err(e) => (e.duration(), false),
        };
        if skew > max {
            return Err(InputError::Stamp { skew, ahead, max });
        }
        Ok(())
    }

    /// Checks a state and copies it into `q`, `v`; on error nothing changes.
    fn read_state(&mut self, msg: &JointState) -> Result<(), InputError> {
        self.validate(msg)?;
        self.copy_state(msg);
        Ok(())
    }

    /// Copies a validated state's positions and velocities into `q`, `v` in policy order.
    fn copy_state(&mut self, msg: &JointState) {
        for (j, &i) in self.index.iter().enumerate() {
            self.q[j] = msg.position[i];
            self.v[j] = msg.velocity[i];
        }
    }

    /// Checks a state against the running policy (matching its names if they changed).
    fn validate(&mut self, msg: &JointState) -> Result<(), InputError> {
        let k = msg.name.len();
        if k > MAX_STATE_JOINTS {
            return Err(InputError::TooManyJoints(k));
        }
        if msg.position.len() != k || msg.velocity.len() != k {
            return Err(InputError::Lengths {
                names: k,
                positions: msg.position.len(),
                velocities: msg.velocity.len(),
            });
        }
        if !self.mapped || msg.name != self.names {
            self.remap(&msg.name)?;
        }
        let joints = &self.policy().meta().joint_names;
        for (j, &i) in self.index.iter().enumerate() {
            for (what, value) in [("position", msg.position[i]), ("velocity", msg.velocity[i])] {
                if !value.is_finite() {
                    return Err(InputError::NonFinite {
                        what,
                        joint: joints[j].clone(),
                        value,
                    });
                }
            }
        }
        // A robot that publishes a joint the policy assumes locked must have it there.
        for (joint, &assumed) in &self.policy().meta().locked {
            if let Some(i) = msg.name.iter().position(|n| n == joint) {
                let published = msg.position[i];
                let off = (published - assumed).abs();
                if off.is_nan() || off > LOCKED_TOLERANCE {
                    return Err(InputError::LockedJoint {
                        joint: joint.clone(),
                        published,
                        assumed,
                    });
                }
            }
        }
        Ok(())
    }

    /// Rebuilds the name → index map for a new name list (the list usually never changes, so
    /// this runs once).
    fn remap(&mut self, names: &[String]) -> Result<(), InputError> {
        self.mapped = false;
        let mut seen = HashSet::with_capacity(names.len());
        for n in names {
            if !seen.insert(n.as_str()) {
                return Err(InputError::DuplicateJoint(n.clone()));
            }
        }
        let joints = &self.eval.policy().meta().joint_names;
        let mut index = Vec::with_capacity(joints.len());
        for j in joints {
            match names.iter().position(|n| n == j) {
                Some(i) => index.push(i),
                None => return Err(InputError::MissingJoint(j.clone())),
            }
        }
        if !self.config.allow_extra_joints {
            let locked = self.eval.policy().meta().locked.keys();
            let known: HashSet<&str> = joints.iter().chain(locked).map(String::as_str).collect();
            if let Some(extra) = names.iter().find(|n| !known.contains(n.as_str())) {
                return Err(InputError::UnknownJoint(extra.clone()));
            }
        }
        self.index = index;
        self.names.clear();
        self.names.extend_from_slice(names);
        self.mapped = true;
        Ok(())
    }

    /// The topic and message the running policy takes its target from (fixed for the node's
    /// life: a reload that changes it is refused).
    pub fn task_input(&self) -> &TaskInput {
        &self.policy().meta().task_input
    }

    /// Takes a serialized target, of the message the policy declares ([`Controller::task_input`]:
    /// a `PointStamped`'s point or a `TwistStamped`'s linear velocity).
    pub fn on_target_bytes(&mut self, payload: &[u8]) -> Result<(), InputError> {
        match self.task_input().message.decode(payload) {
            Ok((p, stamp)) => self.on_target_value(p, stamp, Instant::now()),
            Err(error) => {
                self.refuse_undecodable_target();
                Err(InputError::Decode {
                    what: "target",
                    error,
                })
            }
        }
    }

    /// Takes a decoded target that arrived at `now`: its point, and its stamp for the target's
    /// velocity. A policy whose target is not a `PointStamped` refuses it (counted as a bad
    /// target).
    pub fn on_target_msg(&mut self, msg: &PointStamped, now: Instant) -> Result<(), InputError> {
        let want = self.task_input().message;
        if want != TargetMessage::PointStamped {
            self.counters.bad_targets += 1;
            return Err(InputError::TargetMessage {
                got: TargetMessage::PointStamped,
                want,
            });
        }
        let (p, stamp) = msg.target_value();
        self.on_target_value(p, stamp, now)
    }

    /// Takes a target point without a stamp (its velocity reads as zero).
    pub fn on_target(&mut self, p: [f64; 3]) -> Result<(), InputError> {
        self.on_target_value(p, 0.0, Instant::now())
    }

    /// Takes the three numbers of a decoded target (the point, or the linear velocity of a
    /// velocity target) and its stamp (s), arrived at `now`.
    pub fn on_target_value(
        &mut self,
        p: [f64; 3],
        stamp: f64,
        now: Instant,
    ) -> Result<(), InputError> {
        if let Some(i) = p.iter().position(|x| !x.is_finite()) {
            self.counters.bad_targets += 1;
            self.counters.non_finite += 1;
            return Err(InputError::NonFiniteTarget {
                axis: ['x', 'y', 'z'][i],
                value: p[i],
            });
        }
        self.counters.targets += 1;
        self.target = Some(p);
        self.target_velocity.update(p, stamp, now);
        Ok(())
    }

    /// When the last valid state goes stale (it is fresh up to and including this instant).
    pub fn stale_at(&self) -> Option<Instant> {
        self.state_at.map(|t| t + self.timeout)
    }

    /// Whether the policy can run at `now`, and if not why.
    pub fn check(&self, now: Instant) -> Option<SafeReason> {
        match (self.state_at, self.target) {
            (None, _) => Some(SafeReason::NoState),
            (Some(t), _) if now.saturating_duration_since(t) > self.timeout => {
                Some(SafeReason::StaleState)
            }
            (_, None) => Some(SafeReason::NoTarget),
            _ => None,
        }
    }

    /// The command for `now`: the policy's output on the latest state and target, clamped to the
    /// control limits, or the safe output.
    pub fn command(&mut self, now: Instant) -> Command {
        let mut reason = self.check(now);
        if reason.is_none() {
            let target = self.target.expect("checked");
            // Read only by a policy with the `target_velocity` feature.
            self.eval.set_target_velocity(self.target_velocity.at(now));
            let ok = self
                .eval
                .control(&self.q, &self.v, &target, &mut self.u)
                .is_ok()
                && self.u.iter().all(|x| x.is_finite());
            if ok {
                self.eval.clamp(&mut self.u);
                self.last.copy_from_slice(&self.u);
            } else {
                reason = Some(SafeReason::EvaluationFailed);
            }
        }
        let since = match reason {
            None => None,
            Some(r) => {
                // A stale state went unsafe when it passed the timeout, even if no command
                // was asked for in between.
                let began = match (r, self.state_at) {
                    (SafeReason::StaleState, Some(t)) => t + self.timeout,
                    _ => now,
                };
                Some(self.safe_since.map_or(began, |s| s.min(began)))
            }
        };
        self.safe_since = since;
        let hold = since.is_some_and(|s| now.saturating_duration_since(s) <= self.config.hold_for);
        let source = match (reason, self.config.safe_output) {
            (None, _) => Some(&self.u),
            (Some(_), SafeOutput::Hold) if hold => Some(&self.last),
            (Some(_), _) => None,
        };
        let data = match source {
            Some(u) => self.out_index.iter().map(|&i| u[i]).collect(),
            None => vec![0.0; self.out_index.len()],
        };
        self.safe = reason;
        self.counters.commands += 1;
        self.counters.safe_commands += reason.is_some() as u64;
        Command {
            data,
            safe: reason,
            answers: self.state_seq,
            number: self.counters.commands,
        }
    }

    /// The command as a `Float64MultiArray` (the dimension labelled `joints`).
    pub fn message(command: &Command) -> Float64MultiArray {
        Float64MultiArray::vector("joints", command.data.clone())
    }

    /// Replaces the running policy with `policy`, which must command the same joints; the state
    /// mapping is rebuilt on the next state. On error the running policy is untouched.
    pub fn swap_policy(&mut self, policy: Policy) -> Result<(), ReloadError> {
        let result = self.try_swap(policy);
        match &result {
            Ok(()) => self.counters.reloads += 1,
            Err(_) => self.counters.refused_reloads += 1,
        }
        result
    }

    /// Counts a replacement refused before it reached [`Controller::swap_policy`] (the file
    /// did not read or validate).
    pub fn refuse_reload(&mut self) {
        self.counters.refused_reloads += 1;
    }

    fn try_swap(&mut self, policy: Policy) -> Result<(), ReloadError> {
        let mut old = self.policy().meta().command_names.clone();
        let mut new = policy.meta().command_names.clone();
        old.sort();
        new.sort();
        if old != new {
            return Err(ReloadError::Commands { old, new });
        }
        let (was, is) = (self.task_input(), &policy.meta().task_input);
        if was != is {
            return Err(ReloadError::TaskInput {
                old_topic: was.topic.clone(),
                old_message: was.message,
                new_topic: is.topic.clone(),
                new_message: is.message,
            });
        }
        check_gravity_pairing(&policy, &self.config)?;
        let out_index = output_order(&policy, Some(&self.command_names))?;
        let n = policy.joints();
        let m = policy.outputs();
        // The held command keeps its meaning: same joints, in the new policy's output order.
        let old_names = self.policy().meta().command_names.clone();
        let last: Vec<f64> = policy
            .meta()
            .command_names
            .iter()
            .map(|name| {
                let i = old_names.iter().position(|o| o == name).expect("same set");
                self.last[i]
            })
            .collect();
        let timeout = match self.config.timeout {
            Some(t) => t,
            None => default_timeout(policy.meta().period)?,
        };
        self.timeout = timeout;
        self.eval = evaluator(policy, &self.config);
        self.out_index = out_index;
        let names = std::mem::take(&mut self.names);
        self.mapped = false;
        self.index.clear();
        self.q = vec![0.0; n];
        self.v = vec![0.0; n];
        self.u = vec![0.0; m];
        self.last = last;
        // Re-read the last state through the new policy's joint mapping, so the very next
        // command runs the new policy; if it does not fit, wait for a state that does.
        if self.state_at.is_some() {
            let msg = JointState {
                name: names,
                position: std::mem::take(&mut self.raw_q),
                velocity: std::mem::take(&mut self.raw_v),
                ..JointState::default()
            };
            if self.read_state(&msg).is_err() {
                self.state_at = None;
            }
            self.raw_q = msg.position;
            self.raw_v = msg.velocity;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
