//! The browser view (`sim_node --web ADDR`): an HTTP server on the node's tokio runtime serving
//! one self-contained page (HTML, JS and CSS embedded in the binary, nothing fetched from
//! elsewhere) and a WebSocket carrying state frames out and the user's drags and buttons in.
//!
//! The simulation never waits for a browser. Frames go out through a `watch` channel (each
//! client's task sends the newest frame when it can; a slow client skips frames, it never queues
//! them); inputs come in through a bounded queue the simulator drains without blocking (a flood
//! beyond it is dropped and counted). Inputs are parsed in the client's task: garbage, binary
//! frames, oversized messages and unknown fields are refused and counted there; non-finite
//! targets are refused and out-of-workspace ones clamped by the simulator core.
//! [`WebIo`] wraps any front end's [`SimIo`] to add this to either clock.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::header;
use axum::response::IntoResponse;
use axum::routing::get;
use axum::Router;
use futures::{SinkExt, StreamExt};
use serde::{Deserialize, Serialize};
use tokio::sync::{mpsc, watch};
use transport::BurstLog;

use crate::clock::{Incoming, SimIo};
use crate::sim::{CommandError, ModelError, Simulator};
use crate::targets::TargetKind;

const INDEX_HTML: &str = include_str!("web/index.html");
const APP_JS: &str = include_str!("web/app.js");
const STYLE_CSS: &str = include_str!("web/style.css");

/// Inputs queued at most between two drains of the simulator; more are dropped.
const INPUT_SLOTS: usize = 64;
/// A browser message longer than this is refused (the largest valid one is ~100 bytes).
const MAX_INPUT: usize = 1024;
/// At most this many frames per second go out (lockstep may publish far faster).
const MAX_FRAME_RATE: f64 = 60.0;

/// What the browser may ask for.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Input {
    /// Drag the target here (world frame, m).
    Target {
        p: [f64; 3],
    },
    Pause {
        on: bool,
    },
    /// The robot back to its initial pose, at rest.
    Reset,
    /// Switch the target motion: fixed, circle, figure8, jumps, drag, or script (back to the
    /// command line's script).
    Script {
        kind: String,
    },
    /// Live model error: the elbow's (`stiffness_joint`'s) spring and the mass scale.
    Model {
        stiffness: f64,
        mass_scale: f64,
    },
}

/// Counters of what the browsers did (shared by the server's tasks and the simulator).
#[derive(Debug, Default)]
pub struct WebCounters {
    pub clients_now: AtomicU64,
    pub clients_total: AtomicU64,
    pub frames_sent: AtomicU64,
    /// Inputs the simulator applied.
    pub applied: AtomicU64,
    /// Of those, targets clamped to the workspace.
    pub clamped: AtomicU64,
    /// Refused: not JSON of a known input, binary, too long, non-finite, unknown script.
    pub refused: AtomicU64,
    /// Dropped: the input queue was full (a flood).
    pub dropped: AtomicU64,
}

/// A snapshot of [`WebCounters`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct WebStats {
    pub clients_now: u64,
    pub clients_total: u64,
    pub frames_sent: u64,
    pub applied: u64,
    pub clamped: u64,
    pub refused: u64,
    pub dropped: u64,
}

impl WebCounters {
    pub fn snapshot(&self) -> WebStats {
        let r = |c: &AtomicU64| c.load(Ordering::Relaxed);
        WebStats {
            clients_now: r(&self.clients_now),
            clients_total: r(&self.clients_total),
            frames_sent: r(&self.frames_sent),
            applied: r(&self.applied),
            clamped: r(&self.clamped),
            refused: r(&self.refused),
            dropped: r(&self.dropped),
        }
    }
}

/// What the page needs once: the robot's link tree, joints, workspace and view hints.
#[derive(Debug, Clone, Serialize)]
pub struct Scene {
    pub task: String,
    /// Link frames drawn, with the index of each one's parent (`None`: the root).
    pub links: Vec<String>,
    pub parents: Vec<Option<usize>>,
    pub joints: Vec<String>,
    pub task_link: String,
    pub workspace: ([f64; 3], [f64; 3]),
    pub drag_plane: [[f64; 3]; 2],
    /// The joint the page's stiffness slider acts on.
    pub stiffness_joint: String,
    pub scripts: Vec<String>,
}

