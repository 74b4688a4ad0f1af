//! The middleware layer both nodes share, kept thin: a zenoh session from command-line options,
//! the lockstep sequence attachment, and rate-limited logging of bad input.
//!
//! **Defaults are embedded and loopback-only.** Each node runs zenoh in peer mode inside its own
//! process (no router), multicast scouting off, and listens and connects on explicit
//! `tcp/127.0.0.1` endpoints (`policy_node` listens on [`DEFAULT_POLICY_ENDPOINT`], `sim_node`
//! connects to it). A zenoh configuration file (`--zenoh-config`) can instead name routers, TLS,
//! access control or other endpoints; endpoints given on the command line are added to it.
//!
//! **Payloads** are the CDR bytes of [`msgs::wire`] on the key expressions of
//! [`msgs::topics::key_expr`], as DESIGN.md fixes. **Lockstep pairing** rides in zenoh's
//! per-sample attachment, which stock subscribers ignore: `sim_node` attaches the sequence number
//! of each joint state ([`Seq`]); `policy_node` attaches, to each command, the sequence of the
//! state it was computed from. A command with no attachment (any other client) is taken as an
//! answer to the current state.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use zenoh::bytes::ZBytes;

pub use ros2_client;
pub use zenoh;

pub mod ros2;

/// Where `policy_node` listens by default, and `sim_node` connects.
pub const DEFAULT_POLICY_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// zenoh options shared by both nodes' command lines.
#[derive(Debug, Clone, clap::Args)]
pub struct ZenohArgs {
    /// Endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable). Defaults depend on the node.
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint of a peer or router to connect to (repeatable).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// zenoh configuration file (JSON5): routers, TLS, access control. Options given here are
    /// applied on top of it, and scouting is left as the file sets it.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// zenoh mode: peer (embedded, no router needed; the default) or client (through a router).
    /// Without this option a configuration file's mode is kept.
    #[arg(long = "zenoh-mode", value_parser = ["peer", "client"])]
    pub mode: Option<String>,
    /// Namespace of every topic (e.g. /robot1).
    #[arg(long, default_value = "")]
    pub namespace: String,
}

impl ZenohArgs {
    /// The zenoh configuration these options describe. `default_listen` and `default_connect`
    /// apply when neither the command line nor a configuration file names any endpoint.
    pub fn config(
        &self,
        default_listen: &[&str],
        default_connect: &[&str],
    ) -> anyhow::Result<zenoh::Config> {
        msgs::topics::check_name(&self.namespace).context("--namespace")?;
        let mut config = match &self.config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| anyhow::anyhow!("zenoh config {}: {e}", path.display()))?,
            None => zenoh::Config::default(),
        };
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| anyhow::anyhow!("zenoh config {key} = {value}: {e}"))
        };
        match (&self.mode, &self.config) {
            (Some(mode), _) => set(&mut config, "mode", format!("{mode:?}"))?,
            (None, None) => set(&mut config, "mode", "\"peer\"".into())?,
            (None, Some(_)) => {}
        }
        if self.config.is_none() {
            // No discovery unless asked for: endpoints are explicit.
            set(&mut config, "scouting/multicast/enabled", "false".into())?;
        }
        for e in self.listen.iter().chain(&self.connect) {
            if e.parse::<zenoh::config::EndPoint>().is_err() {
                bail!("invalid zenoh endpoint {e:?} (expected e.g. tcp/127.0.0.1:7447)");
            }
        }
        let (listen, connect) =
            if self.listen.is_empty() && self.connect.is_empty() && self.config.is_none() {
                (to_vec(default_listen), to_vec(default_connect))
            } else {
                (self.listen.clone(), self.connect.clone())
            };
        if !listen.is_empty() {
            set(&mut config, "listen/endpoints", json_list(&listen))?;
        } else if self.config.is_none() {
            // zenoh's own default listens on every interface; keep to loopback.
            set(
                &mut config,
                "listen/endpoints",
                json_list(&["tcp/127.0.0.1:0".to_string()]),
            )?;
        }
        if !connect.is_empty() {
            set(&mut config, "connect/endpoints", json_list(&connect))?;
        }
        Ok(config)
    }

    /// The key expression of a topic under this namespace.
    pub fn key(&self, topic: &str) -> anyhow::Result<String> {
        msgs::topics::check_name(&self.namespace).context("--namespace")?;
        Ok(msgs::topics::key_expr(&self.namespace, topic)?)
    }

    /// Opens the session.
    pub async fn open(
        &self,
        default_listen: &[&str],
        default_connect: &[&str],
    ) -> anyhow::Result<zenoh::Session> {
        let config = self.config(default_listen, default_connect)?;
        zenoh::open(config)
            .await
            .map_err(|e| anyhow::anyhow!("opening the zenoh session: {e}"))
    }
}

