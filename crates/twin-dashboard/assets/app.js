// The plate twin's live page: one WebSocket (/ws) brings a greeting (session
// facts, alarms, recent history), then per-frame figures (JSON) and images
// (binary: kind u8, 0, width u16, height u16, 0 u16, t f64, then u16
// centikelvin pixels). Everything is drawn here on canvases; nothing is
// ever sent back (the page is read-only).
"use strict";
const N = 16;
const st = { session: null, rows: [], cmds: [], alarms: [], last: null, cam: null, twin: null,
  ended: false, windowS: 300, reconnects: 0, connected: false, imagesDrawn: 0 };
const $ = (id) => document.getElementById(id);

// --- colour maps -----------------------------------------------------------
const INFERNO = [[0, 0, 4], [40, 11, 84], [101, 21, 110], [159, 42, 99], [212, 72, 66], [245, 125, 21], [250, 193, 39], [252, 255, 164]];
function ramp(stops, x) {
  x = Math.min(1, Math.max(0, x));
  const f = x * (stops.length - 1), i = Math.min(stops.length - 2, Math.floor(f)), u = f - i;
  const a = stops[i], b = stops[i + 1];
  return [a[0] + (b[0] - a[0]) * u, a[1] + (b[1] - a[1]) * u, a[2] + (b[2] - a[2]) * u];
}
const DIVERGING = [[33, 102, 172], [146, 197, 222], [247, 247, 247], [244, 165, 130], [178, 24, 43]];

// --- geometry ----------------------------------------------------------------
function plateMask(g) {
  const [[c0, r0], [c1, r1]] = g.plate_corners_px;
  const cl = Math.min(c0, c1), ch = Math.max(c0, c1), rl = Math.min(r0, r1), rh = Math.max(r0, r1);
  const m = new Uint8Array(g.width * g.height);
  for (let r = 0; r < g.height; r++) for (let c = 0; c < g.width; c++)
    m[r * g.width + c] = (c >= cl && c + 1 <= ch && r >= rl && r + 1 <= rh) ? 1 : 0;
  return m;
}

function drawMap(canvas, w, h, value, colour) {
  const ctx = canvas.getContext("2d");
  const off = document.createElement("canvas");
  off.width = w; off.height = h;
  const octx = off.getContext("2d"), img = octx.createImageData(w, h);
  for (let p = 0; p < w * h; p++) {
    const [r, g, b] = colour(value(p));
    img.data[4 * p] = r; img.data[4 * p + 1] = g; img.data[4 * p + 2] = b; img.data[4 * p + 3] = 255;
  }
  octx.putImageData(img, 0, 0);
  ctx.imageSmoothingEnabled = false;
  ctx.drawImage(off, 0, 0, canvas.width, canvas.height);
  overlay(ctx, canvas.width / w, canvas.height / h);
  // Pixel readback: how many distinct colours the canvas shows (tests read it).
  const data = ctx.getImageData(0, 0, canvas.width, canvas.height).data, seen = new Set();
  for (let i = 0; i < data.length; i += 4 * 7) seen.add((data[i] << 16) | (data[i + 1] << 8) | data[i + 2]);
  canvas.dataset.colours = seen.size;
  canvas.dataset.drawn = (+(canvas.dataset.drawn || 0)) + 1;
}

function overlay(ctx, sx, sy) {
  const g = st.session.geometry, [[c0, r0], [c1, r1]] = g.plate_corners_px;
  ctx.strokeStyle = "#fff"; ctx.lineWidth = 1.5;
  ctx.strokeRect(Math.min(c0, c1) * sx, Math.min(r0, r1) * sy, Math.abs(c1 - c0) * sx, Math.abs(r1 - r0) * sy);
  ctx.font = "10px sans-serif"; ctx.textAlign = "left"; ctx.textBaseline = "bottom";
  g.points_px.forEach(([c, r], k) => {
    const x = (Math.floor(c) + 0.5) * sx, y = (Math.floor(r) + 0.5) * sy;
    ctx.beginPath(); ctx.arc(x, y, 4, 0, 2 * Math.PI);
    ctx.strokeStyle = "#000"; ctx.lineWidth = 2.5; ctx.stroke();
    ctx.strokeStyle = "#fff"; ctx.lineWidth = 1.2; ctx.stroke();
    ctx.fillStyle = "#000"; ctx.fillText(String(k), x + 5, y - 2);
    ctx.fillStyle = "#fff"; ctx.fillText(String(k), x + 4, y - 3);
  });
}

