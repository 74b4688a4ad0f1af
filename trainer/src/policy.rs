//! From a trained network to the policy file of `msgs`: features, kinematics, normalization and
//! provenance.

use msgs::policy::{
    Activation, ChainJoint, FeatureMap, GravityBody, GravityModel, JointType, KinematicChain,
    Layer, Normalization, Policy, PolicyError, PolicyMeta, Provenance,
};

use crate::model::{Chain, JointKind, Model, TaskModel};
use crate::regression::Architecture;
use crate::task::{Task, Trial};

/// The serial chain from the base to the task point, in the file's form.
pub fn kinematic_chain(chain: &Chain) -> KinematicChain {
    let mut path = Vec::new();
    let mut body = chain.task_point.body;
    while let Some(b) = body {
        path.push(b);
        body = chain.bodies[b].parent;
    }
    path.reverse();
    KinematicChain {
        joints: path
            .iter()
            .map(|&b| {
                let body = &chain.bodies[b];
                ChainJoint {
                    joint: body.joint.clone(),
                    kind: joint_type(body.kind),
                    axis: body.axis,
                    translation: body.pos_tree,
                    rotation: body.rot_tree,
                }
            })
            .collect(),
        offset: chain.task_point.offset,
    }
}

/// A URDF chain's bodies under gravity, in the file's form: every body's joint, frame, mass
/// and centre of mass (locked and fixed links already merged into their bodies), so that
/// [`GravityModel::torques`] equals the chain's inverse dynamics at rest.
pub fn gravity_model(chain: &Chain) -> GravityModel {
    GravityModel {
        gravity: chain.gravity,
        bodies: chain
            .bodies
            .iter()
            .map(|b| GravityBody {
                joint: b.joint.clone(),
                kind: joint_type(b.kind),
                parent: b.parent,
                axis: b.axis,
                translation: b.pos_tree,
                rotation: b.rot_tree,
                mass: b.mass,
                com: b.com,
            })
            .collect(),
    }
}

fn joint_type(kind: JointKind) -> JointType {
    match kind {
        JointKind::Revolute => JointType::Revolute,
        JointKind::Prismatic => JointType::Prismatic,
    }
}

/// The gravity compensation of a task's policy: its chain's [`gravity_model`] when the task asks
/// for it (`network.gravity_compensation`), else none. Only a URDF chain has one.
pub fn task_gravity_model(task: &Task) -> anyhow::Result<Option<GravityModel>> {
    if !task.gravity_compensation {
        return Ok(None);
    }
    match &task.model {
        TaskModel::Chain(c) => Ok(Some(gravity_model(c))),
        _ => anyhow::bail!(
            "gravity compensation needs a URDF robot; task `{}` is the {}",
            task.name,
            task.model.name()
        ),
    }
}

/// The task point's chain of a task's model, in the file's form: a URDF chain's path to its
/// task link; the ball's centre behind its three prismatic coordinates and its heading; none
/// for the swimmer,
/// whose task point (the centre of mass) is no point of one body.
pub fn model_chain(model: &TaskModel) -> Option<KinematicChain> {
    match model {
        TaskModel::Chain(c) => Some(kinematic_chain(c)),
        TaskModel::Ball(b) => {
            let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
            // The heading last, about the vertical and at the centre: it does not move the task
            // point, but it gives the centre a frame that turns with the ball, in which the
            // network sees the goal (`task_error_in`).
            let joint = |k: usize, kind, axis| ChainJoint {
                joint: b.joint_names()[k].clone(),
                kind,
                axis,
                translation: [0.0; 3],
                rotation: identity,
            };
            let mut joints: Vec<ChainJoint> = (0..3)
                .map(|k| joint(k, JointType::Prismatic, identity[k]))
                .collect();
            joints.push(joint(3, JointType::Revolute, identity[2]));
            Some(KinematicChain {
                joints,
                offset: [0.0; 3],
            })
        }
        TaskModel::Swimmer(_) => None,
    }
}

/// The feature map of a task's policy.
pub fn feature_map(task: &Task) -> FeatureMap {
    try_feature_map(task).expect("the task's features are checked against its model")
}

/// [`feature_map`], or why the task's features do not fit its model's joints and chain.
pub fn try_feature_map(task: &Task) -> Result<FeatureMap, String> {
    let names = task.model.joint_names();
    FeatureMap::for_joints(names, task.features.clone(), model_chain(&task.model))
}

