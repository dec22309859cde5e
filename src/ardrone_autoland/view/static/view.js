// autoland ground-station view: plain JavaScript, no build step, nothing loaded from elsewhere.
// Live: a websocket brings JSON state (numbers, plot points) and binary frames (JPEG + overlay).
// Replay: the whole timeline once, frames by number. Both draw through the same functions.
"use strict";

const CFG = JSON.parse(document.getElementById("view-config").textContent);
const $ = (id) => document.getElementById(id);
const video = $("video"), vctx = video.getContext("2d");
const plot = $("plot"), pctx = plot.getContext("2d");
const track = $("track"), tctx = track.getContext("2d");

// What tests and the benchmark read: frames drawn, the delays measured, the last state.
const stats = { frames: 0, markerFrames: 0, delays_s: [], snapshot: null, frame: null };
window.__view = stats;

const series = { estimate: [], vision: [], sonar: [] };
let cursorT = null; // replay: the time shown; live: null (the newest)
let commandAnswer = ""; // "sent: land" or "refused: ...", shown until the flight ends

function fmt(v, scale, digits) {
  return v === null || v === undefined || !isFinite(v) ? "–" : (v * scale).toFixed(digits);
}

function setText(id, text) {
  const el = $(id);
  if (el.textContent !== text) el.textContent = text;
}

// ---------------------------------------------------------------- numbers panel

// [element, snapshot key, scale to the unit shown, decimals]
const NUMBERS = [
  ["num-t", "t_rel_s", 1, 2], ["num-x", "x_m", 100, 1], ["num-y", "y_m", 100, 1],
  ["num-h", "height_m", 1, 3], ["num-sonar", "sonar_m", 1, 3], ["num-yaw", "yaw_error_deg", 1, 1],
  ["num-dist", "distance_m", 100, 1], ["num-fps", "fps", 1, 1], ["num-fixage", "fix_age_s", 1000, 0],
  ["num-navage", "nav_age_s", 1000, 0], ["num-frameage", "frame_age_s", 1000, 0],
  ["num-battery", "battery_pct", 1, 0], ["num-link", "link_pct", 1, 0],
];

function showSnapshot(s) {
  stats.snapshot = s;
  setText("phase", s.phase || "…");
  setText("wait", s.wait || "");
  const t = $("num-t");
  t.dataset.tS = s.t_s === null || s.t_s === undefined ? "" : String(s.t_s);
  for (const [id, key, scale, digits] of NUMBERS) setText(id, fmt(s[key], scale, digits));
  setText("num-marker", s.marker_id === null || s.marker_id === undefined ? "–" : String(s.marker_id));
  const ol = $("events");
  const items = (s.events || []).map((e) => `${fmt(e.t_s, 1, 1)} s ${e.event}`);
  if (ol.dataset.text !== items.join("|")) {
    ol.dataset.text = items.join("|");
    ol.replaceChildren(...items.map((text) => { const li = document.createElement("li"); li.textContent = text; return li; }));
  }
  const final = s.final;
  let outcome = s.outcome ? `finished: ${s.outcome}` : "";
  if (final) {
    const cm = final.distance_m === null || final.distance_m === undefined ? "" : `, ${fmt(final.distance_m, 100, 1)} cm from the centre`;
    outcome = `flight over: ${final.outcome}${final.reason ? ` (${final.reason})` : ""}${cm}`;
  }
  // The answer to a button press stays until the flight has an outcome of its own: the
  // next status (several a second) used to blank it at once.
  setText("outcome", outcome || commandAnswer);
}

// ---------------------------------------------------------------- camera + overlays

function drawOverlay(ctx, overlay, sx, sy) {
  let drawn = false;
  const m = overlay && overlay.marker;
  if (m) {
    ctx.lineWidth = 2;
    ctx.strokeStyle = "#66ff66";
    for (const poly of m.polygons || []) {
      ctx.beginPath();
      poly.forEach(([u, v], i) => (i ? ctx.lineTo(u * sx, v * sy) : ctx.moveTo(u * sx, v * sy)));
      ctx.closePath();
      ctx.stroke();
      drawn = true;
    }
    const first = (m.polygons || [])[0];
    if (first) {
      ctx.fillStyle = "#66ff66";
      ctx.font = "bold 16px system-ui";
      ctx.fillText(`id ${m.id}`, first[0][0] * sx + 4, first[0][1] * sy - 6);
    }
    if (m.axes_px) {
      const [o, ax, ay, az] = m.axes_px;
      for (const [end, colour] of [[ax, "#ff5252"], [ay, "#69f0ae"], [az, "#448aff"]]) {
        ctx.strokeStyle = colour;
        ctx.lineWidth = 3;
        ctx.beginPath();
        ctx.moveTo(o[0] * sx, o[1] * sy);
        ctx.lineTo(end[0] * sx, end[1] * sy);
        ctx.stroke();
      }
    }
  }
  const e = overlay && overlay.estimate_px;
  if (e) {
    const [u, v] = [e[0] * sx, e[1] * sy];
    ctx.strokeStyle = "#ffeb3b";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(u - 9, v); ctx.lineTo(u + 9, v); ctx.moveTo(u, v - 9); ctx.lineTo(u, v + 9);
    ctx.stroke();
    ctx.beginPath();
    ctx.arc(u, v, 6, 0, 2 * Math.PI);
    ctx.stroke();
  }
  return drawn;
}