function legend(canvas, lo, hi, stops, digits) {
  const ctx = canvas.getContext("2d"), h = canvas.height - 20;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  for (let y = 0; y < h; y++) {
    const [r, g, b] = ramp(stops, 1 - y / (h - 1));
    ctx.fillStyle = `rgb(${r | 0},${g | 0},${b | 0})`; ctx.fillRect(0, y + 10, 16, 1);
  }
  ctx.fillStyle = "#222"; ctx.font = "11px sans-serif"; ctx.textBaseline = "middle";
  for (let i = 0; i <= 4; i++) {
    const v = hi - (hi - lo) * i / 4;
    ctx.fillText(v.toFixed(digits), 20, 10 + h * i / 4);
  }
}

function drawMaps() {
  if (!st.session || !st.cam) return;
  const g = st.session.geometry, w = g.width, h = g.height, mask = plateMask(g);
  const cam = st.cam.px, twin = st.twin && st.twin.px.length === cam.length ? st.twin.px : null;
  let lo = Infinity, hi = -Infinity, rmax = 0;
  for (let p = 0; p < w * h; p++) {
    if (!mask[p]) continue;
    lo = Math.min(lo, cam[p]); hi = Math.max(hi, cam[p]);
    if (twin) { lo = Math.min(lo, twin[p]); hi = Math.max(hi, twin[p]); rmax = Math.max(rmax, Math.abs(cam[p] - twin[p])); }
  }
  if (!(hi > lo)) { lo -= 50; hi += 50; }
  lo = lo / 100 - 273.15; hi = hi / 100 - 273.15;
  const pad = 0.02 * (hi - lo); lo -= pad; hi += pad;
  const colour = (c) => ramp(INFERNO, (c - lo) / (hi - lo));
  drawMap($("camera"), w, h, (p) => cam[p] / 100 - 273.15, colour);
  legend($("legend"), lo, hi, INFERNO, 2);
  if (twin) {
    drawMap($("twin"), w, h, (p) => twin[p] / 100 - 273.15, colour);
    const rs = Math.max(0.1, rmax / 100);
    drawMap($("residual"), w, h, (p) => mask[p] ? (cam[p] - twin[p]) / 100 : 0, (r) => ramp(DIVERGING, 0.5 + r / (2 * rs)));
    legend($("rlegend"), -rs, rs, DIVERGING, 2);
  }
  st.imagesDrawn++;
}

// --- charts ------------------------------------------------------------------
function axesRange(vals) {
  let lo = Infinity, hi = -Infinity;
  for (const v of vals) if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  if (!Number.isFinite(lo)) return [0, 1];
  if (hi - lo < 0.2) { const m = (hi + lo) / 2; lo = m - 0.1; hi = m + 0.1; }
  const pad = 0.05 * (hi - lo);
  return [lo - pad, hi + pad];
}

function line(ctx, xs, ys, x0, x1, y0, y1, W, H, colour, dash) {
  ctx.strokeStyle = colour; ctx.setLineDash(dash || []); ctx.lineWidth = 1.3; ctx.beginPath();
  let on = false;
  for (let i = 0; i < xs.length; i++) {
    const y = ys[i];
    if (!Number.isFinite(y)) { on = false; continue; }
    const px = (xs[i] - x0) / (x1 - x0) * W, py = H - (y - y0) / (y1 - y0) * H;
    if (on) ctx.lineTo(px, py); else { ctx.moveTo(px, py); on = true; }
  }
  ctx.stroke(); ctx.setLineDash([]);
}