impl Scene {
    /// The scene of `sim`'s robot (links from its URDF, in tree order).
    pub fn of(sim: &Simulator) -> anyhow::Result<Scene> {
        let task = sim.task();
        let urdf =
            urdf_rs::read_from_string(&task.urdf).map_err(|e| anyhow::anyhow!("URDF: {e}"))?;
        let (links, parents) = link_tree(&urdf);
        let joints = sim.joint_names().to_vec();
        let stiffness_joint = joints
            .iter()
            .find(|j| j.contains("elbow"))
            .or(joints.last())
            .cloned()
            .unwrap_or_default();
        Ok(Scene {
            task: task.name.clone(),
            links,
            parents,
            joints,
            task_link: task.task_link.clone(),
            workspace: sim.workspace(),
            drag_plane: task.drag_plane,
            stiffness_joint,
            scripts: ["fixed", "circle", "figure8", "jumps", "drag", "script"]
                .map(String::from)
                .to_vec(),
        })
    }
}

/// The URDF's links, parents before children, with each one's parent index.
pub fn link_tree(urdf: &urdf_rs::Robot) -> (Vec<String>, Vec<Option<usize>>) {
    let mut links = Vec::new();
    let mut parents = Vec::new();
    let roots = urdf
        .links
        .iter()
        .filter(|l| !urdf.joints.iter().any(|j| j.child.link == l.name));
    let mut stack: Vec<(String, Option<usize>)> = roots.map(|l| (l.name.clone(), None)).collect();
    while let Some((name, parent)) = stack.pop() {
        if links.contains(&name) || links.len() > 10_000 {
            continue;
        }
        let index = links.len();
        links.push(name.clone());
        parents.push(parent);
        for j in urdf.joints.iter().filter(|j| j.parent.link == name) {
            stack.push((j.child.link.clone(), Some(index)));
        }
    }
    (links, parents)
}

/// One state frame.
#[derive(Debug, Serialize)]
struct Frame<'a> {
    t: f64,
    /// World position of every scene link, in scene order.
    links: Vec<[f64; 3]>,
    hand: [f64; 3],
    target: [f64; 3],
    distance: f64,
    kind: String,
    paused: bool,
    accepted: u64,
    rejected: u64,
    /// Simulated over wall-clock seconds, over the last second or so.
    rtf: f64,
    model: &'a ModelError,
    web: WebStats,
}

/// The running server: hand it to [`WebIo`].
pub struct WebServer {
    pub addr: SocketAddr,
    pub counters: Arc<WebCounters>,
    frames: watch::Sender<Arc<str>>,
    inputs: mpsc::Receiver<Input>,
    server: tokio::task::JoinHandle<()>,
}

#[derive(Clone)]
struct AppState {
    scene: Arc<str>,
    frames: watch::Receiver<Arc<str>>,
    inputs: mpsc::Sender<Input>,
    counters: Arc<WebCounters>,
}

impl WebServer {
    /// Binds `addr` and serves the page for `scene`.
    pub async fn start(addr: SocketAddr, scene: &Scene) -> anyhow::Result<WebServer> {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .map_err(|e| anyhow::anyhow!("--web {addr}: {e}"))?;
        let addr = listener.local_addr()?;
        let (frames, frames_rx) = watch::channel::<Arc<str>>(Arc::from(""));
        let (inputs_tx, inputs) = mpsc::channel(INPUT_SLOTS);
        let counters = Arc::new(WebCounters::default());
        let state = AppState {
            scene: Arc::from(serde_json::to_string(scene)?),
            frames: frames_rx,
            inputs: inputs_tx,
            counters: counters.clone(),
        };
        let app = Router::new()
            .route(
                "/",
                get(|| async { page(INDEX_HTML, "text/html; charset=utf-8") }),
            )
            .route(
                "/app.js",
                get(|| async { page(APP_JS, "text/javascript; charset=utf-8") }),
            )
            .route(
                "/style.css",
                get(|| async { page(STYLE_CSS, "text/css; charset=utf-8") }),
            )
            .route("/ws", get(upgrade))
            .with_state(state);
        let server = tokio::spawn(async move {
            if let Err(e) = axum::serve(listener, app).await {
                tracing::warn!("web server stopped: {e}");
            }
        });
        Ok(WebServer {
            addr,
            counters,
            frames,
            inputs,
            server,
        })
    }