function drawFrame(bitmap, header) {
  if (video.width !== header.width || video.height !== header.height) {
    video.width = header.width;
    video.height = header.height;
  }
  vctx.drawImage(bitmap, 0, 0);
  const drawn = drawOverlay(vctx, header.overlay, 1, 1);
  stats.frames += 1;
  if (drawn) stats.markerFrames += 1;
  stats.frame = header;
  video.dataset.markerDrawn = drawn ? "1" : "0";
  video.dataset.frames = String(stats.frames);
}

// Live frames: newest wins here too. While one decodes, a newer one replaces the waiting one.
let decoding = false, waiting = null;

async function onFrameMessage(buf) {
  if (decoding) { waiting = buf; return; }
  decoding = true;
  try {
    let next = buf;
    while (next) {
      waiting = null;
      const view = new DataView(next);
      const n = view.getUint32(4, true);
      const header = JSON.parse(new TextDecoder().decode(new Uint8Array(next, 8, n)));
      const blob = new Blob([new Uint8Array(next, 8 + n)], { type: "image/jpeg" });
      const bitmap = await createImageBitmap(blob);
      drawFrame(bitmap, header);
      bitmap.close();
      if (header.encoded_unix_s) {
        // Capture to display: the frame's age when encoded plus the time since then.
        const delay = header.age_at_encode_s + (Date.now() / 1000 - header.encoded_unix_s);
        stats.delays_s.push(delay);
        if (stats.delays_s.length > 5000) stats.delays_s.shift();
      }
      next = waiting;
    }
  } finally {
    decoding = false;
  }
}

// ---------------------------------------------------------------- plots

function extent(values, pad) {
  let lo = Infinity, hi = -Infinity;
  for (const v of values) if (v !== null && isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  if (!isFinite(lo)) return [-pad, pad];
  if (hi - lo < pad) { const m = (hi + lo) / 2; lo = m - pad / 2; hi = m + pad / 2; }
  return [lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo)];
}

function drawPlot() {
  const W = plot.width, H = plot.height, rows = [["x (m)", 1], ["y (m)", 2], ["height (m)", 3]];
  pctx.clearRect(0, 0, W, H);
  const est = series.estimate, vis = series.vision, son = series.sonar;
  const tEnd = cursorT !== null ? cursorT : (est.length ? est[est.length - 1][0] : 1);
  const all = est.length ? est : [[0]];
  const t0 = all[0][0], t1 = Math.max(cursorT !== null && est.length ? est[est.length - 1][0] : tEnd, t0 + 1);
  const left = 48, right = W - 8, rowH = (H - 20) / 3;
  const tx = (t) => left + ((t - t0) / (t1 - t0)) * (right - left);
  pctx.font = "11px system-ui";
  rows.forEach(([label, k], r) => {
    const top = 4 + r * rowH, bottom = top + rowH - 14;
    const vals = est.map((p) => p[k]).concat(vis.map((p) => p[k]));
    if (k === 3) son.forEach((p) => vals.push(p[1]));
    const [lo, hi] = extent(vals, k === 3 ? 0.2 : 0.05);
    const ty = (v) => bottom - ((v - lo) / (hi - lo)) * (bottom - top);
    pctx.strokeStyle = "#34414b"; pctx.strokeRect(left, top, right - left, bottom - top);
    pctx.fillStyle = "#8a949c";
    pctx.fillText(label, 2, top + 10);
    pctx.fillText(hi.toFixed(2), 2, top + 22);
    pctx.fillText(lo.toFixed(2), 2, bottom);
    if (k !== 3 && lo < 0 && hi > 0) {
      pctx.strokeStyle = "#2c3a44"; pctx.beginPath(); pctx.moveTo(left, ty(0)); pctx.lineTo(right, ty(0)); pctx.stroke();
    }
    if (k === 3) line(son, 1, "#ce93d8", tx, ty);
    line(est, k, "#4fc3f7", tx, ty);
    pctx.fillStyle = "#66ff66";
    for (const p of vis) if (p[k] !== null && p[0] <= tEnd) pctx.fillRect(tx(p[0]) - 1, ty(p[k]) - 1, 2.5, 2.5);
    if (cursorT !== null) {
      pctx.strokeStyle = "#ffeb3b"; pctx.beginPath(); pctx.moveTo(tx(cursorT), top); pctx.lineTo(tx(cursorT), bottom); pctx.stroke();
    }
  });
  pctx.fillStyle = "#8a949c";
  pctx.fillText(`${t0.toFixed(0)} s`, left, H - 4);
  pctx.fillText(`${t1.toFixed(0)} s`, right - 30, H - 4);
  pctx.fillStyle = "#4fc3f7"; pctx.fillText("estimate", left + 60, H - 4);
  pctx.fillStyle = "#66ff66"; pctx.fillText("vision fixes", left + 120, H - 4);
  pctx.fillStyle = "#ce93d8"; pctx.fillText("sonar", left + 200, H - 4);

  function line(points, k, colour, tx, ty) {
    pctx.strokeStyle = colour; pctx.lineWidth = 1.5; pctx.beginPath();
    let pen = false;
    for (const p of points) {
      if (cursorT !== null && p[0] > cursorT) break;
      if (p[k] === null) { pen = false; continue; }
      pen ? pctx.lineTo(tx(p[0]), ty(p[k])) : pctx.moveTo(tx(p[0]), ty(p[k]));
      pen = true;
    }
    pctx.stroke();
  }
}

