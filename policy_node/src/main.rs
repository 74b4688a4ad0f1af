//! `policy_node`: runs a trained policy file as a feedback controller over zenoh.
//! `policy_node --help` lists the options.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;

use policy_node::controller::{Controller, ControllerConfig, SafeOutput};
use policy_node::reload::PolicyWatcher;
use policy_node::zenoh_front::{self, Keys, RunOptions};
use transport::ros2::Ros2Args;
use transport::{ZenohArgs, DEFAULT_POLICY_ENDPOINT};

/// Runs a trained policy as a feedback controller: reads sensor_msgs/JointState on joint_states
/// and the target on the topic and message the policy file declares (geometry_msgs/PointStamped
/// on target for a reach, geometry_msgs/TwistStamped on target_velocity for a velocity target),
/// publishes std_msgs/Float64MultiArray torques on <controller>/commands (what a ros2_control
/// forward command controller takes).
///
/// By default it runs embedded zenoh in peer mode, listening on tcp/127.0.0.1:7447, with no
/// router and no discovery beyond loopback.
#[derive(Parser, Debug)]
#[command(version, about, long_about)]
struct Cli {
    /// The policy file (written by `trainer train`).
    #[arg(long, value_name = "FILE")]
    policy: PathBuf,
    /// Middleware: zenoh (embedded peer, the default) or ros2 (DDS via ros2-client; no ROS
    /// installation needed).
    #[arg(long, default_value = "zenoh", value_parser = ["zenoh", "ros2"])]
    transport: String,
    /// Controller name: commands go to <controller>/commands.
    #[arg(long, default_value = msgs::topics::DEFAULT_CONTROLLER)]
    controller: String,
    /// A state older than this many seconds is stale and the safe output is commanded
    /// (default: 1.5 control periods of the policy).
    #[arg(long, value_name = "SECONDS")]
    state_timeout: Option<f64>,
    /// The output when the policy cannot run (no state, stale state, no target). `hold` holds
    /// the last command for --hold-for seconds after the state went stale, then commands zero.
    #[arg(long, value_enum, default_value = "zero")]
    safe_output: SafeOutput,
    /// With --safe-output hold: how long the last command is held before zero, in seconds.
    #[arg(long, default_value_t = 0.5, value_name = "SECONDS")]
    hold_for: f64,
    /// Refuse a joint state whose header stamp is further than this many seconds from this
    /// machine's clock (a state queued or replayed from long ago). Off by default; use it only
    /// when the robot stamps its states with a clock synchronized to this one (sim_node stamps
    /// simulated time).
    #[arg(long, value_name = "SECONDS")]
    max_stamp_skew: Option<f64>,
    /// Accept joint states that also list joints the policy does not use.
    #[arg(long)]
    allow_extra_joints: bool,
    /// The robot's torque interface adds the holding torque itself (a Franka's does): leave
    /// the policy file's gravity compensation out of the commands. A policy without a gravity
    /// model is refused with this flag (its network output carries the holding torque, which
    /// the robot would add a second time).
    #[arg(long)]
    robot_compensates_gravity: bool,
    /// Joint order of the published command, comma-separated (the forward command
    /// controller's `joints`); default: the policy's order.
    #[arg(long, value_delimiter = ',', value_name = "JOINTS")]
    command_joints: Option<Vec<String>>,
    /// How often to check the policy file for changes, in seconds (0: never).
    #[arg(long, default_value_t = 0.5, value_name = "SECONDS")]
    watch: f64,
    /// Serve reload requests: a zenoh query on exactly policy_node/reload re-reads the policy
    /// file (at most once a second). Off by default: any peer that reaches the node could ask.
    #[arg(long)]
    reload_query: bool,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    #[command(flatten)]
    zenoh: ZenohArgs,
    #[command(flatten)]
    ros2: Ros2Args,
}

