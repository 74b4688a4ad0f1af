//! The browser view (`sim_node --web`): a real headless Chromium drags the target with mouse
//! events and the simulated arm, driven by the shipped policy over zenoh, follows it; and
//! misbehaving browsers (garbage, binary frames, floods, non-numbers, targets outside the
//! workspace, a client that never reads) cannot stall the simulation.
//!
//! Chromium (Debian's `chromium`, or `$CHROMIUM`) is optional locally: without it the drag test
//! prints `SKIPPED`; under CI (`CI` set) it must be there.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use futures::{SinkExt, StreamExt};
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::Message;

use sim_node::clock::{self, RunOptions};
use sim_node::sim::Report;
use sim_node::targets::TargetKind;
use sim_node::web::{Scene, WebIo, WebServer, WebStats};
use tests::*;

/// Runs the arm for `duration` simulated seconds (lockstep or real time) against the shipped
/// policy over zenoh, with the web view on 127.0.0.1; `during` runs beside it with the page's
/// address. Returns the report and the web counters at the end.
async fn with_web<F, Fut>(
    segments: Vec<(TargetKind, f64)>,
    lockstep: bool,
    duration: f64,
    during: F,
) -> (Report, WebStats, Fut::Output)
where
    F: FnOnce(String, Scene) -> Fut,
    Fut: std::future::Future + Send + 'static,
    Fut::Output: Send + 'static,
{
    let port = free_port();
    let ns = format!("web{}", std::process::id());
    let (sim_keys, policy_keys) = keys(&ns);
    let policy = start_policy(
        &shipped_policy(),
        lockstep_config(),
        port,
        policy_keys,
        None,
    )
    .await;
    let sim = arm_sim(segments);
    let scene = Scene::of(&sim).unwrap();
    let mut server = WebServer::start("127.0.0.1:0".parse().unwrap(), &scene)
        .await
        .unwrap();
    let url = server.url();
    let side = tokio::spawn(during(url, scene));
    let session = session(None, Some(port)).await;
    let options = RunOptions {
        lockstep,
        duration: Some(duration),
        timeout: Duration::from_secs(20),
        republish: Duration::from_millis(50),
    };
    let mut io = sim_node::zenoh_front::Io::new(&session, &sim_keys, &sim)
        .await
        .unwrap();
    let report = {
        let mut web_io = WebIo::new(&mut io, &mut server, &sim).unwrap();
        with_limit(
            Duration::from_secs(240),
            clock::run(sim, &mut web_io, &options),
        )
        .await
        .expect("the simulation ran to its end")
    };
    let stats = server.counters.snapshot();
    let side = side.await.expect("the browser side did not panic");
    policy.stop().await;
    session.close().await.ok();
    (report, stats, side)
}

