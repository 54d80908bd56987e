// ctr-stent operator console (served by ctr_console.server). The token, when the console needs one, comes
// from the page's own URL (?token=...) and goes with every request; nothing here decides what the robot may do.
"use strict";
const token = new URLSearchParams(location.search).get("token") || "";
const headers = {"Content-Type": "application/json"};
if (token) headers["X-Console-Token"] = token;
const $ = (id) => document.getElementById(id);
const view = $("view"), drag = $("drag");
let ws = null, last = null, frames = 0;
// the picture's own size [px], kept from the last decoded frame (naturalWidth is 0 while the next one decodes)
window.frameSize = null;
view.addEventListener("load", () => { window.frameSize = [view.naturalWidth, view.naturalHeight]; });
const picture = (r) => window.frameSize || [r.width, r.height];

async function post(path, body) {
  try {
    const r = await fetch(path, {method: "POST", headers, body: JSON.stringify(body || {})});
    const a = await r.json();
    $("answer").textContent = (a.accepted ? "accepted: " : "refused: ") + (a.message || a.error || r.status);
    return a;
  } catch (e) { $("answer").textContent = "request failed: " + e; return null; }
}

function connect() {
  const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws" +
              (token ? "?token=" + encodeURIComponent(token) : "");
  ws = new WebSocket(url);
  ws.binaryType = "blob";
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") { const m = JSON.parse(ev.data); if (!m.error) show(m); else $("answer").textContent = m.error; return; }
    const old = view.src;
    view.src = URL.createObjectURL(ev.data);
    view.dataset.frames = String(++frames);
    if (old) URL.revokeObjectURL(old);
  };
  ws.onclose = () => { banner(["console: stream closed, reconnecting"]); setTimeout(connect, 1000); };
}

function banner(items) {
  const b = $("stale");
  b.hidden = items.length === 0;
  b.textContent = items.length ? "STALE INPUT: " + items.join("; ") : "";
}

const mm = (v) => (v === null || v === undefined) ? "-" : (v * 1e3).toFixed(3) + " mm";
function show(s) {
  last = s;
  banner(s.stale);
  const c = s.controller || {};
  $("mode").textContent = c.mode_name ? c.mode_name + (c.fault ? " (" + c.fault + ")" : "") : "no controller state";
  $("loop").textContent = c.loop_rate !== undefined ?
      c.loop_rate.toFixed(0) + " Hz, p99 " + (c.loop_period_p99 * 1e3).toFixed(2) + " ms" : "-";
  $("stent").textContent = mm(s.stent_pusher);
  $("inserted").textContent = mm(s.inserted_length);
  // x_T is known here only when this console's operator set it; ADVANCE shows that another operator (the demo's
  // scripted one, a teleop) has given the controller one
  $("xt").textContent = s.vessel_direction ?
      "(" + s.vessel_direction.map((v) => v.toFixed(3)).join(", ") + ")" :
      (c.mode_name === "ADVANCE" ? "another operator's (in ADVANCE); drag to set yours" :
       "not set here: drag along the vessel");
  const d = s.dropped || {};
  $("dropped").textContent = Object.keys(d).length ? Object.entries(d).map(([k, v]) => k + " " + v).join(", ") : "0";
  const f = s.force, full = Math.max(f.limit * 1.5, (f.band ? f.band[1] : 0) * 1.1), x = (v) => 300 * v / full;
  $("g-limit").setAttribute("x", x(f.limit) - 1);
  if (f.valid) {
    $("g-band").setAttribute("x", x(f.band[0])); $("g-band").setAttribute("width", x(f.band[1] - f.band[0]));
    $("g-est").setAttribute("x", x(f.magnitude) - 1);
    $("force").textContent = (f.magnitude * 1e3).toFixed(2) + " mN, 95 % [" + (f.band[0] * 1e3).toFixed(2) + ", " +
        (f.band[1] * 1e3).toFixed(2) + "] mN, bound " + (f.bound * 1e3).toFixed(2) + " / limit " +
        (f.limit * 1e3).toFixed(1) + " mN (" + f.reason + ")";
  } else {
    $("g-band").setAttribute("width", 0);
    $("force").textContent = "no estimate: " + f.reason + " (limit " + (f.limit * 1e3).toFixed(1) + " mN)";
  }
  const ol = $("events");
  ol.replaceChildren(...s.events.slice().reverse().map((e) => {
    const li = document.createElement("li"); li.className = e.kind; li.textContent = e.kind + ": " + e.text; return li;
  }));
  drawPath(s.tip_path);
  drawOverlay(s.overlay);
}

