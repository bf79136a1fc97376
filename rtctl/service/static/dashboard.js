// rtctl dashboard: plain JS and canvas, nothing loaded from outside this daemon.
// Data: /api/rig once, then /api/stream (server-sent events read with fetch, so that the token can
// go in a header when the daemon asks for it on reads). Commands: POST /api/command/NAME with the
// token in the X-Rtctl-Token header. Units arrive in SI (m, rad, Pa, mA); mm, deg and bar are shown.
"use strict";

const $ = (id) => document.getElementById(id);
const TOKEN_KEY = "rtctl-token";
const WINDOW_S = 10;          // seconds of history on the plots
const STALE_MS = 1000;        // no frame for this long: the state badge says so
const DEG = 180 / Math.PI;

// What tests and the curious can read: frames received, plot redraws, measured update rate.
const stats = { frames: 0, rows: 0, drawn: 0, rateHz: 0, lastFrameMs: 0, statusFrames: 0, errors: 0 };
window.rtctl = stats;

let token = sessionStorage.getItem(TOKEN_KEY) || "";
(function tokenFromHash() {  // http://host:port/#token=...  (a fragment never reaches a server)
  const m = location.hash.match(/token=([^&]+)/);
  if (m) {
    token = decodeURIComponent(m[1]);
    sessionStorage.setItem(TOKEN_KEY, token);
    history.replaceState(null, "", location.pathname + location.search);
  }
})();
function authHeaders() { return token ? { "X-Rtctl-Token": token } : {}; }

function message(text, kind) {
  const el = $("message");
  el.textContent = text;
  el.className = "message" + (kind ? " " + kind : "");
}
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

// ---- strip charts ------------------------------------------------------------------------------
const COLORS = ["#2563eb", "#dc2626", "#16a34a", "#9333ea", "#ea580c", "#0891b2"];