fn ws_url(page: &str) -> String {
    page.replacen("http://", "ws://", 1) + "ws"
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn misbehaving_browsers_cannot_stall_the_simulation() {
    let duration = 8.0;
    let (report, stats, (frames, page)) = with_web(
        vec![(TargetKind::Drag, duration)],
        true,
        duration,
        |url, _scene| async move {
            // The page itself is served, with its script and style.
            let page = http_get(&url).await;
            // A client that connects and never reads: frames for it are skipped, not queued.
            let (_silent, _) = tokio_tungstenite::connect_async(ws_url(&url))
                .await
                .unwrap();
            // A well-behaved viewer counting the frames it gets.
            let (viewer, _) = tokio_tungstenite::connect_async(ws_url(&url))
                .await
                .unwrap();
            let (_vtx, mut vrx) = viewer.split();
            // It reads for 4 s, while the flood below goes on.
            let counter = tokio::spawn(async move {
                let mut n = 0u64;
                let mut last = Value::Null;
                let end = tokio::time::Instant::now() + Duration::from_secs(4);
                while let Ok(Some(Ok(Message::Text(t)))) =
                    tokio::time::timeout_at(end, vrx.next()).await
                {
                    n += 1;
                    last = serde_json::from_str(&t).unwrap();
                }
                (n, last)
            });
            // The misbehaving one: garbage of every kind, then a flood.
            let (bad, _) = tokio_tungstenite::connect_async(ws_url(&url))
                .await
                .unwrap();
            let (mut tx, _rx) = bad.split();
            let junk: Vec<Message> = vec![
                Message::text("not json"),
                Message::text("{\"type\":\"target\",\"p\":[1e999,0,0]}"),
                Message::text("{\"type\":\"target\",\"p\":[null,0,0]}"),
                Message::text("{\"type\":\"target\",\"p\":[0,0]}"),
                Message::text("{\"type\":\"target\",\"p\":[0,0,0],\"extra\":1}"),
                Message::text("{\"type\":\"script\",\"kind\":\"topic\"}"),
                Message::text("{\"type\":\"script\",\"kind\":\"dance\"}"),
                Message::text("{\"type\":\"model\",\"stiffness\":-5,\"mass_scale\":1}"),
                Message::text(format!(
                    "{{\"type\":\"reset\",\"pad\":\"{}\"}}",
                    "x".repeat(5000)
                )),
                Message::binary(vec![0xff; 300]),
            ];
            for m in junk {
                tx.send(m).await.unwrap();
            }
            // Targets far outside the workspace (clamped), as fast as the socket takes them.
            for i in 0..20_000 {
                let far = if i % 2 == 0 { 50.0 } else { -50.0 };
                let msg = json!({"type": "target", "p": [far, far, far]}).to_string();
                if tx.send(Message::text(msg)).await.is_err() {
                    break;
                }
            }
            tx.close().await.ok();
            let counted = counter.await.unwrap();
            drop(_silent);
            (counted, page)
        },
    )
    .await;
    let (frames, last) = frames;
    println!(
        "web counters: {stats:?}; the viewer got {frames} frames; report {}",
        report.to_text()
    );
    assert!(page.contains("<canvas id=\"view\">"), "the page is served");
    assert_eq!(
        report.steps,
        (duration * 50.0).round() as u64,
        "every step ran"
    );
    // Every junk message refused: 7 by the server, 3 by the simulator (the scripts `topic` and
    // `dance`, a negative stiffness); every flood target either applied (and clamped) or dropped.
    assert_eq!(stats.refused, 10, "{stats:?}");
    assert_eq!(stats.applied + stats.dropped, 20_000, "{stats:?}");
    assert!(
        stats.clamped == stats.applied && stats.applied > 0,
        "{stats:?}"
    );
    assert!(frames >= 10, "the viewer kept getting frames: {frames}");
    // The dragged target stayed inside the workspace; the hand and the state are finite.
    let (lo, hi) = sim_node::sim::Simulator::new(
        sim_node::sim::SimTask::arm(),
        Default::default(),
        vec![(TargetKind::Drag, 1.0)],
        Default::default(),
    )
    .unwrap()
    .workspace();
    for i in 0..3 {
        assert!(report.final_target[i] >= lo[i] - 1e-12 && report.final_target[i] <= hi[i] + 1e-12);
        assert!(report.final_hand[i].is_finite());
    }
    assert!(
        [50.0, -50.0].iter().any(|&f| report
            .final_target
            .iter()
            .zip(lo.iter().zip(&hi))
            .all(|(t, (l, h))| { (*t - f64::clamp(f, *l, *h)).abs() < 1e-12 })),
        "the final target is a clamped flood target: {:?}",
        report.final_target
    );
    assert!(last["web"]["clients_now"].as_u64() >= Some(2), "{last}");
}

/// `GET url` over a plain TCP connection (HTTP/1.0), the body.
async fn http_get(url: &str) -> String {
    let rest = url.trim_start_matches("http://");
    let (host, path) = rest.split_once('/').unwrap_or((rest, ""));
    let host = host.to_string();
    let path = format!("/{path}");
    tokio::task::spawn_blocking(move || {
        let mut s = std::net::TcpStream::connect(&host).unwrap();
        write!(s, "GET {path} HTTP/1.0\r\nHost: {host}\r\n\r\n").unwrap();
        let mut out = String::new();
        s.read_to_string(&mut out).unwrap();
        out.split_once("\r\n\r\n")
            .map(|(_, b)| b.to_string())
            .unwrap_or_default()
    })
    .await
    .unwrap()
}

fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    [
        "/usr/bin/chromium",
        "/usr/bin/chromium-browser",
        "/usr/bin/google-chrome",
    ]
    .iter()
    .map(PathBuf::from)
    .find(|p| p.exists())
}

/// A headless Chromium on loopback, killed when dropped.
struct Browser {
    child: Child,
    /// The browser's DevTools WebSocket address (ws://127.0.0.1:PORT/devtools/browser/ID).
    devtools: String,
    _profile: PathBuf,
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self._profile);
    }
}

fn launch(exe: &Path, url: &str) -> Browser {
    let profile = std::env::temp_dir().join(format!("browser-test-{}", std::process::id()));
    let mut child = Command::new(exe)
        .args([
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--remote-debugging-address=127.0.0.1",
            "--remote-debugging-port=0",
            "--window-size=1000,700",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(url)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("chromium starts");
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(at) = line.find("ws://") {
                let _ = tx.send(line[at..].trim().to_string());
            }
        }
    });
    let devtools = rx
        .recv_timeout(Duration::from_secs(60))
        .expect("chromium prints its DevTools address");
    Browser {
        child,
        devtools,
        _profile: profile,
    }
}

