//! From a trained network to the policy file of `msgs`: features, kinematics, normalization and
//! provenance.

use msgs::policy::{
    chain_indices, Activation, ChainJoint, FeatureMap, JointType, KinematicChain, Layer,
    Normalization, Policy, PolicyError, PolicyMeta, Provenance,
};

use crate::model::{Chain, JointKind, Model, TaskModel};
use crate::regression::Architecture;
use crate::task::Task;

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
                    kind: match body.kind {
                        JointKind::Revolute => JointType::Revolute,
                        JointKind::Prismatic => JointType::Prismatic,
                    },
                    axis: body.axis,
                    translation: body.pos_tree,
                    rotation: body.rot_tree,
                }
            })
            .collect(),
        offset: chain.task_point.offset,
    }
}

/// The task point's chain of a task's model, in the file's form: a URDF chain's path to its
/// task link; the ball's centre behind its three prismatic coordinates; none for the swimmer,
/// whose task point (the centre of mass) is no point of one body.
pub fn model_chain(model: &TaskModel) -> Option<KinematicChain> {
    match model {
        TaskModel::Chain(c) => Some(kinematic_chain(c)),
        TaskModel::Ball(b) => {
            let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
            Some(KinematicChain {
                joints: (0..3)
                    .map(|k| ChainJoint {
                        joint: b.joint_names()[k].clone(),
                        kind: JointType::Prismatic,
                        axis: identity[k],
                        translation: [0.0; 3],
                        rotation: identity,
                    })
                    .collect(),
                offset: [0.0; 3],
            })
        }
        TaskModel::Swimmer(_) => None,
    }
}

/// The feature map of a task's policy.
pub fn feature_map(task: &Task) -> FeatureMap {
    let names = task.model.joint_names();
    let chain = model_chain(&task.model);
    let index = chain_indices(names, &task.features, chain.as_ref())
        .expect("the task's features are checked against its model");
    FeatureMap::new(names.len(), task.features.clone(), chain, index)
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
        command_names: names,
        features: task.features.clone(),
        activation: Activation::Softplus,
        control_limits: task.model.effort_limits().to_vec(),
        period: task.h,
        chain: model_chain(&task.model),
        training,
        locked: task.locked.clone(),
        task_hash: task.file_hash.clone(),
    };
    Policy::new(meta, layers, norm)
}