class Strip {
  // series: [{label, color, dash}]; push(t, values) appends one sample of every series.
  constructor(canvas, series, cap, minSpan) {
    this.c = canvas; this.g = canvas.getContext("2d"); this.series = series; this.minSpan = minSpan;
    this.cap = cap; this.n = 0; this.head = 0;
    this.t = new Float64Array(cap);
    this.v = series.map(() => new Float64Array(cap));
  }
  push(t, values) {
    const i = this.head;
    this.t[i] = t;
    for (let k = 0; k < values.length; k++) this.v[k][i] = values[k];
    this.head = (i + 1) % this.cap;
    if (this.n < this.cap) this.n++;
  }
  clear() { this.n = 0; this.head = 0; }
  draw() {
    const g = this.g, W = this.c.width, H = this.c.height, L = 52, R = 70, T = 6, B = 18;
    g.clearRect(0, 0, W, H);
    if (this.n < 2) return;
    const cap = this.cap, first = (this.head - this.n + cap) % cap;
    const tEnd = this.t[(this.head - 1 + cap) % cap], tStart = tEnd - WINDOW_S;
    let lo = Infinity, hi = -Infinity;
    for (let k = 0; k < this.v.length; k++) {
      const v = this.v[k];
      for (let j = 0; j < this.n; j++) {
        const i = (first + j) % cap;
        if (this.t[i] < tStart) continue;
        const x = v[i];
        if (Number.isFinite(x)) { if (x < lo) lo = x; if (x > hi) hi = x; }
      }
    }
    if (!Number.isFinite(lo)) return;
    if (hi - lo < this.minSpan) { const m = (hi + lo) / 2; lo = m - this.minSpan / 2; hi = m + this.minSpan / 2; }
    else { const pad = 0.08 * (hi - lo); lo -= pad; hi += pad; }
    const X = (t) => L + (t - tStart) / WINDOW_S * (W - L - R);
    const Y = (y) => T + (hi - y) / (hi - lo) * (H - T - B);
    // grid and axes
    g.strokeStyle = "#e5e7eb"; g.lineWidth = 1; g.fillStyle = "#6b7280"; g.font = "10px sans-serif";
    g.textAlign = "right"; g.textBaseline = "middle";
    for (let k = 0; k <= 4; k++) {
      const y = lo + (hi - lo) * k / 4, py = Y(y);
      g.beginPath(); g.moveTo(L, py); g.lineTo(W - R, py); g.stroke();
      g.fillText(fmtAxis(y, hi - lo), L - 4, py);
    }
    g.textAlign = "center"; g.textBaseline = "top";
    for (let s = Math.ceil(tStart); s <= tEnd; s += 2) {
      const px = X(s);
      g.beginPath(); g.moveTo(px, T); g.lineTo(px, H - B); g.stroke();
      g.fillText(s.toFixed(0) + " s", px, H - B + 3);
    }
    // lines: a reference (``dash``) as a broad pale band under the measured line of its colour
    // (cheaper to draw than a dashed line)
    for (let pass = 0; pass < 2; pass++) for (let k = 0; k < this.v.length; k++) {
      const s = this.series[k], v = this.v[k];
      if (!!s.dash !== (pass === 0)) continue;
      g.strokeStyle = s.color; g.lineWidth = s.dash ? 4 : 1.3; g.globalAlpha = s.dash ? 0.3 : 1;
      g.beginPath();
      let pen = false;
      for (let j = 0; j < this.n; j++) {
        const i = (first + j) % cap;
        if (this.t[i] < tStart || !Number.isFinite(v[i])) { pen = false; continue; }
        const px = X(this.t[i]), py = Y(v[i]);
        if (pen) g.lineTo(px, py); else { g.moveTo(px, py); pen = true; }
      }
      g.stroke();
    }
    g.globalAlpha = 1;
    // legend: solid series only (a dashed one is the reference of the solid one of the same colour)
    g.textAlign = "left"; g.textBaseline = "middle"; g.font = "11px sans-serif";
    let row = 0;
    for (let k = 0; k < this.series.length; k++) {
      const s = this.series[k];
      if (s.dash) continue;
      const py = T + 8 + row * 14; row++;
      g.fillStyle = s.color; g.fillRect(W - R + 8, py - 2, 12, 4);
      g.fillStyle = "#374151"; g.fillText(s.label, W - R + 24, py);
    }
  }
}

function fmtAxis(y, span) {
  const d = span >= 50 ? 0 : span >= 5 ? 1 : span >= 0.5 ? 2 : 3;
  return y.toFixed(d);
}

// ---- the rig view ------------------------------------------------------------------------------
const view = { az: -0.6, el: 0.35 };