/// A DevTools protocol session with the page (flat session over the browser's socket).
struct Cdp {
    ws: tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
    next: u64,
    session: Option<String>,
}

impl Cdp {
    async fn page(browser: &Browser) -> Cdp {
        let (ws, _) = tokio_tungstenite::connect_async(browser.devtools.as_str())
            .await
            .unwrap();
        let mut cdp = Cdp {
            ws,
            next: 1,
            session: None,
        };
        let deadline = Instant::now() + Duration::from_secs(30);
        let target = loop {
            let targets = cdp.call("Target.getTargets", json!({})).await;
            let page = targets["targetInfos"].as_array().and_then(|a| {
                a.iter()
                    .find(|t| t["type"] == "page")
                    .and_then(|t| t["targetId"].as_str().map(String::from))
            });
            if let Some(id) = page {
                break id;
            }
            assert!(Instant::now() < deadline, "no page target: {targets}");
            tokio::time::sleep(Duration::from_millis(200)).await;
        };
        let attached = cdp
            .call(
                "Target.attachToTarget",
                json!({"targetId": target, "flatten": true}),
            )
            .await;
        cdp.session = attached["sessionId"].as_str().map(String::from);
        cdp
    }

    async fn call(&mut self, method: &str, params: Value) -> Value {
        let id = self.next;
        self.next += 1;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(session) = &self.session {
            msg["sessionId"] = json!(session);
        }
        let msg = msg.to_string();
        self.ws.send(Message::text(msg)).await.unwrap();
        loop {
            let m = tokio::time::timeout(Duration::from_secs(30), self.ws.next())
                .await
                .expect("DevTools answers")
                .expect("DevTools socket open")
                .unwrap();
            if let Message::Text(t) = m {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["id"] == id {
                    assert!(v.get("error").is_none(), "{method}: {v}");
                    return v["result"].clone();
                }
            }
        }
    }

    async fn eval(&mut self, expr: &str) -> Value {
        let r = self
            .call(
                "Runtime.evaluate",
                json!({"expression": expr, "returnByValue": true}),
            )
            .await;
        r["result"]["value"].clone()
    }

    async fn mouse(&mut self, kind: &str, x: f64, y: f64) {
        self.call(
            "Input.dispatchMouseEvent",
            json!({"type": kind, "x": x, "y": y, "button": "left",
                   "buttons": if kind == "mouseReleased" { 0 } else { 1 }, "clickCount": 1}),
        )
        .await;
    }
}

