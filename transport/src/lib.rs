//! The middleware layer both nodes share, kept thin: a zenoh session from command-line options,
//! the lockstep sequence attachment, and rate-limited logging of bad input.
//!
//! **Defaults are embedded and loopback-only.** Each node runs zenoh in peer mode inside its own
//! process (no router), multicast scouting off, and listens and connects on explicit
//! `tcp/127.0.0.1` endpoints (`policy_node` listens on [`DEFAULT_POLICY_ENDPOINT`], `sim_node`
//! connects to it). A zenoh configuration file (`--zenoh-config`) can name routers, access
//! control or other endpoints; what it does not set keeps these defaults, and endpoints given on
//! the command line are added to its own. Reassembled messages are capped at
//! [`MAX_MESSAGE_SIZE`].
//!
//! **Security.** The build has zenoh's TCP and TLS links ([`LINK_PROTOCOLS`]) and its
//! user/password authentication; a TLS listener with `enable_mtls` also authenticates peers by
//! their certificates. An endpoint of another protocol (QUIC, UDP, ...) and zenoh's public-key
//! authentication (`transport.auth.pubkey`, which zenoh 1.10 cannot be given a list of known
//! keys for) are refused at start rather than run without them. [`ZenohArgs::describe`] says, at
//! start, whether incoming peers are authenticated.
//!
//! **Payloads** are the CDR bytes of [`msgs::wire`] on the key expressions of
//! [`msgs::topics::key_expr`], as DESIGN.md fixes. **Lockstep pairing** rides in zenoh's
//! per-sample attachment, which stock subscribers ignore: `sim_node` attaches the sequence number
//! of each joint state ([`Seq`]), followed by its session's zenoh id ([`Origin`]), so that
//! `policy_node` can pin the states to one publisher; `policy_node` attaches, to each command,
//! the sequence of the state it was computed from. A command with no attachment (any other
//! client) is taken as an answer to the current state.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use zenoh::bytes::ZBytes;

pub use ros2_client;
pub use zenoh;

pub mod loopback_filter;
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
    /// zenoh configuration file (JSON5): routers, access control, other endpoints. What it
    /// does not set keeps the loopback defaults (peer mode, no multicast scouting, listening on
    /// 127.0.0.1); endpoints given here are added to the file's. This build has TCP and TLS
    /// links and user/password authentication (README, "Security"); other link protocols and
    /// public-key authentication are refused.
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

/// The largest message zenoh reassembles from fragments (its own default is 1 GiB, which lets
/// any peer make the node allocate that much); a configuration file may set its own.
pub const MAX_MESSAGE_SIZE: usize = 2 * 1024 * 1024;

/// How long a blocking publication may wait on a peer that does not read before zenoh closes
/// the link to it, in microseconds (zenoh's default is 5 s).
pub const WAIT_BEFORE_CLOSE_US: u64 = 500_000;

/// The link protocols this build of zenoh has (Cargo features `transport_tcp`, `transport_tls`).
pub const LINK_PROTOCOLS: &[&str] = &["tcp", "tls"];

/// The parts of a zenoh configuration file that matter to the checks below, read as JSON.
fn read_file(path: &std::path::Path) -> anyhow::Result<serde_json::Value> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("zenoh config {}: {e}", path.display()))?;
    json5::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "zenoh config {}: not JSON5 (the only format read): {e}",
            path.display()
        )
    })
}

/// The endpoints a file lists under `pointer` (`/listen/endpoints`): a list, or a map by mode.
fn file_endpoints(file: &serde_json::Value, pointer: &str) -> anyhow::Result<Endpoints> {
    match file.pointer(pointer) {
        None | Some(serde_json::Value::Null) => Ok(Endpoints::List(Vec::new())),
        Some(serde_json::Value::Array(v)) => v
            .iter()
            .map(|e| {
                e.as_str()
                    .map(String::from)
                    .ok_or_else(|| anyhow::anyhow!("zenoh config {pointer}: {e} is not a string"))
            })
            .collect::<anyhow::Result<_>>()
            .map(Endpoints::List),
        Some(serde_json::Value::Object(m)) => {
            let mut all = Vec::new();
            for v in m.values() {
                for e in v.as_array().into_iter().flatten() {
                    all.push(e.as_str().unwrap_or_default().to_string());
                }
            }
            Ok(Endpoints::ByMode(all))
        }
        Some(other) => bail!("zenoh config {pointer}: {other} is not a list of endpoints"),
    }
}