function windowRows() {
  const rows = st.rows;
  if (!rows.length) return [];
  const t1 = rows[rows.length - 1].t, t0 = t1 - st.windowS;
  let i = rows.length - 1;
  while (i > 0 && rows[i - 1].t >= t0) i--;
  const out = rows.slice(i), step = Math.max(1, Math.floor(out.length / 500));
  return step === 1 ? out : out.filter((_, j) => j % step === 0 || j === out.length - 1);
}

function commandAt(t) {
  let c = null;
  for (const [tc, counts] of st.cmds) { if (tc <= t) c = counts; else break; }
  return c;
}

function setpointAt(k, t) {
  const sp = st.session && st.session.setpoints_c;
  if (!sp) return NaN;
  let v = NaN;
  for (const [ts, vals] of sp) if (ts <= t) v = vals[k];
  return v;
}

function drawStrips() {
  const rows = windowRows();
  if (!rows.length) return;
  const t1 = rows[rows.length - 1].t, t0 = t1 - st.windowS, ts = rows.map((r) => r.t);
  for (let k = 0; k < N; k++) {
    const c = $("strip" + k), ctx = c.getContext("2d"), W = c.width - 62, H = c.height - 14;
    ctx.clearRect(0, 0, c.width, c.height);
    const m = rows.map((r) => r.m[k]), p = rows.map((r) => r.p[k]);
    const sp = rows.map((r) => setpointAt(k, r.t));
    const [y0, y1] = axesRange(m.concat(p, sp));
    const cmd = rows.map((r) => { const cc = commandAt(r.t); return cc ? cc[k] : NaN; });
    const [c0, c1] = axesRange(cmd.concat([0]));
    ctx.save(); ctx.translate(30, 2);
    ctx.strokeStyle = "#ddd"; ctx.strokeRect(0, 0, W, H);
    line(ctx, ts, cmd, t0, t1, c0, c1, W, H, "#9e9e9e");
    line(ctx, ts, sp, t0, t1, y0, y1, W, H, "#2e7d32", [4, 3]);
    line(ctx, ts, m, t0, t1, y0, y1, W, H, "#1565c0");
    line(ctx, ts, p, t0, t1, y0, y1, W, H, "#ef6c00", [5, 2]);
    ctx.restore();
    ctx.fillStyle = "#333"; ctx.font = "10px sans-serif";
    ctx.fillText(y1.toFixed(2), 0, 10); ctx.fillText(y0.toFixed(2), 0, H);
    ctx.fillStyle = "#888"; ctx.fillText(c1.toFixed(0), W + 33, 10); ctx.fillText(c0.toFixed(0), W + 33, H);
    ctx.fillStyle = "#000"; ctx.font = "bold 11px sans-serif"; ctx.fillText("patch " + k, 36, H + 12);
  }
  // Uniformity.
  const u = $("uniformity"), uc = u.getContext("2d"), W = u.width - 40, H = u.height - 16;
  uc.clearRect(0, 0, u.width, u.height);
  const sd = rows.map((r) => r.sd), rg = rows.map((r) => r.rg), [u0, u1] = axesRange(sd.concat(rg, [0]));
  uc.save(); uc.translate(36, 2); uc.strokeStyle = "#ddd"; uc.strokeRect(0, 0, W, H);
  line(uc, ts, sd, t0, t1, u0, u1, W, H, "#1565c0"); line(uc, ts, rg, t0, t1, u0, u1, W, H, "#ef6c00");
  uc.restore();
  uc.fillStyle = "#333"; uc.font = "10px sans-serif";
  uc.fillText(u1.toFixed(2), 0, 10); uc.fillText(u0.toFixed(2), 0, H);
  uc.fillText(`t ${t0.toFixed(0)} … ${t1.toFixed(0)} s`, 40, H + 13);
}