function rotation(r, p, y) {  // R = Rz(yaw) Ry(pitch) Rx(roll), as the controller's model
  const cr = Math.cos(r), sr = Math.sin(r), cp = Math.cos(p), sp = Math.sin(p), cy = Math.cos(y), sy = Math.sin(y);
  return [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
          [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
          [-sp, cp * sr, cp * cr]];
}

function strokeColor(f) {  // 0: fully retracted (blue), 0.5: mid (green), 1: fully extended (red)
  const x = Math.min(1, Math.max(0, f));
  return `hsl(${(240 * (1 - x)).toFixed(0)}, 80%, 42%)`;
}

function drawRig(pose, lengths) {
  const c = $("rig"), g = c.getContext("2d"), W = c.width, H = c.height;
  g.clearRect(0, 0, W, H);
  if (!rig) return;
  const R = rotation(pose[3], pose[4], pose[5]);
  const up = rig.upper_joints_m.map((a) => [
    R[0][0] * a[0] + R[0][1] * a[1] + R[0][2] * a[2] + pose[0],
    R[1][0] * a[0] + R[1][1] * a[1] + R[1][2] * a[2] + pose[1],
    R[2][0] * a[0] + R[2][1] * a[1] + R[2][2] * a[2] + pose[2]]);
  const lo = rig.lower_joints_m;
  const ca = Math.cos(view.az), sa = Math.sin(view.az), ce = Math.cos(view.el), se = Math.sin(view.el);
  const zMid = lo[0][2] / 2;
  const scale = Math.min(W, H) / 3.3;
  const P = (p) => {
    const x1 = p[0] * ca - p[1] * sa, y1 = p[0] * sa + p[1] * ca, z = p[2] - zMid;
    return [W / 2 + scale * x1, H / 2 - scale * (z * ce + y1 * se)];
  };
  const poly = (pts, fill, stroke) => {
    g.beginPath();
    pts.forEach((p, i) => { const q = P(p); if (i) g.lineTo(q[0], q[1]); else g.moveTo(q[0], q[1]); });
    g.closePath(); g.fillStyle = fill; g.fill(); g.strokeStyle = stroke; g.lineWidth = 1.5; g.stroke();
  };
  // base: the lower joints in order round the hexagon, and the x axis
  poly(lo, "rgba(107,114,128,0.25)", "#4b5563");
  const o = P([0, 0, lo[0][2]]), ax = P([0.6, 0, lo[0][2]]);
  g.strokeStyle = "#9ca3af"; g.setLineDash([3, 3]); g.beginPath(); g.moveTo(o[0], o[1]); g.lineTo(ax[0], ax[1]); g.stroke();
  g.setLineDash([]); g.fillStyle = "#6b7280"; g.font = "11px sans-serif"; g.fillText("x", ax[0] + 3, ax[1]);
  // legs
  const span = rig.length_max_m - rig.length_min_m;
  for (let i = 0; i < 6; i++) {
    const f = (lengths[i] - rig.length_min_m) / span;
    const a = P(lo[i]), b = P(up[i]);
    g.strokeStyle = strokeColor(f); g.lineWidth = 7; g.lineCap = "round";
    g.beginPath(); g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); g.stroke();
    g.fillStyle = "#111827"; g.font = "bold 12px sans-serif"; g.textAlign = "center"; g.textBaseline = "middle";
    const m = [(a[0] * 0.6 + b[0] * 0.4) + 10, (a[1] * 0.6 + b[1] * 0.4)];
    g.fillText(String(i), m[0], m[1]);
  }
  // platform
  poly(up, "rgba(37,99,235,0.30)", "#1d4ed8");
  // stroke colour bar
  const bx = 12, by = H - 22, bw = 150;
  for (let k = 0; k < bw; k++) { g.fillStyle = strokeColor(k / bw); g.fillRect(bx + k, by, 1, 8); }
  g.fillStyle = "#374151"; g.font = "10px sans-serif"; g.textAlign = "left"; g.textBaseline = "top";
  g.fillText("stroke used: 0 %", bx, by + 10); g.textAlign = "right"; g.fillText("100 %", bx + bw, by + 10);
  g.textAlign = "left";
}

// ---- data --------------------------------------------------------------------------------------
let rig = null, col = {}, plots = {}, latest = null;
const ms = (v) => (v * 1000);

function setupPlots() {
  const cap = Math.ceil(WINDOW_S / rig.row_period_s) + 16;
  const six = (labels, dash) => labels.map((l, i) => ({ label: l, color: COLORS[i % 6], dash }));
  const ref3 = (labels) => six(labels, false).concat(six(labels, true));
  // the least span of each y axis (mm, deg, mm, bar, mA): sensor noise is not drawn as motion
  plots.trans = new Strip($("plot-trans"), ref3(["x", "y", "z"]), cap, 10);
  plots.rot = new Strip($("plot-rot"), ref3(["roll", "pitch", "yaw"]), cap, 0.5);
  plots.len = new Strip($("plot-len"), six(["0", "1", "2", "3", "4", "5"]), cap, 10);
  plots.prs = new Strip($("plot-prs"), six(["0", "1", "2", "3", "4", "5"]), cap, 5);
  plots.cur = new Strip($("plot-cur"), six(["0", "1", "2", "3", "4", "5"]), cap, 2);
  let k = 0;
  for (const [name, width] of rig.columns) { col[name] = k; k += width; }
}

