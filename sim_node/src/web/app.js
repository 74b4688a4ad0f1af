// sim_node's live view: a perspective drawing of the robot's link frames, the target as a
// handle dragged in the plane facing the camera, the hand's trail and a distance plot.
// Plain JS, no libraries. State frames come over the WebSocket at /ws; inputs go back as JSON.
"use strict";
const $ = (id) => document.getElementById(id);
const canvas = $("view"), ctx = canvas.getContext("2d");
const plot = $("plot"), pctx = plot.getContext("2d");
let scene = null, frame = null, ws = null;
const trail = [], dists = [];
// Camera: orbit about `center` (z up), yaw/pitch in radians, distance in metres.
const cam = { yaw: 0.6, pitch: 0.35, dist: 2.0, center: [0, 0, 0], fov: 0.8 };
let dragging = null; // "target" | "orbit"
let last = null;

const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const addv = (a, b, s) => [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };

function basis() {
  const cp = Math.cos(cam.pitch), sp = Math.sin(cam.pitch);
  const eye = addv(cam.center, [cp * Math.cos(cam.yaw), cp * Math.sin(cam.yaw), sp], cam.dist);
  const f = norm(sub(cam.center, eye));
  const r = norm(cross(f, [0, 0, 1]));
  const u = cross(r, f);
  const focal = canvas.height / (2 * Math.tan(cam.fov / 2));
  return { eye, f, r, u, focal };
}

// World point → canvas pixels (null behind the camera).
function project(p, b = basis()) {
  const d = sub(p, b.eye);
  const z = dot(d, b.f);
  if (z < 1e-3) return null;
  return [canvas.width / 2 + b.focal * dot(d, b.r) / z, canvas.height / 2 - b.focal * dot(d, b.u) / z];
}

// Canvas pixels → the point under them on the plane through `through` facing the camera.
function unproject(x, y, through, b = basis()) {
  const dir = norm(addv(addv(b.f, b.r, (x - canvas.width / 2) / b.focal), b.u, -(y - canvas.height / 2) / b.focal));
  const t = dot(sub(through, b.eye), b.f) / dot(dir, b.f);
  return addv(b.eye, dir, t);
}
// The drawing buffer at the canvas's laid-out size (the projection works in its pixels).
function fitCanvas() {
  const w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  return [w, h];
}
// For tests and the curious: `screen(p)` is where a world point is in the window (CSS pixels),
// right even before the first drawing has sized the canvas (until then it is 300 × 150).
window.simView = {
  project: (p) => project(p),
  screen: (p) => { fitCanvas(); const q = project(p), r = canvas.getBoundingClientRect(); return q && [r.left + q[0], r.top + q[1]]; },
  cam, get frame() { return frame; }, get scene() { return scene; } };

function setupScene(s) {
  scene = s;
  $("task").textContent = "sim_node · " + s.task;
  $("kname").textContent = s.stiffness_joint;
  const sel = $("script");
  sel.innerHTML = "";
  for (const k of s.scripts) { const o = document.createElement("option"); o.value = o.textContent = k; sel.appendChild(o); }
  sel.value = "script";
  const [lo, hi] = s.workspace;
  cam.center = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])];
  const size = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 0.2);
  cam.dist = 2.2 * size;
  // Look along the drag plane's normal (slightly tilted), so a drag moves the target in it.
  const n = norm(cross(s.drag_plane[0], s.drag_plane[1]));
  cam.yaw = Math.atan2(n[1], n[0]) + 0.25;
  cam.pitch = Math.min(1.45, Math.max(-1.45, Math.asin(Math.max(-1, Math.min(1, n[2]))) + 0.2));
}

function send(msg) { if (ws && ws.readyState === 1) ws.send(JSON.stringify(msg)); }

function connect() {
  ws = new WebSocket("ws://" + location.host + "/ws");
  ws.onopen = () => { $("conn").textContent = "connected"; };
  ws.onclose = () => { $("conn").textContent = "disconnected, retrying…"; setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.scene) { setupScene(m.scene); return; }
    frame = m;
    trail.push(m.hand); if (trail.length > 150) trail.shift();
    dists.push([m.t, m.distance]);
    while (dists.length && dists[0][0] < m.t - 10) dists.shift();
    numbers();
  };
}

function numbers() {
  $("t").textContent = frame.t.toFixed(1);
  $("rtf").textContent = frame.rtf.toFixed(2);
  $("dist").textContent = frame.distance.toFixed(3);
  $("kind").textContent = frame.kind;
  $("acc").textContent = frame.accepted;
  $("rej").textContent = frame.rejected;
  $("clients").textContent = frame.web.clients_now;
  $("refused").textContent = frame.web.refused;
  $("dropped").textContent = frame.web.dropped;
  $("pause").textContent = frame.paused ? "resume" : "pause";
}

function line(a, b, color, width) {
  if (!a || !b) return;
  ctx.strokeStyle = color; ctx.lineWidth = width; ctx.lineCap = "round";
  ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
}
function dotAt(p, r, color) {
  if (!p) return;
  ctx.fillStyle = color; ctx.beginPath(); ctx.arc(p[0], p[1], r, 0, 2 * Math.PI); ctx.fill();
}