// vision's observation over the frame, in picture pixels (ctr_console.overlay); the canvas is the picture's size
function drawOverlay(o) {
  const cv = $("overlay"), g = cv.getContext("2d");
  if (window.frameSize && cv.width !== window.frameSize[0]) [cv.width, cv.height] = window.frameSize;
  g.clearRect(0, 0, cv.width, cv.height);
  if (!o) return;
  g.lineWidth = 1.5;
  const line = (pts, colour) => { g.strokeStyle = colour; g.beginPath();
    pts.forEach((p, i) => (i ? g.lineTo(p[0], p[1]) : g.moveTo(p[0], p[1]))); g.stroke(); };
  const ring = (p, colour) => { g.strokeStyle = colour; g.beginPath(); g.arc(p[0], p[1], 5, 0, 2 * Math.PI); g.stroke(); };
  if (o.centerline) line(o.centerline, "#ff0");
  if (o.x_t) line(o.x_t, "#f0f");
  if (o.exit) ring(o.exit, "#0c0");
  if (o.tip) ring(o.tip, "#f33");
  if (o.tip_reference) { const [u, v] = o.tip_reference;
    line([[u - 7, v], [u + 7, v]], "#0ff"); line([[u, v - 7], [u, v + 7]], "#0ff"); }
}

function drawPath(p) {
  const cv = $("path"), g = cv.getContext("2d");
  g.clearRect(0, 0, cv.width, cv.height);
  if (!p || p.length < 2) return;
  const xs = p.map((q) => q[0]), ys = p.map((q) => q[1]);
  const x0 = Math.min(...xs), y0 = Math.min(...ys);
  const span = Math.max(Math.max(...xs) - x0, Math.max(...ys) - y0, 0.5e-3), k = (cv.height - 20) / span;
  g.strokeStyle = "#fc3"; g.beginPath();
  p.forEach((q, i) => { const u = 10 + (q[0] - x0) * k, v = cv.height - 10 - (q[1] - y0) * k;
    if (i) g.lineTo(u, v); else g.moveTo(u, v); });
  g.stroke();
  g.fillStyle = "#aaa"; g.fillText("tip path (W0), " + (span * 1e3).toFixed(2) + " mm across", 8, 12);
}

// --- controls -------------------------------------------------------------------------------------------
document.querySelectorAll("[data-mode]").forEach((b) =>
  b.addEventListener("click", () => post("/api/mode", {mode: b.dataset.mode})));
$("auto").addEventListener("click", () => post("/api/auto_orient"));
$("estop").addEventListener("click", () => post("/api/estop", {value: true}));
$("release").addEventListener("click", () => {
  if (confirm("Release the e-stop? The controller stays in FAULT until you press IDLE.")) post("/api/estop", {value: false});
});