fn to_vec(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

fn json_list(v: &[String]) -> String {
    serde_json::to_string(v).expect("strings serialize")
}

/// The lockstep sequence number carried in a sample's attachment (8 bytes, little endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Seq(pub u64);

impl Seq {
    pub fn to_attachment(self) -> ZBytes {
        ZBytes::from(self.0.to_le_bytes().to_vec())
    }

    /// The sequence in an attachment; `None` when there is none or it is not 8 bytes.
    pub fn from_attachment(attachment: Option<&ZBytes>) -> Option<Seq> {
        let bytes = attachment?.to_bytes();
        let arr: [u8; 8] = bytes.as_ref().try_into().ok()?;
        Some(Seq(u64::from_le_bytes(arr)))
    }
}

/// Logs the first of a burst of bad inputs at warn level, then stays quiet until `quiet` has
/// passed with none, and says how many it held back. The counters live with the node; this only
/// keeps the log readable when a faulty publisher floods a topic.
#[derive(Debug)]
pub struct BurstLog {
    what: &'static str,
    quiet: Duration,
    last: Option<Instant>,
    suppressed: u64,
}

impl BurstLog {
    pub fn new(what: &'static str, quiet: Duration) -> BurstLog {
        BurstLog {
            what,
            quiet,
            last: None,
            suppressed: 0,
        }
    }

    /// Records one bad input; returns true when it was logged.
    pub fn bad(&mut self, error: &dyn std::fmt::Display) -> bool {
        let now = Instant::now();
        let new_burst = self
            .last
            .is_none_or(|t| now.duration_since(t) >= self.quiet);
        self.last = Some(now);
        if new_burst {
            if self.suppressed > 0 {
                tracing::warn!(
                    "{}: {} more rejected in the previous burst",
                    self.what,
                    self.suppressed
                );
            }
            self.suppressed = 0;
            tracing::warn!(
                "{}: {error} (further ones in this burst are counted, not logged)",
                self.what
            );
            true
        } else {
            self.suppressed += 1;
            false
        }
    }
}

/// The exit of a node binary: success, or the error chain on one line and a failing code.
pub fn exit(program: &str, result: anyhow::Result<()>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{program}: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Logging for the node binaries: `RUST_LOG` filters; by default `info` for ours and `error`
/// for zenoh (which warns about routine start-up waits), none from RustDDS (which logs routine
/// shutdown steps as errors), to stderr.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new("info,zenoh=error,rustdds=off,ros2_client=error")
    });
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        zenoh: ZenohArgs,
    }

    fn args(v: &[&str]) -> ZenohArgs {
        Cli::try_parse_from(std::iter::once("x").chain(v.iter().copied()))
            .unwrap()
            .zenoh
    }

    #[test]
    fn defaults_are_peer_mode_loopback_without_scouting() {
        let c = args(&[]).config(&["tcp/127.0.0.1:7447"], &[]).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"peer\"");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(
            c.get_json("listen/endpoints").unwrap(),
            r#"["tcp/127.0.0.1:7447"]"#
        );
    }

    #[test]
    fn command_line_endpoints_replace_the_defaults() {
        let c = args(&["--connect", "tcp/127.0.0.1:9000"])
            .config(&["tcp/127.0.0.1:7447"], &[])
            .unwrap();
        assert_eq!(
            c.get_json("connect/endpoints").unwrap(),
            r#"["tcp/127.0.0.1:9000"]"#
        );
        // Still loopback-only for listening.
        assert_eq!(
            c.get_json("listen/endpoints").unwrap(),
            r#"["tcp/127.0.0.1:0"]"#
        );
    }

    #[test]
    fn bad_options_are_clear_errors() {
        let e = args(&["--connect", "not an endpoint"])
            .config(&[], &[])
            .unwrap_err();
        assert!(e.to_string().contains("invalid zenoh endpoint"), "{e}");
        let e = args(&["--namespace", "a//b"]).config(&[], &[]).unwrap_err();
        assert!(format!("{e:#}").contains("--namespace"), "{e:#}");
        let e = args(&["--zenoh-config", "/nonexistent/z.json5"])
            .config(&[], &[])
            .unwrap_err();
        assert!(e.to_string().contains("/nonexistent/z.json5"), "{e}");
    }

    #[test]
    fn a_config_file_is_read_and_the_command_line_applies_on_top() {
        let dir = std::env::temp_dir().join(format!("transport-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("z.json5");
        std::fs::write(
            &path,
            r#"{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7000"] } }"#,
        )
        .unwrap();
        let p = path.to_str().unwrap();
        let c = args(&["--zenoh-config", p])
            .config(&["tcp/127.0.0.1:7447"], &[])
            .unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(
            c.get_json("connect/endpoints").unwrap(),
            r#"["tcp/127.0.0.1:7000"]"#
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn sequence_attachments_round_trip_and_reject_other_sizes() {
        let z = Seq(42).to_attachment();
        assert_eq!(Seq::from_attachment(Some(&z)), Some(Seq(42)));
        assert_eq!(Seq::from_attachment(None), None);
        let short = ZBytes::from(vec![1u8, 2, 3]);
        assert_eq!(Seq::from_attachment(Some(&short)), None);
    }

    #[test]
    fn bursts_are_logged_once() {
        let mut log = BurstLog::new("test", Duration::from_secs(60));
        assert!(log.bad(&"first"));
        assert!(!log.bad(&"second"));
        assert!(!log.bad(&"third"));
        assert_eq!(log.suppressed, 2);
    }
}