    /// The page's address.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }
}

impl Drop for WebServer {
    fn drop(&mut self) {
        self.server.abort();
    }
}

fn page(body: &'static str, kind: &'static str) -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, kind),
            (header::CACHE_CONTROL, "no-store"),
        ],
        body,
    )
}

async fn upgrade(ws: WebSocketUpgrade, State(state): State<AppState>) -> impl IntoResponse {
    ws.max_message_size(64 * 1024)
        .max_frame_size(64 * 1024)
        .on_upgrade(move |socket| client(socket, state))
}

/// One browser: frames out (newest only), inputs in (checked, queued without waiting).
async fn client(socket: WebSocket, state: AppState) {
    let c = state.counters.clone();
    c.clients_now.fetch_add(1, Ordering::Relaxed);
    c.clients_total.fetch_add(1, Ordering::Relaxed);
    let (mut tx, mut rx) = socket.split();
    let mut frames = state.frames.clone();
    let scene = state.scene.clone();
    let counters = c.clone();
    let sender = tokio::spawn(async move {
        let hello = format!("{{\"scene\":{scene}}}");
        if tx.send(Message::Text(hello.into())).await.is_err() {
            return;
        }
        while frames.changed().await.is_ok() {
            let frame = frames.borrow_and_update().clone();
            if tx
                .send(Message::Text(frame.to_string().into()))
                .await
                .is_err()
            {
                return;
            }
            counters.frames_sent.fetch_add(1, Ordering::Relaxed);
        }
    });
    let mut bad = BurstLog::new("bad browser input", Duration::from_secs(2));
    while let Some(Ok(msg)) = rx.next().await {
        let text = match msg {
            Message::Text(t) => t,
            Message::Close(_) => break,
            Message::Ping(_) | Message::Pong(_) => continue,
            Message::Binary(_) => {
                c.refused.fetch_add(1, Ordering::Relaxed);
                bad.bad(&"binary message");
                continue;
            }
        };
        if text.len() > MAX_INPUT {
            c.refused.fetch_add(1, Ordering::Relaxed);
            bad.bad(&format!("message of {} bytes", text.len()));
            continue;
        }
        match serde_json::from_str::<Input>(text.as_str()) {
            Ok(input) => {
                if state.inputs.try_send(input).is_err() {
                    c.dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(e) => {
                c.refused.fetch_add(1, Ordering::Relaxed);
                bad.bad(&e);
            }
        }
    }
    sender.abort();
    c.clients_now.fetch_sub(1, Ordering::Relaxed);
}

/// A front end with the browser view added: publishes frames after each state, applies the
/// browsers' inputs with the dragged targets.
pub struct WebIo<'a, I> {
    inner: &'a mut I,
    web: &'a mut WebServer,
    scene: Scene,
    last_frame: Option<Instant>,
    /// (wall, simulated) at the start of the real-time factor's window.
    window: (Instant, f64),
    rtf: f64,
    bad: BurstLog,
}

impl<'a, I: SimIo> WebIo<'a, I> {
    pub fn new(inner: &'a mut I, web: &'a mut WebServer, sim: &Simulator) -> anyhow::Result<Self> {
        Ok(WebIo {
            inner,
            web,
            scene: Scene::of(sim)?,
            last_frame: None,
            window: (Instant::now(), sim.time()),
            rtf: 0.0,
            bad: BurstLog::new("refused browser input", Duration::from_secs(2)),
        })
    }

    fn frame(&mut self, sim: &Simulator) {
        let now = Instant::now();
        if self
            .last_frame
            .is_some_and(|t| now.duration_since(t).as_secs_f64() < 1.0 / MAX_FRAME_RATE)
        {
            return;
        }
        self.last_frame = Some(now);
        let wall = now.duration_since(self.window.0).as_secs_f64();
        if wall >= 1.0 {
            self.rtf = (sim.time() - self.window.1) / wall;
            self.window = (now, sim.time());
        }
        let links = self
            .scene
            .links
            .iter()
            .map(|l| sim.frame_pose(l).map_or([f64::NAN; 3], |(p, _)| p))
            .collect();
        let hand = sim.hand();
        let target = sim.target_point();
        let distance = (0..3)
            .map(|i| (hand[i] - target[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        let stats = sim.stats();
        let frame = Frame {
            t: sim.time(),
            links,
            hand,
            target,
            distance,
            kind: sim.script().at(sim.time()).kind.to_string(),
            paused: sim.paused(),
            accepted: stats.accepted,
            rejected: stats.rejected(),
            rtf: self.rtf,
            model: sim.model_error(),
            web: self.web.counters.snapshot(),
        };
        match serde_json::to_string(&frame) {
            Ok(json) => {
                self.web.frames.send_replace(Arc::from(json));
            }
            Err(e) => {
                self.bad.bad(&format!("frame not sent: {e}"));
            }
        }
    }

    fn apply(&mut self, sim: &mut Simulator, input: Input) -> Result<(), String> {
        let c = &self.web.counters;
        match input {
            Input::Target { p } => {
                let clamped = sim.drag_target(p).map_err(|e| e.to_string())?;
                if clamped {
                    c.clamped.fetch_add(1, Ordering::Relaxed);
                }
            }
            Input::Pause { on } => sim.set_paused(on),
            Input::Reset => sim.reset_pose(),
            Input::Script { kind } => {
                let kind = match kind.as_str() {
                    "script" => None,
                    k => match k.parse::<TargetKind>()? {
                        TargetKind::Topic => {
                            return Err("the browser cannot switch to topic".into())
                        }
                        k => Some(k),
                    },
                };
                sim.switch_target(kind);
            }
            Input::Model {
                stiffness,
                mass_scale,
            } => {
                let mut error = sim.model_error().clone();
                error.mass_scale = mass_scale;
                error
                    .stiffness
                    .retain(|(name, _)| *name != self.scene.stiffness_joint);
                error
                    .stiffness
                    .push((self.scene.stiffness_joint.clone(), stiffness));
                sim.set_model_error(error).map_err(|e| e.to_string())?;
            }
        }
        Ok(())
    }
}

impl<I: SimIo> SimIo for WebIo<'_, I> {
    fn publish(&mut self, sim: &Simulator) -> anyhow::Result<i64> {
        let at = self.inner.publish(sim)?;
        self.frame(sim);
        Ok(at)
    }

    fn drain_targets(&mut self, sim: &mut Simulator) {
        self.inner.drain_targets(sim);
        // Bounded: at most a queue's worth per call, so a flood cannot hold the loop here.
        for _ in 0..INPUT_SLOTS {
            let Ok(input) = self.web.inputs.try_recv() else {
                break;
            };
            match self.apply(sim, input) {
                Ok(()) => {
                    self.web.counters.applied.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => {
                    self.web.counters.refused.fetch_add(1, Ordering::Relaxed);
                    self.bad.bad(&e);
                }
            }
        }
    }

    fn try_command(&mut self) -> anyhow::Result<Option<Incoming>> {
        self.inner.try_command()
    }

    async fn next_command(&mut self, wait: Duration) -> anyhow::Result<Option<Incoming>> {
        self.inner.next_command(wait).await
    }

    fn log_bad_command(&mut self, e: &CommandError) {
        self.inner.log_bad_command(e)
    }
}