function addRow(r) {
  const t = r[col.t_s], p = col.pose, q = col.ref_pose, l = col.meas_lengths_m, pr = col.pressures_pa, c = col.currents_ma;
  plots.trans.push(t, [ms(r[p]), ms(r[p + 1]), ms(r[p + 2]), ms(r[q]), ms(r[q + 1]), ms(r[q + 2])]);
  plots.rot.push(t, [r[p + 3] * DEG, r[p + 4] * DEG, r[p + 5] * DEG, r[q + 3] * DEG, r[q + 4] * DEG, r[q + 5] * DEG]);
  plots.len.push(t, [0, 1, 2, 3, 4, 5].map((i) => ms(r[l + i])));
  plots.prs.push(t, [0, 1, 2, 3, 4, 5].map((i) => r[pr + i] / 1e5));
  plots.cur.push(t, [0, 1, 2, 3, 4, 5].map((i) => r[c + i]));
}

function fmt(v, d) { return (v === null || v === undefined || !Number.isFinite(v)) ? "-" : v.toFixed(d); }

function showNumbers(r) {
  const p = col.pose, q = col.ref_pose, l = col.meas_lengths_m, pr = col.pressures_pa, c = col.currents_ma;
  const span = rig.length_max_m - rig.length_min_m;
  for (let i = 0; i < 6; i++) {
    const f = i < 3 ? (v) => fmt(ms(v), 1) : (v) => fmt(v * DEG, 3);
    $("pose-" + i).textContent = f(r[p + i]);
    $("ref-" + i).textContent = f(r[q + i]);
    $("len-" + i).textContent = fmt(ms(r[l + i]), 1);
    const s = $("str-" + i);
    s.textContent = fmt(100 * (r[l + i] - rig.length_min_m) / span, 1);
    s.style.color = strokeColor((r[l + i] - rig.length_min_m) / span);
    $("prs-" + i).textContent = fmt(r[pr + i] / 1e5, 1);
    $("cur-" + i).textContent = fmt(r[c + i], 2);
  }
}

function kvTable(el, obj) {
  el.replaceChildren();
  for (const [k, v] of Object.entries(obj || {})) {
    if (v !== null && typeof v === "object") continue;
    const tr = document.createElement("tr"), th = document.createElement("th"), td = document.createElement("td");
    th.textContent = k.replace(/_/g, " ");
    td.textContent = typeof v === "number" ? (Number.isInteger(v) ? String(v) : v.toFixed(1)) : String(v);
    tr.append(th, td); el.append(tr);
  }
}

function showTiming(timing) {
  const el = $("timing");
  el.replaceChildren();
  const head = document.createElement("tr");
  for (const h of ["", "p50", "p99", "p99.9", "max"]) { const th = document.createElement("th"); th.textContent = h; head.append(th); }
  el.append(head);
  for (const key of ["lateness_us", "compute_us", "control_compute_us"]) {
    const d = timing[key];
    if (!d) continue;
    const tr = document.createElement("tr"), th = document.createElement("th");
    th.textContent = key.replace(/_us$/, "").replace(/_/g, " ");
    tr.append(th);
    for (const p of ["p50", "p99", "p99.9", "max"]) { const td = document.createElement("td"); td.textContent = fmt(d[p], 0); tr.append(td); }
    el.append(tr);
  }
  for (const key of ["overruns", "skipped_periods", "compute_overruns", "max_consecutive_overruns", "cycles"]) {
    if (!(key in timing)) continue;
    const tr = document.createElement("tr"), th = document.createElement("th"), td = document.createElement("td");
    th.textContent = key.replace(/_/g, " "); td.colSpan = 4; td.textContent = String(timing[key]);
    if (key === "overruns" && timing[key] > 0) td.className = "bad-text";
    tr.append(th, td); el.append(tr);
  }
}