enum Endpoints {
    List(Vec<String>),
    /// A mode-dependent value (`{ peer: [...], router: [...] }`): every endpoint, for checks.
    ByMode(Vec<String>),
}

impl Endpoints {
    fn all(&self) -> &[String] {
        match self {
            Endpoints::List(v) | Endpoints::ByMode(v) => v,
        }
    }
}

/// Refuses an endpoint whose protocol this build lacks, with a clear error (zenoh's own is
/// "Unicast not supported for tls protocol", at the first connection attempt).
fn check_protocol(e: &str) -> anyhow::Result<()> {
    let protocol = e.split('/').next().unwrap_or_default();
    if !LINK_PROTOCOLS.contains(&protocol) {
        bail!(
            "zenoh endpoint {e:?}: this build supports only {} links (no QUIC, UDP, WebSocket \
             or others)",
            LINK_PROTOCOLS.join(", ")
        );
    }
    Ok(())
}

/// Refuses authentication settings that would not authenticate: zenoh's public-key
/// authentication cannot be given the keys to accept (zenoh 1.10 does not read
/// `known_keys_file`: a listener then refuses every peer, a connecting node accepts any key), so
/// it is not built; mutual TLS authenticates peers by key instead.
fn check_auth(file: &serde_json::Value) -> anyhow::Result<()> {
    let set = file
        .pointer("/transport/auth/pubkey")
        .and_then(|v| v.as_object())
        .is_some_and(|m| m.values().any(|v| !v.is_null()));
    if set {
        bail!(
            "zenoh config sets transport.auth.pubkey: zenoh's public-key authentication is not \
             built (zenoh 1.10 cannot be given the keys to accept); authenticate peers by \
             certificate with a TLS link and transport.link.tls.enable_mtls, or by \
             transport.auth.usrpwd"
        );
    }
    Ok(())
}

/// How the session authenticates the peers that connect to it, in words.
fn incoming_authentication(config: &zenoh::Config) -> String {
    let get = |k: &str| {
        config
            .get_json(k)
            .ok()
            .and_then(|v| serde_json::from_str::<serde_json::Value>(&v).ok())
            .unwrap_or(serde_json::Value::Null)
    };
    let listen = get("listen/endpoints");
    let endpoints: Vec<&str> = match &listen {
        serde_json::Value::Array(v) => v.iter().filter_map(|e| e.as_str()).collect(),
        serde_json::Value::Object(m) => m
            .values()
            .filter_map(|v| v.as_array())
            .flatten()
            .filter_map(|e| e.as_str())
            .collect(),
        _ => Vec::new(),
    };
    let mut how = Vec::new();
    if get("transport/auth/usrpwd/dictionary_file").is_string() {
        how.push("user/password");
    }
    let tls = endpoints.iter().any(|e| e.starts_with("tls/"));
    let mtls = get("transport/link/tls/enable_mtls") == serde_json::Value::Bool(true)
        || endpoints.iter().any(|e| e.contains("enable_mtls=true"));
    if tls && mtls {
        how.push("client certificate (mutual TLS)");
    }
    let links = if endpoints.is_empty() {
        "no listener".to_string()
    } else if endpoints.iter().all(|e| e.starts_with("tls/")) {
        "incoming links encrypted (TLS)".to_string()
    } else {
        "incoming links unencrypted (TCP)".to_string()
    };
    if how.is_empty() {
        format!("{links}, peers not authenticated")
    } else {
        format!("{links}, peers authenticated by {}", how.join(" and "))
    }
}