// --- vessel line: drag on the view; picture pixels = element pixels scaled to the image's own size -----------
let dragStart = null;
function imagePoint(ev) {
  const r = drag.getBoundingClientRect(), [w, h] = picture(r);
  return [(ev.clientX - r.left) * w / r.width, (ev.clientY - r.top) * h / r.height];
}
function drawDrag(a, b) {
  drag.width = drag.clientWidth; drag.height = drag.clientHeight;
  const g = drag.getContext("2d"); g.clearRect(0, 0, drag.width, drag.height);
  if (!a) return;
  const [w, h] = picture({width: drag.width, height: drag.height}), sx = drag.width / w, sy = drag.height / h;
  g.strokeStyle = "#f0f"; g.lineWidth = 2; g.beginPath();
  g.moveTo(a[0] * sx, a[1] * sy); g.lineTo(b[0] * sx, b[1] * sy); g.stroke();
}
drag.addEventListener("mousedown", (ev) => { dragStart = imagePoint(ev); });
drag.addEventListener("mousemove", (ev) => { if (dragStart) drawDrag(dragStart, imagePoint(ev)); });
drag.addEventListener("mouseup", (ev) => {
  if (!dragStart) return;
  const a = dragStart, b = imagePoint(ev); dragStart = null;
  post("/api/vessel", {start: a, end: b}).then(() => setTimeout(() => drawDrag(null), 1500));
});

// --- deadman-gated jog: keyboard and the Gamepad API ------------------------------------------------------
const KEYS = {ArrowRight: ["stage_x", 1], ArrowLeft: ["stage_x", -1], ArrowUp: ["stage_y", 1],
  ArrowDown: ["stage_y", -1], PageUp: ["stage_z", 1], PageDown: ["stage_z", -1], KeyQ: ["angle", 1],
  KeyE: ["angle", -1], KeyW: ["feed", 1], KeyS: ["feed", -1], KeyR: ["stent", 1], KeyF: ["stent", -1]};
const held = new Set();
let keyDeadman = false, sentDeadman = false;
function gamepad() {
  const pads = navigator.getGamepads ? Array.from(navigator.getGamepads()).filter((p) => p) : [];
  for (const p of pads) {
    const pressed = (i) => p.buttons[i] && p.buttons[i].pressed, val = (i) => p.buttons[i] ? p.buttons[i].value : 0;
    const ax = (i) => (p.axes[i] !== undefined && Math.abs(p.axes[i]) > 0.08) ? p.axes[i] : 0;
    if (pressed(4) || pressed(5))
      return {stage_x: ax(0), stage_y: -ax(1), angle: -ax(2), feed: -ax(3), stent: val(7) - val(6)};
  }
  return null;
}
function jogTick() {
  const pad = gamepad();
  const deadman = keyDeadman || pad !== null;
  const axes = {stage_x: 0, stage_y: 0, stage_z: 0, angle: 0, feed: 0, stent: 0};
  if (pad) Object.assign(axes, pad);
  for (const code of held) { const [c, s] = KEYS[code]; axes[c] = Math.max(-1, Math.min(1, axes[c] + s)); }
  $("deadman").textContent = deadman ? "HELD" : "released";
  if ((deadman || sentDeadman) && ws && ws.readyState === WebSocket.OPEN) {
    ws.send(JSON.stringify({type: "jog", deadman, axes: deadman ? axes : {}}));
    sentDeadman = deadman;
  }
}
function key(ev, down) {
  if (!down) window.lastKeyUp = (performance.timeOrigin + performance.now()) / 1000;   // [s] since the epoch
  if (ev.code === "Space") { keyDeadman = down; ev.preventDefault(); jogTick(); return; }
  if (KEYS[ev.code]) { if (down) held.add(ev.code); else held.delete(ev.code); ev.preventDefault(); jogTick(); }
}
window.addEventListener("keydown", (ev) => { if (!ev.repeat) key(ev, true); else if (KEYS[ev.code] || ev.code === "Space") ev.preventDefault(); });
window.addEventListener("keyup", (ev) => key(ev, false));
window.addEventListener("blur", () => { keyDeadman = false; held.clear(); jogTick(); });
setInterval(jogTick, 25);   // the Gamepad API has no events for axes: polled at 40 Hz, sent while held
connect();