// The hydraulic power unit as the executive sees it (the same on the simulated rig and over a bridge of
// protocol v2): supply, oil, the two outputs, the safety chain's contacts, and how the platform came down.
const POWER_INPUTS = {ESTOP_LOOP_CLOSED: "e-stop loop", GATE_CLOSED: "gate", RUN_KEY: "run key",
  PUMP_RUNNING: "pump contactor", FILTER_OK: "filter", OIL_TEMP_OK: "oil thermostat"};
function showPowerUnit(pu) {
  const el = $("power");
  if (!pu || !pu.io) {
    kvTable(el, {"power-unit I/O": "none", "dump valve": pu ? pu.dump_valve : "-"});
    $("power-down").textContent = "";
    return;
  }
  const row = {"supply": pu.supply_pa === null ? "-" : (pu.supply_pa / 1e5).toFixed(1),
               "oil": pu.oil_temperature_c === null ? "-" : pu.oil_temperature_c.toFixed(1),
               "pump": pu.pump_run ? "run" : "off",
               "dump valve": pu.dump_closed ? "closed (energised)" : "open"};
  for (const [k, name] of Object.entries(POWER_INPUTS)) row[name] = pu.inputs && pu.inputs[k] ? "ok" : "OPEN";
  kvTable(el, row);
  for (const tr of el.querySelectorAll("td")) if (tr.textContent === "OPEN") tr.className = "bad-text";
  $("power-down").textContent = (pu.came_down && pu.came_down.length) ? pu.came_down[pu.came_down.length - 1] : "";
}

function showStatus(answer) {
  stats.statusFrames++;
  if (!answer.ok) { $("fault-cause").textContent = answer.error || "status unavailable"; return; }
  const st = answer.status, svc = answer.service || {};
  showTiming(st.timing || {});
  kvTable($("health"), st.health);
  kvTable($("host"), svc.host_stream || { "host stream": "off" });
  const s = {};
  for (const [name, counters] of Object.entries(svc)) {
    if (name === "host_stream" || typeof counters !== "object") continue;
    for (const [k, v] of Object.entries(counters)) {  // non-zero counters only, and the stream's own
      if (typeof v === "number" && (v !== 0 || k === "stream_clients_now")) s[name.replace("control_socket", "socket") + " " + k] = v;
    }
  }
  kvTable($("service"), s);
  $("backend").textContent = st.backend || "-";
  const link = {};   // the bridge's start-up link probe: round trip and the read budget it was checked against
  for (const k of ["rtt_p50_us", "rtt_p99_us", "read_budget_ms"]) if (st.link && k in st.link) link[k] = st.link[k];
  kvTable($("link"), link);
  showPowerUnit(st.power_unit);
  $("calibration").textContent = st.calibration || (svc.daemon && svc.daemon.calibration) || "none";
  $("warnings").textContent = (st.warnings && st.warnings.length) ? st.warnings.join("; ") : "none";
}

function showState(f) {
  const el = $("state");
  el.textContent = f.state + (f.settled && f.state !== "ENGAGED" ? " (settled)" : "");
  el.dataset.state = f.state;
  $("faults").textContent = f.faults && f.faults.length ? f.faults.join(", ") : "none";
  $("fault-cause").textContent = f.fault_cause || "none";
}