fn seconds(name: &str, v: f64) -> anyhow::Result<Duration> {
    if v.is_finite() && v > 0.0 {
        Ok(Duration::from_secs_f64(v))
    } else {
        anyhow::bail!("{name} must be a positive number of seconds, got {v}")
    }
}

async fn run(cli: Cli) -> anyhow::Result<()> {
    let mut watcher = PolicyWatcher::new(&cli.policy);
    let policy = watcher
        .load()
        .with_context(|| format!("loading {}", cli.policy.display()))?;
    let config = ControllerConfig {
        timeout: cli
            .state_timeout
            .map(|t| seconds("--state-timeout", t))
            .transpose()?,
        safe_output: cli.safe_output,
        allow_extra_joints: cli.allow_extra_joints,
        command_order: cli.command_joints.clone(),
        hold_for: seconds("--hold-for", cli.hold_for)?,
        max_stamp_skew: cli
            .max_stamp_skew
            .map(|t| seconds("--max-stamp-skew", t))
            .transpose()?,
        robot_compensates_gravity: cli.robot_compensates_gravity,
    };
    let meta = policy.meta().clone();
    let controller = Controller::new(policy, config)
        .with_context(|| format!("starting the controller on {}", cli.policy.display()))?;
    msgs::topics::check_name(&cli.zenoh.namespace).context("--namespace")?;
    msgs::topics::check_name(&msgs::topics::commands(&cli.controller)).context("--controller")?;
    // The policy's target topic was checked when the file was read.
    let keys = Keys::for_policy(&cli.zenoh.namespace, &cli.controller, controller.policy())?;
    let options = RunOptions {
        watch: (cli.watch != 0.0)
            .then(|| seconds("--watch", cli.watch))
            .transpose()?,
        reload_query: cli.reload_query,
    };
    if cli.reload_query && cli.transport == "ros2" {
        anyhow::bail!("--reload-query is served over zenoh only (ROS 2: the file watch reloads)");
    }
    let duration = cli.duration.map(|d| seconds("--duration", d)).transpose()?;
    let stop = async move {
        match duration {
            Some(d) => tokio::select! {
                _ = tokio::time::sleep(d) => {}
                _ = tokio::signal::ctrl_c() => {}
            },
            None => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    };
    tracing::info!(
        "policy_node: {} policy for {} ({} method), joints {}, target {} on {}, state timeout {:?}, over {}",
        meta.task,
        meta.robot,
        meta.training.method,
        controller.command_names().join(", "),
        meta.task_input.message,
        meta.task_input.topic,
        controller.timeout(),
        cli.transport
    );
    let result = if cli.transport == "ros2" {
        let context = cli.ros2.context()?;
        let mut node = cli
            .ros2
            .node(&context, &cli.zenoh.namespace, "policy_node")?;
        let topics = policy_node::ros2_front::topics_for(&cli.controller, controller.policy());
        let endpoints = policy_node::ros2_front::Endpoints::new(&mut node, &cli.ros2, &topics)?;
        tracing::info!(
            "ROS 2 domain {}, node {}",
            cli.ros2.domain()?,
            node.fully_qualified_name()
        );
        policy_node::ros2_front::run(controller, watcher, endpoints, options.watch, stop).await
    } else {
        let session = cli.zenoh.open(&[DEFAULT_POLICY_ENDPOINT], &[]).await?;
        tracing::info!(
            "zenoh: {} + {} → {}",
            keys.joint_states,
            keys.target,
            keys.commands
        );
        let result = zenoh_front::run(controller, watcher, &session, &keys, &options, stop).await;
        let _ = session.close().await;
        result
    };
    let counters = result?;
    eprintln!("policy_node: {}", serde_json::to_string(&counters)?);
    Ok(())
}

#[tokio::main]
async fn main() -> ExitCode {
    transport::init_tracing();
    let cli = Cli::parse();
    transport::exit("policy_node", run(cli).await)
}