fn artifacts() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/browser-artifacts");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Distinct colours and the share of pixels that are not the background, in a PNG.
fn pixel_census(png_bytes: &[u8]) -> (usize, f64, (u32, u32)) {
    let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    let px: Vec<&[u8]> = buf[..info.buffer_size()].chunks(channels).collect();
    let mut colours: Vec<[u8; 3]> = px.iter().map(|p| [p[0], p[1], p[2]]).collect();
    let background = [0xf4, 0xf5, 0xf7];
    let drawn = colours.iter().filter(|c| **c != background).count() as f64 / px.len() as f64;
    colours.sort_unstable();
    colours.dedup();
    (colours.len(), drawn, (info.width, info.height))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn chromium_drags_the_target_and_the_arm_follows() {
    let Some(exe) = chromium() else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must install chromium (apt-get install chromium)"
        );
        println!(
            "SKIPPED chromium_drags_the_target_and_the_arm_follows: no chromium \
             (apt-get install chromium, or set CHROMIUM)"
        );
        return;
    };
    let duration = 40.0;
    let (report, stats, side) = with_web(
        vec![(TargetKind::Drag, duration)],
        false,
        duration,
        move |url, _scene| async move {
            let browser = launch(&exe, &url);
            let mut cdp = Cdp::page(&browser).await;
            // Wait until the page has the scene and frames.
            let deadline = Instant::now() + Duration::from_secs(30);
            let start = loop {
                let v = cdp
                    .eval(
                        "window.simView && simView.frame ? \
                           JSON.stringify({s: simView.screen(simView.frame.target), \
                           t: simView.frame.target}) : null",
                    )
                    .await;
                if let Some(s) = v.as_str() {
                    break serde_json::from_str::<Value>(s).unwrap();
                }
                assert!(Instant::now() < deadline, "the page never drew a frame");
                tokio::time::sleep(Duration::from_millis(100)).await;
            };
            tokio::time::sleep(Duration::from_secs(2)).await;
            let shot = cdp
                .call("Page.captureScreenshot", json!({"format": "png"}))
                .await;
            use base64::Engine;
            let png_bytes = base64::engine::general_purpose::STANDARD
                .decode(shot["data"].as_str().unwrap())
                .unwrap();
            std::fs::write(artifacts().join("browser-view.png"), &png_bytes).unwrap();
            let census = pixel_census(&png_bytes);
            // The drag: grab the handle, move 80 px right and 50 px up in 2 s, hold 4 s,
            // then 100 px left in 2 s, hold 4 s, release. The handle is grabbed where it is
            // now, after the page has drawn and laid out (a CI run once read it while the
            // canvas still had its default 300 × 150 size, pressed beside it and dragged the
            // camera instead).
            let grab = cdp
                .eval("JSON.stringify(simView.screen(simView.frame.target))")
                .await;
            let grab: Value = serde_json::from_str(grab.as_str().unwrap()).unwrap();
            let (x0, y0) = (grab[0].as_f64().unwrap(), grab[1].as_f64().unwrap());
            cdp.mouse("mousePressed", x0, y0).await;
            let mut path = Vec::new();
            let legs = [(80.0, -50.0), (-100.0, 0.0)];
            let (mut x, mut y) = (x0, y0);
            for (dx, dy) in legs {
                for _ in 0..40 {
                    x += dx / 40.0;
                    y += dy / 40.0;
                    cdp.mouse("mouseMoved", x, y).await;
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
                tokio::time::sleep(Duration::from_secs(4)).await;
                let v = cdp
                    .eval("JSON.stringify({t: simView.frame.target, h: simView.frame.hand})")
                    .await;
                path.push(serde_json::from_str::<Value>(v.as_str().unwrap()).unwrap());
            }
            cdp.mouse("mouseReleased", x, y).await;
            let shot = cdp
                .call("Page.captureScreenshot", json!({"format": "png"}))
                .await;
            let after = base64::engine::general_purpose::STANDARD
                .decode(shot["data"].as_str().unwrap())
                .unwrap();
            std::fs::write(artifacts().join("browser-view-dragged.png"), &after).unwrap();
            (start, census, path)
        },
    )
    .await;
    let (start, (colours, drawn, size), path) = side;
    println!("web counters: {stats:?}\n{}", report.to_text());
    println!(
        "screenshot {}x{}: {colours} colours, {:.1} % drawn; start {start}; after each leg {path:?}",
        size.0,
        size.1,
        drawn * 100.0
    );
    assert!(colours > 20 && drawn > 0.02, "the screenshot is not blank");
    assert!(
        stats.applied >= 40,
        "the drag reached the simulator: {stats:?}"
    );
    assert_eq!(stats.refused, 0, "{stats:?}");
    let p = |v: &Value| -> [f64; 3] { std::array::from_fn(|i| v[i].as_f64().unwrap()) };
    let dist = |a: [f64; 3], b: [f64; 3]| (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt();
    let t0 = p(&start["t"]);
    let t1 = p(&path[0]["t"]);
    let t2 = p(&path[1]["t"]);
    // The first leg moved the target well away; the hand was there 4 s later, and after the
    // second leg too.
    assert!(dist(t0, t1) > 0.1, "the target moved: {t0:?} → {t1:?}");
    for leg in &path {
        let d = dist(p(&leg["t"]), p(&leg["h"]));
        // Measured: 4.9 and 0.9 cm (the first point lies off the plane the arm was trained to
        // drag in), 2.0 cm for a longer second leg.
        assert!(
            d < 0.08,
            "the hand reached the dragged target within 8 cm: {d:.3} m ({leg})"
        );
    }
    // The simulator's own report: the target it ended with is where the drag left it, and the
    // hand followed the whole drag (measured: mean 1.7 cm, worst 6.3 cm, while moving).
    assert!(
        dist(report.final_target, t2) < 1e-9,
        "{:?} vs {t2:?}",
        report.final_target
    );
    let seg = &report.segments[0];
    assert!(
        seg.max_distance < 0.15,
        "worst hand-target distance {:.3} m",
        seg.max_distance
    );
    assert!(
        seg.mean_distance < 0.05,
        "mean hand-target distance {:.3} m",
        seg.mean_distance
    );
}

/// The page's controls, sent as the page sends them over the WebSocket: pause freezes the
/// robot (time goes on), reset while paused puts it back in its initial pose, a script switch
/// changes what the frames say the target does, and the model-error sliders reach the
/// simulator.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_controls_pause_reset_switch_the_script_and_set_model_error() {
    let duration = 12.0;
    let (report, stats, initial) =
        with_web(
            vec![(TargetKind::Figure8, duration)],
            false,
            duration,
            |url, _scene| async move {
                let (ws, _) = tokio_tungstenite::connect_async(ws_url(&url))
                    .await
                    .unwrap();
                let (mut tx, mut rx) = ws.split();
                // The next frame for which `want` holds (within 5 s of wall clock).
                async fn until(
                    rx: &mut (impl StreamExt<
                        Item = Result<Message, tokio_tungstenite::tungstenite::Error>,
                    > + Unpin),
                    what: &str,
                    want: impl Fn(&Value) -> bool,
                ) -> Value {
                    let end = tokio::time::Instant::now() + Duration::from_secs(5);
                    loop {
                        match tokio::time::timeout_at(end, rx.next()).await {
                            Ok(Some(Ok(Message::Text(t)))) => {
                                let v: Value = serde_json::from_str(&t).unwrap();
                                if want(&v) {
                                    return v;
                                }
                            }
                            Ok(Some(Ok(_))) => {}
                            other => panic!("no frame with {what}: {other:?}"),
                        }
                    }
                }
                // (The first message describes the scene; frames carry the links.)
                let first = until(&mut rx, "a first frame", |v| v["links"].is_array()).await;
                let initial = first["links"].clone();
                until(&mut rx, "t > 1 s", |v| v["t"].as_f64() > Some(1.0)).await;
                let send = |v: Value| Message::text(v.to_string());
                // Pause: the robot stays where it is over several frames while time advances.
                tx.send(send(json!({"type": "pause", "on": true})))
                    .await
                    .unwrap();
                let a = until(&mut rx, "paused", |v| v["paused"] == true).await;
                let t0 = a["t"].as_f64().unwrap();
                let b = until(&mut rx, "0.3 s later", |v| v["t"].as_f64() > Some(t0 + 0.3)).await;
                assert!(b["paused"] == true, "{b}");
                assert_eq!(a["links"], b["links"], "the robot moved while paused");
                assert!(
                    !near(&a["links"], &initial, 1e-3),
                    "the arm had moved before the pause"
                );
                // Reset while paused: the initial pose.
                tx.send(send(json!({"type": "reset"}))).await.unwrap();
                // (Within rounding: rapier applies a pose as a displacement from the current one.)
                until(&mut rx, "the initial pose", |v| {
                    near(&v["links"], &initial, 1e-9)
                })
                .await;
                // Resume: it moves again.
                tx.send(send(json!({"type": "pause", "on": false})))
                    .await
                    .unwrap();
                until(&mut rx, "moving again", |v| {
                    v["paused"] == false && !near(&v["links"], &initial, 1e-3)
                })
                .await;
                // The target script, switched and back.
                tx.send(send(json!({"type": "script", "kind": "circle"})))
                    .await
                    .unwrap();
                until(&mut rx, "kind circle", |v| v["kind"] == "circle").await;
                tx.send(send(json!({"type": "script", "kind": "script"})))
                    .await
                    .unwrap();
                until(&mut rx, "kind figure8", |v| v["kind"] == "figure8").await;
                // Model error from the sliders.
                tx.send(send(
                    json!({"type": "model", "stiffness": 30.0, "mass_scale": 1.1}),
                ))
                .await
                .unwrap();
                let m = until(&mut rx, "the model error", |v| {
                    v["model"]["mass_scale"].as_f64() == Some(1.1)
                })
                .await;
                let springs = m["model"]["stiffness"].as_array().unwrap();
                assert!(springs.iter().any(|s| s[1].as_f64() == Some(30.0)), "{m}");
                tx.close().await.ok();
                initial
            },
        )
        .await;
    println!("web counters: {stats:?}; report {}", report.to_text());
    assert!(initial.is_array());
    assert_eq!(stats.refused, 0, "{stats:?}");
    assert_eq!(stats.applied, 6, "every control applied once: {stats:?}");
    assert_eq!(
        report.model_error.mass_scale, 1.1,
        "the report has the last model error"
    );
}

/// Two frames' link positions agree within `tol` (m).
fn near(a: &Value, b: &Value, tol: f64) -> bool {
    let flat = |v: &Value| -> Vec<f64> {
        v.as_array()
            .into_iter()
            .flatten()
            .flat_map(|p| p.as_array().into_iter().flatten().filter_map(Value::as_f64))
            .collect()
    };
    let (a, b) = (flat(a), flat(b));
    !a.is_empty() && a.len() == b.len() && a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= tol)
}