/// Packs a trained network into a validated policy.
pub fn build_policy(
    task: &Task,
    arch: &Architecture,
    params: &[f64],
    norm: Normalization,
    training: Provenance,
) -> Result<Policy, PolicyError> {
    let names = task.model.joint_names().to_vec();
    let commands = command_indices(task);
    let limits = task.model.effort_limits();
    let layers = (0..arch.layers())
        .map(|l| {
            let (fi, fo) = (arch.widths[l], arch.widths[l + 1]);
            let o = arch.offset(l);
            Layer {
                inputs: fi,
                outputs: fo,
                weight: params[o..o + fi * fo].to_vec(),
                bias: params[o + fi * fo..o + fi * fo + fo].to_vec(),
            }
        })
        .collect();
    let meta = PolicyMeta {
        task: task.name.clone(),
        robot: task.model.name().to_string(),
        joint_names: names.clone(),
        command_names: commands.iter().map(|&i| names[i].clone()).collect(),
        features: task.features.clone(),
        activation: Activation::Softplus,
        control_limits: commands.iter().map(|&i| limits[i]).collect(),
        period: task.h,
        chain: model_chain(&task.model),
        training,
        locked: task.locked.clone(),
        task_hash: task.file_hash.clone(),
        gravity_compensation: task_gravity_model(task)
            .map_err(|e| PolicyError::Invalid(e.to_string()))?,
        task_input: task.task_input(),
    };
    Policy::new(meta, layers, norm)
}

/// The coordinates a task's policy commands, in order: the actuated ones ([`Model::actuated`];
/// every joint of an arm, the ball's turn and spin, the swimmer's two joints). The regression
/// learns their controls and gains; the unactuated coordinates' generalized forces are physics
/// residuals, zero at an optimum, and no command.
pub fn command_indices(task: &Task) -> Vec<usize> {
    let actuated = task.model.actuated();
    (0..actuated.len()).filter(|&i| actuated[i]).collect()
}

/// A policy driving a task's model: its clamped commands written into the generalized forces of
/// every coordinate (zero on the unactuated ones), as [`crate::rollout`] takes them.
pub struct TaskController<'p> {
    ev: msgs::policy::Evaluator<&'p Policy>,
    index: Vec<usize>,
    cmd: Vec<f64>,
}

impl<'p> TaskController<'p> {
    /// The policy's commands matched to the task's coordinates by name: every command must be
    /// one of the task's actuated joints.
    pub fn new(task: &Task, policy: &'p Policy) -> anyhow::Result<Self> {
        let names = task.model.joint_names();
        let actuated = task.model.actuated();
        let index = policy
            .meta()
            .command_names
            .iter()
            .map(|c| match names.iter().position(|n| n == c) {
                Some(i) if actuated[i] => Ok(i),
                Some(_) => Err(anyhow::anyhow!(
                    "the policy commands `{c}`, which task `{}` does not actuate",
                    task.name
                )),
                None => Err(anyhow::anyhow!(
                    "the policy commands `{c}`, which is no joint of task `{}`",
                    task.name
                )),
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        Ok(TaskController {
            ev: policy.evaluator(),
            cmd: vec![0.0; index.len()],
            index,
        })
    }

    /// The clamped command at `(q, v)` for `target`, scattered into `u` (`dof` long).
    pub fn control(
        &mut self,
        q: &[f64],
        v: &[f64],
        target: &[f64; 3],
        u: &mut [f64],
    ) -> Result<(), msgs::policy::EvalError> {
        self.ev.control(q, v, target, &mut self.cmd)?;
        self.ev.clamp(&mut self.cmd);
        u.iter_mut().for_each(|x| *x = 0.0);
        for (&i, &c) in self.index.iter().zip(&self.cmd) {
            u[i] = c;
        }
        Ok(())
    }

    /// [`TaskController::control`] at step `step` of `trial`: for where its target is then, the
    /// policy told the target's velocity.
    pub fn control_at(
        &mut self,
        trial: &Trial,
        h: f64,
        step: usize,
        q: &[f64],
        v: &[f64],
        u: &mut [f64],
    ) -> Result<(), msgs::policy::EvalError> {
        let goal = trial.goal_at(h, step);
        self.ev.set_target_velocity(goal.velocity);
        self.control(q, v, &goal.position, u)
    }
}