// A frame only stores its data; drawing is a task queued behind the frames already received, so a
// browser that falls behind draws the newest data once rather than every frame it missed (not
// requestAnimationFrame: a busy compositor would hold the drawing back to its own rate).
const frameTimes = [];
let pending = null, pendingStatus = null, dirty = false;
function onFrame(f) {
  const now = performance.now();
  stats.frames++; stats.lastFrameMs = now;
  frameTimes.push(now);
  while (frameTimes.length && frameTimes[0] < now - 2000) frameTimes.shift();
  stats.rateHz = frameTimes.length > 1 ? 1000 * (frameTimes.length - 1) / (now - frameTimes[0]) : 0;
  const rows = f.rows || [];
  for (const r of rows) addRow(r);
  stats.rows += rows.length;
  if (rows.length) latest = rows[rows.length - 1];
  pending = f;
  if (f.status) pendingStatus = f.status;
  if (!dirty && !document.hidden) { dirty = true; setTimeout(render, 0); }
}

function render() {
  dirty = false;
  const f = pending;
  $("rate").textContent = stats.rateHz.toFixed(1);
  $("frames").textContent = String(stats.frames);
  $("conn").textContent = "live";
  if (f && f.state) showState(f);
  if (pendingStatus) { showStatus(pendingStatus); pendingStatus = null; }
  if (latest) {
    showNumbers(latest);
    drawRig(latest.slice(col.pose, col.pose + 6), latest.slice(col.meas_lengths_m, col.meas_lengths_m + 6));
  } else if (f && f.pose) {
    drawRig(f.pose, [0, 0, 0, 0, 0, 0]);
  }
  for (const p of Object.values(plots)) p.draw();
  stats.drawn++;
}

function handleEvent(text) {
  let data = "", type = "message";
  for (const line of text.split("\n")) {
    if (line.startsWith("data: ")) data += line.slice(6);
    else if (line.startsWith("event: ")) type = line.slice(7);
  }
  if (!data) return;
  const f = JSON.parse(data);
  if (type === "error") { stats.errors++; message("stream: " + f.error, "bad"); return; }
  onFrame(f);
}

async function stream() {
  for (;;) {
    try {
      const r = await fetch("/api/stream", { headers: authHeaders(), cache: "no-store" });
      if (!r.ok) {
        const body = await r.json().catch(() => ({}));
        message(`stream: HTTP ${r.status}: ${body.error || ""}`, "bad");
      } else {
        $("conn").textContent = "live";
        const reader = r.body.getReader(), dec = new TextDecoder();
        let buf = "";
        for (;;) {
          const { value, done } = await reader.read();
          if (done) break;
          buf += dec.decode(value, { stream: true });
          let i;
          while ((i = buf.indexOf("\n\n")) >= 0) { handleEvent(buf.slice(0, i)); buf = buf.slice(i + 2); }
        }
      }
    } catch (e) {
      stats.errors++;
    }
    $("conn").textContent = "reconnecting";
    await sleep(1000);
  }
}

setInterval(() => {  // a stream that stopped must not look live
  if (stats.lastFrameMs && performance.now() - stats.lastFrameMs > STALE_MS) {
    const el = $("state");
    el.dataset.state = "STALE";
    el.textContent = "NO DATA";
    $("conn").textContent = "no data for " + ((performance.now() - stats.lastFrameMs) / 1000).toFixed(1) + " s";
    stats.rateHz = 0; $("rate").textContent = "0.0";
  }
}, 250);

// ---- commands ----------------------------------------------------------------------------------
async function command(name) {
  if (!token) { message(`${name}: set the token first (commands need it; see docs/dashboard.md)`, "bad"); return; }
  let answer = {}, status = 0;
  try {
    const r = await fetch("/api/command/" + name, { method: "POST", headers: authHeaders() });
    status = r.status;
    answer = await r.json();
  } catch (e) {
    message(`${name}: ${e}`, "bad"); return;
  }
  if (answer.ok) message(`${name}: accepted${answer.detail ? " (" + answer.detail + ")" : ""}`, "good");
  else message(`${name}: refused (HTTP ${status}): ${answer.error || "no reason given"}`, "bad");
}