function draw() {
  const [w, h] = fitCanvas();
  ctx.fillStyle = "#f4f5f7"; ctx.fillRect(0, 0, w, h);
  if (scene) {
    const b = basis();
    // Ground grid (z = 0) and the base frame's axes.
    const g = Math.max(0.5, cam.dist), step = g / 5;
    for (let i = -5; i <= 5; i++) {
      line(project([i * step, -g, 0], b), project([i * step, g, 0], b), "#dde", 1);
      line(project([-g, i * step, 0], b), project([g, i * step, 0], b), "#dde", 1);
    }
    const o = project([0, 0, 0], b);
    line(o, project([0.2, 0, 0], b), "#d33", 2);
    line(o, project([0, 0.2, 0], b), "#3a3", 2);
    line(o, project([0, 0, 0.2], b), "#33d", 2);
    // Workspace box, faint.
    const [lo, hi] = scene.workspace;
    const corner = (i) => [i & 1 ? hi[0] : lo[0], i & 2 ? hi[1] : lo[1], i & 4 ? hi[2] : lo[2]];
    for (let i = 0; i < 8; i++) for (const bit of [1, 2, 4]) if (!(i & bit)) line(project(corner(i), b), project(corner(i | bit), b), "#e4e4ee", 1);
    if (frame) {
      for (let i = 1; i < trail.length; i++) line(project(trail[i - 1], b), project(trail[i], b), "rgba(40,120,220," + (i / trail.length) + ")", 2);
      const pts = frame.links.map((p) => project(p, b));
      scene.parents.forEach((parent, i) => { if (parent !== null) line(pts[parent], pts[i], "#556", 9); });
      pts.forEach((p) => dotAt(p, 5, "#222"));
      dotAt(project(frame.hand, b), 6, "#2878dc");
      const t = project(frame.target, b);
      dotAt(t, 11, dragging === "target" ? "#ff7f0e" : "rgba(255,127,14,0.85)");
      if (t) { ctx.strokeStyle = "#a04d00"; ctx.lineWidth = 2; ctx.beginPath(); ctx.arc(t[0], t[1], 11, 0, 2 * Math.PI); ctx.stroke(); }
    }
  }
  drawPlot();
  requestAnimationFrame(draw);
}

function drawPlot() {
  const w = plot.width, h = plot.height;
  pctx.fillStyle = "#fff"; pctx.fillRect(0, 0, w, h);
  if (dists.length < 2) return;
  const t1 = dists[dists.length - 1][0], t0 = t1 - 10;
  const top = Math.max(0.05, ...dists.map((d) => d[1]));
  pctx.strokeStyle = "#2878dc"; pctx.lineWidth = 1.5; pctx.beginPath();
  dists.forEach(([t, d], i) => { const x = (t - t0) / 10 * w, y = h - 4 - d / top * (h - 16); i ? pctx.lineTo(x, y) : pctx.moveTo(x, y); });
  pctx.stroke();
  pctx.fillStyle = "#555"; pctx.fillText("hand–target (m), last 10 s; top " + top.toFixed(2), 4, 10);
}

canvas.addEventListener("mousedown", (e) => {
  fitCanvas();
  const r = canvas.getBoundingClientRect(), x = e.clientX - r.left, y = e.clientY - r.top;
  const t = frame && project(frame.target);
  dragging = t && Math.hypot(t[0] - x, t[1] - y) < 16 ? "target" : "orbit";
  last = [x, y];
  canvas.style.cursor = "grabbing";
});
window.addEventListener("mousemove", (e) => {
  if (!dragging) return;
  const r = canvas.getBoundingClientRect(), x = e.clientX - r.left, y = e.clientY - r.top;
  if (dragging === "target" && frame) {
    const p = unproject(x, y, frame.target);
    frame.target = p; // drawn at once; the simulator's clamped value comes with the next frame
    send({ type: "target", p });
  } else if (dragging === "orbit") {
    cam.yaw -= (x - last[0]) * 0.01;
    cam.pitch = Math.min(1.5, Math.max(-1.5, cam.pitch + (y - last[1]) * 0.01));
  }
  last = [x, y];
});
window.addEventListener("mouseup", () => { dragging = null; canvas.style.cursor = "grab"; });
canvas.addEventListener("wheel", (e) => { e.preventDefault(); cam.dist *= Math.exp(e.deltaY * 0.001); }, { passive: false });
$("pause").onclick = () => send({ type: "pause", on: !(frame && frame.paused) });
$("reset").onclick = () => send({ type: "reset" });
$("script").onchange = (e) => send({ type: "script", kind: e.target.value });
const model = () => {
  $("kval").textContent = $("stiffness").value;
  $("mval").textContent = Number($("mass").value).toFixed(2);
  send({ type: "model", stiffness: Number($("stiffness").value), mass_scale: Number($("mass").value) });
};
$("stiffness").oninput = model;
$("mass").oninput = model;
connect();
requestAnimationFrame(draw);