function drawCusum() {
  const f = st.last; if (!f || !Number.isFinite(f.h)) return;
  const c = $("cusum"), ctx = c.getContext("2d"), W = c.width - 30, H = c.height - 16;
  ctx.clearRect(0, 0, c.width, c.height);
  const top = Math.max(f.h * 1.5, ...f.cusum.map((v) => (Number.isFinite(v) ? v : 0)));
  const bw = W / N;
  for (let k = 0; k < N; k++) {
    const v = f.cusum[k] || 0, bh = Math.min(1, v / top) * H;
    ctx.fillStyle = v > f.h ? "#c62828" : "#5c6bc0";
    ctx.fillRect(26 + k * bw + 2, H - bh + 2, bw - 4, bh);
    ctx.fillStyle = "#333"; ctx.font = "10px sans-serif"; ctx.fillText(String(k), 26 + k * bw + bw / 2 - 4, H + 13);
  }
  const yh = H - f.h / top * H + 2;
  ctx.strokeStyle = "#c62828"; ctx.setLineDash([5, 3]); ctx.beginPath(); ctx.moveTo(26, yh); ctx.lineTo(26 + W, yh); ctx.stroke(); ctx.setLineDash([]);
  ctx.fillStyle = "#c62828"; ctx.fillText("h " + f.h.toFixed(1), 0, yh + 3);
}

// --- text panels -------------------------------------------------------------
function fmt(v, d) { return v === null || v === undefined || !Number.isFinite(+v) ? "–" : (+v).toFixed(d); }

function renderAlarms() {
  const ol = $("alarms");
  const active = new Set(), clearedAfter = new Map();
  st.alarms.forEach((a, i) => { if (a.event === "clear") clearedAfter.set(a.kind + "/" + a.channel, i); });
  st.alarms.forEach((a, i) => { const k = a.kind + "/" + a.channel; if (a.event === "raise" && !((clearedAfter.get(k) ?? -1) > i)) active.add(i); });
  const items = st.alarms.map((a, i) => {
    const li = document.createElement("li");
    li.className = a.event + (active.has(i) ? " active" : "");
    li.textContent = `t ${a.t.toFixed(1)} s  ${a.event}  ${a.kind}  channel ${a.channel}  score ${fmt(a.score, 1)}  ${a.message}`;
    return li;
  }).reverse();
  ol.replaceChildren(...items);
}

function dl(el, pairs) {
  el.replaceChildren(...pairs.flatMap(([k, v]) => { const dt = document.createElement("dt"), dd = document.createElement("dd"); dt.textContent = k; dd.textContent = v; return [dt, dd]; }));
}

function renderText() {
  const f = st.last;
  const active = st.alarms.length ? [...$("alarms").querySelectorAll("li.active")].length : 0;
  $("status").textContent = f
    ? `frames ${f.frames}  ·  t ${f.t.toFixed(1)} s  ·  ${f.phase}  ·  noise ${fmt(f.noise_k, 3)} K  ·  active alarms ${active}${st.ended ? "  ·  session ended" : ""}${st.connected ? "" : "  ·  disconnected"}`
    : (st.connected ? "waiting for frames…" : "disconnected");
  if (f) dl($("link"), [
    ["frame rate (camera clock)", fmt(f.fps_camera, 2) + " Hz"],
    ["frames per wall second", fmt(f.fps_wall, 1)],
    ["latency vs clock fit", f.lag_ms === null ? "– (replay)" : fmt(f.lag_ms, 1) + " ms"],
    ["frames dropped", `${f.dropped} (superseded ${f.superseded}, unused ${f.unused})`],
    ["reconnects", `${f.reconnects} (page: ${st.reconnects})`],
    ["clock sync", f.clock_rate === null ? "– (replay: the recording's clock)" : `rate ${fmt(f.clock_rate, 6)}${f.clock_ready ? "" : " (settling)"}`],
    ["FFC in progress", f.ffc ? "yes" : "no"],
    ["events not delivered to the page", String(f.events_dropped)],
  ]);
  const s = st.session;
  if (s) dl($("session"), [["mode", s.mode], ["source", s.source], ["parameters", s.params || "nominal"], ["speed", s.speed || "live"], [s.mode === "emulate" ? "grid" : "shadow grid", s.grid]]);
}