impl ZenohArgs {
    /// The zenoh configuration these options describe. `default_listen` and `default_connect`
    /// apply when neither the command line nor a configuration file names any endpoint.
    ///
    /// A configuration file keeps the safe defaults for whatever it does not set: peer mode,
    /// multicast scouting off, listening on loopback only, messages of at most
    /// [`MAX_MESSAGE_SIZE`]. Endpoints on the command line are added to the file's. Endpoints
    /// of a protocol this build lacks, and public-key authentication, are refused.
    pub fn config(
        &self,
        default_listen: &[&str],
        default_connect: &[&str],
    ) -> anyhow::Result<zenoh::Config> {
        msgs::topics::check_name(&self.namespace).context("--namespace")?;
        let (mut config, file) = match &self.config {
            Some(path) => (
                zenoh::Config::from_file(path)
                    .map_err(|e| anyhow::anyhow!("zenoh config {}: {e}", path.display()))?,
                read_file(path)?,
            ),
            None => (zenoh::Config::default(), serde_json::json!({})),
        };
        let has = |pointer: &str| file.pointer(pointer).is_some_and(|v| !v.is_null());
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| anyhow::anyhow!("zenoh config {key} = {value}: {e}"))
        };
        check_auth(&file)?;
        match &self.mode {
            Some(mode) => set(&mut config, "mode", format!("{mode:?}"))?,
            None if !has("/mode") => set(&mut config, "mode", "\"peer\"".into())?,
            None => {}
        }
        if !has("/scouting/multicast/enabled") {
            // No discovery unless asked for: endpoints are explicit.
            set(&mut config, "scouting/multicast/enabled", "false".into())?;
        }
        if !has("/transport/link/rx/max_message_size") {
            set(
                &mut config,
                "transport/link/rx/max_message_size",
                MAX_MESSAGE_SIZE.to_string(),
            )?;
        }
        let close = "/transport/link/tx/queue/congestion_control/block/wait_before_close";
        if !has(close) {
            set(&mut config, &close[1..], WAIT_BEFORE_CLOSE_US.to_string())?;
        }
        for e in self.listen.iter().chain(&self.connect) {
            if e.parse::<zenoh::config::EndPoint>().is_err() {
                bail!("invalid zenoh endpoint {e:?} (expected e.g. tcp/127.0.0.1:7447)");
            }
        }
        let file_listen = file_endpoints(&file, "/listen/endpoints")?;
        let file_connect = file_endpoints(&file, "/connect/endpoints")?;
        for e in self
            .listen
            .iter()
            .chain(&self.connect)
            .chain(file_listen.all())
            .chain(file_connect.all())
        {
            check_protocol(e)?;
        }
        // A TLS listener without its certificate and key fails only when the session opens,
        // with zenoh's own multi-line error: say what is missing, up front.
        for e in self.listen.iter().chain(file_listen.all()) {
            if e.starts_with("tls/") {
                for key in ["listen_certificate", "listen_private_key"] {
                    if !has(&format!("/transport/link/tls/{key}")) && !e.contains(key) {
                        bail!(
                            "zenoh endpoint {e:?}: a TLS listener needs transport.link.tls.{key} \
                             (a PEM file) in the --zenoh-config file"
                        );
                    }
                }
            }
        }
        let none_given = self.listen.is_empty()
            && self.connect.is_empty()
            && file_listen.all().is_empty()
            && file_connect.all().is_empty();
        let (cli_listen, cli_connect) = if none_given {
            (to_vec(default_listen), to_vec(default_connect))
        } else {
            (self.listen.clone(), self.connect.clone())
        };
        for (key, from_file, cli) in [
            ("listen/endpoints", &file_listen, &cli_listen),
            ("connect/endpoints", &file_connect, &cli_connect),
        ] {
            let all = match from_file {
                Endpoints::List(v) => v.iter().chain(cli.iter()).cloned().collect::<Vec<_>>(),
                Endpoints::ByMode(_) if cli.is_empty() => continue,
                Endpoints::ByMode(_) => bail!(
                    "the zenoh config's {key} is given by mode: put every endpoint there \
                     rather than also on the command line"
                ),
            };
            if !all.is_empty() {
                set(&mut config, key, json_list(&all))?;
            } else if key == "listen/endpoints" {
                // zenoh's own default listens on every interface; keep to loopback.
                set(
                    &mut config,
                    key,
                    json_list(&["tcp/127.0.0.1:0".to_string()]),
                )?;
            }
        }
        Ok(config)
    }

    /// One line on what a configuration will do: mode, endpoints, scouting, authentication.
    pub fn describe(config: &zenoh::Config) -> String {
        let get = |k: &str| config.get_json(k).unwrap_or_else(|_| "?".into());
        format!(
            "zenoh {} mode, listening on {}, connecting to {}, multicast scouting {}; {}",
            get("mode").trim_matches('"'),
            get("listen/endpoints"),
            get("connect/endpoints"),
            if get("scouting/multicast/enabled") == "true" {
                "on"
            } else {
                "off"
            },
            incoming_authentication(config)
        )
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
        tracing::info!("{}", ZenohArgs::describe(&config));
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

/// The lockstep sequence number carried in a sample's attachment: 8 bytes, little endian, and,
/// on joint states, the publisher's [`Origin`] after it (24 bytes in all).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Seq(pub u64);

/// Who published a joint state: the publishing session's zenoh id, which the state's attachment
/// carries after its [`Seq`]. It names a publisher so that a second one (another simulator, a
/// replay, a faulty tool) cannot interleave its states with the first one's; it proves nothing:
/// a peer that can read the states can copy it (authentication and access control keep such
/// peers off the states; README, "Security").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Origin(pub [u8; 16]);

impl Origin {
    /// The origin of the states `session` publishes.
    pub fn of(session: &zenoh::Session) -> Origin {
        Origin(session.zid().to_le_bytes())
    }
}

impl Seq {
    pub fn to_attachment(self) -> ZBytes {
        ZBytes::from(self.0.to_le_bytes().to_vec())
    }

    /// The attachment of a joint state: the sequence, then the publisher's origin.
    pub fn to_attachment_from(self, origin: Origin) -> ZBytes {
        let mut bytes = self.0.to_le_bytes().to_vec();
        bytes.extend_from_slice(&origin.0);
        ZBytes::from(bytes)
    }

    /// The sequence in an attachment; `None` when there is none or it is neither 8 nor 24 bytes.
    pub fn from_attachment(attachment: Option<&ZBytes>) -> Option<Seq> {
        Seq::read_attachment(attachment).map(|(seq, _)| seq)
    }

    /// The sequence in an attachment and the origin after it, if any.
    pub fn read_attachment(attachment: Option<&ZBytes>) -> Option<(Seq, Option<Origin>)> {
        let bytes = attachment?.to_bytes();
        let seq = |b: &[u8]| Seq(u64::from_le_bytes(b.try_into().expect("8 bytes")));
        match bytes.len() {
            8 => Some((seq(&bytes), None)),
            24 => Some((
                seq(&bytes[..8]),
                Some(Origin(bytes[8..].try_into().expect("16 bytes"))),
            )),
            _ => None,
        }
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

    fn file(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("transport-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    /// Defect: a file of just `{}` listened on every interface and scouted by multicast.
    #[test]
    fn a_config_file_keeps_the_loopback_defaults_it_does_not_set() {
        let p = file("empty.json5", "{}");
        let c = args(&["--zenoh-config", p.to_str().unwrap()])
            .config(&["tcp/127.0.0.1:7447"], &[])
            .unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"peer\"");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(
            c.get_json("listen/endpoints").unwrap(),
            r#"["tcp/127.0.0.1:7447"]"#
        );
        assert_eq!(
            c.get_json("transport/link/rx/max_message_size").unwrap(),
            MAX_MESSAGE_SIZE.to_string()
        );
        // Scouting stays off with --listen too.
        let c = args(&[
            "--zenoh-config",
            p.to_str().unwrap(),
            "--listen",
            "tcp/127.0.0.1:9100",
        ])
        .config(&[], &[])
        .unwrap();
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        // What the file sets, it keeps.
        let p = file(
            "scout.json5",
            "{ scouting: { multicast: { enabled: true } }, transport: { link: { rx: { max_message_size: 4096 } } } }",
        );
        let c = args(&["--zenoh-config", p.to_str().unwrap()])
            .config(&[], &[])
            .unwrap();
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "true");
        assert_eq!(
            c.get_json("transport/link/rx/max_message_size").unwrap(),
            "4096"
        );
        let line = ZenohArgs::describe(&c);
        assert!(line.contains("multicast scouting on"), "{line}");
    }

    /// Defect: endpoints on the command line replaced the file's instead of adding to them.
    #[test]
    fn command_line_endpoints_are_added_to_the_files() {
        let p = file(
            "both.json5",
            r#"{ listen: { endpoints: ["tcp/127.0.0.1:7001"] }, connect: { endpoints: ["tcp/127.0.0.1:7000"] } }"#,
        );
        let c = args(&[
            "--zenoh-config",
            p.to_str().unwrap(),
            "--connect",
            "tcp/127.0.0.1:9000",
            "--listen",
            "tcp/127.0.0.1:9001",
        ])
        .config(&["tcp/127.0.0.1:7447"], &[])
        .unwrap();
        assert_eq!(
            c.get_json("connect/endpoints").unwrap(),
            r#"["tcp/127.0.0.1:7000","tcp/127.0.0.1:9000"]"#
        );
        assert_eq!(
            c.get_json("listen/endpoints").unwrap(),
            r#"["tcp/127.0.0.1:7001","tcp/127.0.0.1:9001"]"#
        );
        let line = ZenohArgs::describe(&c);
        assert!(
            line.contains("tcp/127.0.0.1:9001") && line.contains("peer mode"),
            "{line}"
        );
    }

    /// Defect 8: a `tls/` endpoint failed only when zenoh tried it ("Unicast not supported for
    /// tls protocol"), and `transport.auth` was ignored, so a node configured for
    /// authentication ran without it. TLS and user/password are built now (tested end to end
    /// in tests/tests/hostile_peer.rs, `secure`); what is still not built is refused by name.
    #[test]
    fn tls_and_user_password_are_taken_and_what_the_build_lacks_is_refused() {
        // A TLS listener needs its certificate and key, named up front.
        let e = args(&["--listen", "tls/127.0.0.1:7447"])
            .config(&[], &[])
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("needs transport.link.tls.listen_certificate"),
            "{e}"
        );
        let p = file(
            "tls.json5",
            r#"{ transport: { link: { tls: { listen_certificate: "node.pem", listen_private_key: "node.key" } } } }"#,
        );
        let e = args(&["--zenoh-config", p.to_str().unwrap()])
            .config(&[], &[])
            .map(|_| ());
        assert!(e.is_ok(), "{e:?}");
        let c = args(&[
            "--zenoh-config",
            p.to_str().unwrap(),
            "--listen",
            "tls/127.0.0.1:7447",
        ])
        .config(&[], &[])
        .unwrap();
        assert_eq!(
            c.get_json("listen/endpoints").unwrap(),
            r#"["tls/127.0.0.1:7447"]"#
        );
        let line = ZenohArgs::describe(&c);
        assert!(
            line.contains("encrypted (TLS), peers not authenticated"),
            "{line}"
        );
        let p = file(
            "quic.json5",
            r#"{ connect: { endpoints: ["quic/127.0.0.1:7447"] } }"#,
        );
        let e = args(&["--zenoh-config", p.to_str().unwrap()])
            .config(&[], &[])
            .unwrap_err();
        assert!(
            e.to_string().contains("quic/127.0.0.1:7447")
                && e.to_string().contains("supports only tcp, tls"),
            "{e}"
        );
        let p = file(
            "auth.json5",
            r#"{ transport: { auth: { usrpwd: { user: "robot", password: "secret", dictionary_file: "users.txt" } } } }"#,
        );
        let c = args(&["--zenoh-config", p.to_str().unwrap()])
            .config(&["tcp/127.0.0.1:7447"], &[])
            .unwrap();
        assert_eq!(
            c.get_json("transport/auth/usrpwd/user").unwrap(),
            r#""robot""#
        );
        let line = ZenohArgs::describe(&c);
        assert!(
            line.contains("unencrypted (TCP), peers authenticated by user/password"),
            "{line}"
        );
        let p = file(
            "mtls.json5",
            r#"{ listen: { endpoints: ["tls/127.0.0.1:7447"] }, transport: { link: { tls: { enable_mtls: true, listen_certificate: "node.pem", listen_private_key: "node.key" } } } }"#,
        );
        let c = args(&["--zenoh-config", p.to_str().unwrap()])
            .config(&[], &[])
            .unwrap();
        let line = ZenohArgs::describe(&c);
        assert!(line.contains("client certificate (mutual TLS)"), "{line}");
        let p = file(
            "pubkey.json5",
            r#"{ transport: { auth: { pubkey: { known_keys_file: "keys" } } } }"#,
        );
        let e = args(&["--zenoh-config", p.to_str().unwrap()])
            .config(&[], &[])
            .unwrap_err();
        assert!(e.to_string().contains("transport.auth.pubkey"), "{e}");
    }

    #[test]
    fn sequence_attachments_round_trip_and_reject_other_sizes() {
        let z = Seq(42).to_attachment();
        assert_eq!(Seq::from_attachment(Some(&z)), Some(Seq(42)));
        assert_eq!(Seq::read_attachment(Some(&z)), Some((Seq(42), None)));
        assert_eq!(Seq::from_attachment(None), None);
        let short = ZBytes::from(vec![1u8, 2, 3]);
        assert_eq!(Seq::from_attachment(Some(&short)), None);
        let origin = Origin(*b"0123456789abcdef");
        let z = Seq(7).to_attachment_from(origin);
        assert_eq!(z.len(), 24);
        assert_eq!(Seq::read_attachment(Some(&z)), Some((Seq(7), Some(origin))));
        assert_eq!(Seq::from_attachment(Some(&z)), Some(Seq(7)));
        let odd = ZBytes::from(vec![0u8; 16]);
        assert_eq!(Seq::read_attachment(Some(&odd)), None);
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