for (const b of document.querySelectorAll(".buttons button")) b.addEventListener("click", () => command(b.dataset.cmd));
$("token").value = token ? "********" : "";
$("token-set").addEventListener("click", () => {
  const v = $("token").value.trim();
  if (v && v !== "********") { token = v; sessionStorage.setItem(TOKEN_KEY, token); $("token").value = "********"; message("token set for this tab", "good"); }
});

// ---- motion cueing (the MDA washout's parameters; a change is a smooth hand-over in the daemon) ----
async function loadCueing() {
  const r = await fetch("/api/cueing", { headers: authHeaders(), cache: "no-store" });
  const body = await r.json();
  if (!r.ok || !body.ok) return;
  const t = $("cueing");
  t.textContent = "";
  for (const [name, value] of Object.entries(body.cueing.params)) {
    if (name === "gravity_mps2") continue;
    const tr = document.createElement("tr");
    const th = document.createElement("th"); th.textContent = name;
    const td = document.createElement("td");
    const input = document.createElement("input");
    input.id = "cueing-" + name; input.dataset.name = name;
    input.value = Array.isArray(value) ? value.map((v) => +v.toPrecision(4)).join(", ") : String(+(+value).toPrecision(4));
    input.dataset.initial = input.value;
    td.appendChild(input); tr.appendChild(th); tr.appendChild(td); t.appendChild(tr);
  }
  $("cueing-panel").hidden = false;
}

async function applyCueing() {
  if (!token) { message("cueing: set the token first (changes need it; see docs/dashboard.md)", "bad"); return; }
  const set = {};
  for (const input of document.querySelectorAll("#cueing input")) {
    if (input.value === input.dataset.initial) continue;
    const parts = input.value.split(",").map((x) => Number(x.trim()));
    set[input.dataset.name] = parts.length > 1 ? parts : parts[0];
  }
  if (!Object.keys(set).length) { message("cueing: nothing changed", "good"); return; }
  let answer = {}, status = 0;
  try {
    const r = await fetch("/api/cueing", { method: "POST", headers: { ...authHeaders(), "Content-Type": "application/json" },
                                           body: JSON.stringify({ set }) });
    status = r.status; answer = await r.json();
  } catch (e) { message(`cueing: ${e}`, "bad"); return; }
  if (answer.ok) { message(`cueing: handing over to ${Object.keys(set).join(", ")}`, "good"); loadCueing(); }
  else message(`cueing: refused (HTTP ${status}): ${answer.error || "no reason given"}`, "bad");
}
$("cueing-apply").addEventListener("click", applyCueing);

// drag to turn the rig view
(function dragView() {
  const c = $("rig");
  let x0 = null, y0 = null;
  c.addEventListener("pointerdown", (e) => { x0 = e.clientX; y0 = e.clientY; c.setPointerCapture(e.pointerId); });
  c.addEventListener("pointermove", (e) => {
    if (x0 === null) return;
    view.az += (e.clientX - x0) * 0.01; view.el = Math.max(-0.2, Math.min(1.4, view.el + (e.clientY - y0) * 0.01));
    x0 = e.clientX; y0 = e.clientY;
    if (latest) drawRig(latest.slice(col.pose, col.pose + 6), latest.slice(col.meas_lengths_m, col.meas_lengths_m + 6));
  });
  c.addEventListener("pointerup", () => { x0 = null; });
})();

async function main() {
  for (;;) {
    try {
      const r = await fetch("/api/rig", { headers: authHeaders(), cache: "no-store" });
      const body = await r.json();
      if (r.ok) { rig = body; break; }
      message(`HTTP ${r.status}: ${body.error || ""}`, "bad");
    } catch (e) {
      message("cannot reach the daemon: " + e, "bad");
    }
    await sleep(2000);
  }
  $("rig-id").textContent = rig.rig_id || "";
  if (rig.cueing) loadCueing().catch((e) => message("cueing: " + e, "bad"));
  setupPlots();
  stream();
}
main();