function drawTrack() {
  const W = track.width, H = track.height;
  tctx.clearRect(0, 0, W, H);
  const est = series.estimate.filter((p) => cursorT === null || p[0] <= cursorT);
  const vis = series.vision.filter((p) => cursorT === null || p[0] <= cursorT);
  let r = 0.15;
  for (const p of est.concat(vis)) if (p[1] !== null) r = Math.max(r, Math.abs(p[1]) * 1.1, Math.abs(p[2]) * 1.1);
  r = Math.min(r, 5);
  // Marker frame seen from above: x to the right, y up.
  const sx = (x) => W / 2 + (x / r) * (W / 2 - 10), sy = (y) => H / 2 - (y / r) * (H / 2 - 10);
  const half = (CFG.marker_size_m || 0.1) / 2;
  tctx.fillStyle = "#263238";
  tctx.fillRect(sx(-half), sy(half), sx(half) - sx(-half), sy(-half) - sy(half));
  tctx.strokeStyle = "#8a949c"; tctx.strokeRect(sx(-half), sy(half), sx(half) - sx(-half), sy(-half) - sy(half));
  tctx.fillStyle = "#66ff66";
  for (const p of vis) if (p[1] !== null) tctx.fillRect(sx(p[1]) - 1, sy(p[2]) - 1, 2, 2);
  tctx.strokeStyle = "#4fc3f7"; tctx.lineWidth = 1.5; tctx.beginPath();
  est.forEach((p, i) => (i ? tctx.lineTo(sx(p[1]), sy(p[2])) : tctx.moveTo(sx(p[1]), sy(p[2]))));
  tctx.stroke();
  const last = est[est.length - 1];
  if (last) { tctx.fillStyle = "#ffeb3b"; tctx.beginPath(); tctx.arc(sx(last[1]), sy(last[2]), 4, 0, 2 * Math.PI); tctx.fill(); }
  tctx.fillStyle = "#8a949c"; tctx.font = "11px system-ui";
  tctx.fillText(`ground track, ±${(r * 100).toFixed(0)} cm`, 6, 14);
}

// Plots redraw every point: at most 5 times a second live (state comes at 10 Hz), so a
// long flight costs the browser little; at once when scrubbing a replay.
let plotQueued = false, plotDrawnAt = 0;
function queuePlots() {
  if (plotQueued) return;
  plotQueued = true;
  const wait = cursorT !== null ? 0 : Math.max(0, 200 - (performance.now() - plotDrawnAt));
  setTimeout(() => requestAnimationFrame(() => {
    plotQueued = false; plotDrawnAt = performance.now(); drawPlot(); drawTrack();
  }), wait);
}

// ---------------------------------------------------------------- live

function appendSeries(delta) {
  for (const [name, [start, points]] of Object.entries(delta)) {
    const s = series[name];
    if (!s) continue;
    if (start !== (s.end || 0)) s.length = 0; // the server dropped old points: start over
    for (const p of points) s.push(p);
    s.end = start + points.length;
    if (s.length > 20000) s.splice(0, s.length - 20000);
  }
}