// The emulated rig's own view: its truth in the twin's place, its faults in
// the alarm log, no detector.
function emulateLabels() {
  $("twin").previousElementSibling.textContent = "truth (noise-free)";
  $("residual").previousElementSibling.textContent = "camera − truth (the camera's error)";
  $("cusum").previousElementSibling.textContent = "no detector: the emulated rig's own view";
  $("cusum").style.display = "none";
  document.querySelector("#alarms").previousElementSibling.textContent = "faults of the rig";
  document.querySelector(".k-meas").nextSibling.textContent = "camera ";
  document.querySelector(".k-pred").nextSibling.textContent = "true ";
}

// --- the socket ----------------------------------------------------------------
function onText(msg) {
  if (msg.type === "hello") {
    st.session = msg.session; st.alarms = msg.alarms; st.rows = msg.history; st.cmds = msg.commands;
    st.last = msg.last; st.ended = msg.ended;
    $("mode").textContent = `${st.session.mode} · ${st.session.source}`;
    if (st.session.mode === "emulate") emulateLabels();
    renderAlarms();
    renderText();
  } else if (msg.type === "frames") {
    // Every frame's row since the last update, and the latest frame's figures.
    const f = msg.f; st.last = f;
    for (const r of msg.rows) st.rows.push(r);
    const t0 = f.t - 1800;
    if (st.rows.length > 20000 || st.rows[0].t < t0) { let i = 0; while (i < st.rows.length && st.rows[i].t < t0) i++; st.rows.splice(0, Math.max(i, st.rows.length - 20000)); }
  } else if (msg.type === "alarm") {
    st.alarms.push(msg.alarm); renderAlarms();
  } else if (msg.type === "command") {
    st.cmds.push([msg.t, msg.counts]);
  } else if (msg.type === "end") {
    st.ended = true;
  }
}

function onBinary(buf) {
  const dv = new DataView(buf), kind = dv.getUint8(0), w = dv.getUint16(2, true), h = dv.getUint16(4, true);
  if (buf.byteLength !== 16 + 2 * w * h) return;
  const img = { t: dv.getFloat64(8, true), px: new Uint16Array(buf.slice(16)) };
  if (kind === 1) st.cam = img; else if (kind === 2) st.twin = img;
  // The twin's image follows the camera's: draw the pair at once.
  if (kind === 2) { pendingMaps = false; drawMaps(); } else pendingMaps = true;
}

let pendingMaps = false;
function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => { st.connected = true; };
  ws.onmessage = (e) => { if (typeof e.data === "string") onText(JSON.parse(e.data)); else onBinary(e.data); };
  ws.onclose = () => { if (st.connected) st.reconnects++; st.connected = false; setTimeout(connect, 1000); };
}

function frameLoop() {
  if (pendingMaps) { pendingMaps = false; drawMaps(); }
  requestAnimationFrame(frameLoop);
}

function setup() {
  const strips = $("strips");
  for (let k = 0; k < N; k++) { const c = document.createElement("canvas"); c.id = "strip" + k; c.width = 250; c.height = 90; strips.appendChild(c); }
  document.querySelectorAll("input[name=win]").forEach((r) => r.addEventListener("change", () => { st.windowS = +r.value; drawStrips(); }));
  setInterval(() => { renderText(); drawCusum(); drawStrips(); }, 250);
  // Timers also draw the maps: a hidden tab or a headless one may not run animation frames.
  setInterval(() => { if (pendingMaps) { pendingMaps = false; drawMaps(); } }, 100);
  requestAnimationFrame(frameLoop);
  connect();
}
setup();