function connectLive() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => { setText("conn", "live"); $("conn").className = "conn live"; };
  ws.onclose = () => {
    const final = stats.snapshot && stats.snapshot.final;
    setText("conn", final ? "flight over" : "disconnected");
    $("conn").className = "conn";
    if (!final) setTimeout(connectLive, 1000);
  };
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") {
      const msg = JSON.parse(ev.data);
      if (msg.type === "state") {
        appendSeries(msg.series);
        showSnapshot(msg.snapshot);
        queuePlots();
      }
    } else {
      onFrameMessage(ev.data);
    }
  };
}

function addControls() {
  if (!CFG.control) return; // read-only: no buttons at all
  const box = $("controls");
  const land = document.createElement("button");
  land.id = "land-now"; land.className = "land"; land.type = "button"; land.textContent = "Land now";
  const cut = document.createElement("button");
  cut.id = "emergency"; cut.className = "danger"; cut.type = "button"; cut.textContent = "Emergency (cut motors)";
  box.append(land, cut);
  land.onclick = () => command({ action: "land" });
  cut.onclick = () => { $("confirm").hidden = false; };
  $("confirm-no").onclick = () => { $("confirm").hidden = true; };
  $("confirm-yes").onclick = () => { $("confirm").hidden = true; command({ action: "emergency", confirm: true }); };
}

async function command(body) {
  const res = await fetch("/api/command", {
    method: "POST",
    headers: { "Content-Type": "application/json", "X-Autoland-Token": CFG.token },
    body: JSON.stringify(body),
  });
  commandAnswer = res.ok ? `sent: ${body.action}` : `refused: ${await res.text()}`;
  setText("outcome", commandAnswer);
}

// ---------------------------------------------------------------- replay

async function startReplay() {
  $("replay-controls").hidden = false;
  setText("conn", "recorded flight");
  const timeline = await (await fetch("/api/flight")).json();
  series.estimate = timeline.series.estimate;
  series.vision = timeline.series.vision;
  series.sonar = timeline.series.sonar;
  const snaps = timeline.snapshots, frames = timeline.frames;
  const snapTimes = snaps.map((s) => s.t_rel_s), frameTimes = frames.map((f) => f.t_rel_s);
  const slider = $("slider");
  slider.max = String(Math.max(0, snaps.length - 1));
  let shownFrame = -1, loading = false, wantFrame = -1;

  function nearestAtOrBefore(times, t) {
    let lo = 0, hi = times.length - 1, best = 0;
    while (lo <= hi) { const mid = (lo + hi) >> 1; if (times[mid] <= t) { best = mid; lo = mid + 1; } else hi = mid - 1; }
    return best;
  }
  async function loadFrame(i) {
    wantFrame = i;
    if (loading) return;
    loading = true;
    try {
      while (wantFrame !== shownFrame) {
        const k = wantFrame;
        const blob = await (await fetch(`/api/frame/${k}`)).blob();
        const bitmap = await createImageBitmap(blob);
        drawFrame(bitmap, frames[k]);
        bitmap.close();
        shownFrame = k;
        video.dataset.frameIndex = String(k);
      }
    } finally { loading = false; }
  }
  function show(i) {
    const s = snaps[i];
    if (!s) return;
    cursorT = s.t_rel_s;
    showSnapshot(s);
    setText("time", `${fmt(s.t_rel_s, 1, 1)} s`);
    slider.dataset.index = String(i);
    queuePlots();
    if (frames.length) loadFrame(nearestAtOrBefore(frameTimes, s.t_rel_s));
  }
  slider.oninput = () => show(Number(slider.value));
  let timer = null, playStart = 0, playFrom = 0;
  $("play").onclick = () => {
    if (timer) { clearInterval(timer); timer = null; setText("play", "Play"); return; }
    setText("play", "Pause");
    let i = Number(slider.value);
    if (i >= snaps.length - 1) i = 0;
    playStart = performance.now(); playFrom = snapTimes[i];
    timer = setInterval(() => {
      const t = playFrom + (performance.now() - playStart) / 1000;
      const j = nearestAtOrBefore(snapTimes, t);
      slider.value = String(j);
      show(j);
      if (j >= snaps.length - 1) { clearInterval(timer); timer = null; setText("play", "Play"); }
    }, 50);
  };
  document.body.dataset.ready = "1";
  show(0);
}

// ---------------------------------------------------------------- start

setText("mode", CFG.mode === "live" ? (CFG.sim ? "live (simulator)" : "live") : "replay");
if (CFG.mode === "live") { addControls(); connectLive(); } else { startReplay(); }
