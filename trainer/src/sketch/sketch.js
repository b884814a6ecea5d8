// PAINT-rs reward sketch: three time-aligned canvases (CGM, insulin, reward lane) and an
// overview. The reward lane turns pointer strokes into per-sample labels in [-1, 1]; every
// finished stroke (and undo/redo) is sent to the server, which saves the labels file.
"use strict";

const PAD_L = 48, PAD_R = 10;
const G_MIN = 40, G_MAX = 400;
const DAY = 1440;

const S = {
  data: null, n: 0, labels: null,
  t0: 0, t1: DAY,
  tool: "draw", stroke: null, pan: null,
  undo: [], redo: [], labelsVersion: 0,
  queue: [], sending: false, failed: null, saved: 0,
  cursor: null,
};

const $ = (id) => document.getElementById(id);

// The server answers /api/* only with the token it printed in the page's address.
const TOKEN = new URLSearchParams(location.search).get("token") || "";
function api(path, init = {}) {
  return fetch(path, { ...init, headers: { ...(init.headers || {}), "X-Paint-Token": TOKEN } });
}
async function getJson(path) {
  const r = await api(path);
  const body = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error(body.error || ("HTTP " + r.status));
  return body;
}
const canvases = ["cgm", "insulin", "reward", "overview"].map($);

// ---------- geometry ----------
function width(c) { return c.clientWidth; }
function plotW(c) { return width(c) - PAD_L - PAD_R; }
function xOf(c, t) { return PAD_L + (t - S.t0) / (S.t1 - S.t0) * plotW(c); }
// the same mapping with the canvas width read once (reading clientWidth per sample is slow)
function xMap(c) { const t0 = S.t0, k = plotW(c) / (S.t1 - S.t0); return (t) => PAD_L + (t - t0) * k; }
function tOf(c, x) { return S.t0 + (x - PAD_L) / plotW(c) * (S.t1 - S.t0); }
function laneTop() { return 8; }
function laneH(c) { return c.clientHeight - 16; }
function yOfV(c, v) { return laneTop() + (1 - v) / 2 * laneH(c); }
function vOfY(c, y) { return 1 - 2 * (y - laneTop()) / laneH(c); }
function clamp(v, lo, hi) { return Math.max(lo, Math.min(hi, v)); }

function lowerBound(t) { // first sample with minute >= t
  const m = S.data.minute; let lo = 0, hi = S.n;
  while (lo < hi) { const mid = (lo + hi) >> 1; if (m[mid] < t) lo = mid + 1; else hi = mid; }
  return lo;
}
function nearest(t) {
  const i = lowerBound(t), m = S.data.minute;
  if (i <= 0) return 0;
  if (i >= S.n) return S.n - 1;
  return (t - m[i - 1] <= m[i] - t) ? i - 1 : i;
}

// ---------- time labels ----------
function two(v) { return String(v).padStart(2, "0"); }
function timeText(t, withDate) {
  if (S.data.start_utc_ms !== null) {
    const d = new Date(S.data.start_utc_ms + t * 60000);
    const hm = two(d.getUTCHours()) + ":" + two(d.getUTCMinutes());
    return withDate ? d.toISOString().slice(0, 10) + " " + hm + " UTC" : hm;
  }
  const day = Math.floor(t / DAY), m = Math.round(t - day * DAY);
  const hm = two(Math.floor(m / 60) % 24) + ":" + two(m % 60);
  return withDate ? "day " + (day + 1) + " " + hm : hm;
}
function tickStep(span, px) {
  const steps = [30, 60, 120, 180, 360, 720, DAY, 2 * DAY, 7 * DAY, 14 * DAY, 28 * DAY];
  for (const s of steps) if (span / s * 70 <= px) return s;
  return steps[steps.length - 1];
}
function originOffset() { // grid lines at clock times for imported records
  if (S.data.start_utc_ms === null) return 0;
  return (S.data.start_utc_ms / 60000) % DAY;
}

// ---------- drawing ----------
function prepare(c) {
  const dpr = window.devicePixelRatio || 1;
  const w = c.clientWidth, h = c.clientHeight;
  if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) {
    c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
  }
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, h);
  return g;
}

function grid(c, g, labels) {
  const span = S.t1 - S.t0, step = tickStep(span, plotW(c)), off = originOffset();
  g.strokeStyle = "#eceef2"; g.fillStyle = "#777"; g.font = "10px system-ui"; g.lineWidth = 1;
  const first = Math.ceil((S.t0 + off) / step) * step - off;
  for (let t = first; t <= S.t1; t += step) {
    const x = Math.round(xOf(c, t)) + 0.5;
    g.beginPath(); g.moveTo(x, 0); g.lineTo(x, c.clientHeight); g.stroke();
    if (labels) g.fillText(timeText(t, step >= DAY || Math.abs(((t + off) % DAY)) < 1e-6), x + 3, c.clientHeight - 3);
  }
}

// Draws `value(i)` (null = no point) over the visible samples: a line when zoomed in, the
// per-pixel min/max when a pixel holds several samples.
function series(c, g, value, y, color, lineWidth) {
  const m = S.data.minute, stepMin = S.data.step_min;
  const i0 = Math.max(0, lowerBound(S.t0) - 1), i1 = Math.min(S.n, lowerBound(S.t1) + 1);
  g.strokeStyle = color; g.lineWidth = lineWidth || 1.5;
  const perPx = (i1 - i0) / Math.max(1, plotW(c)), X = xMap(c);
  g.beginPath();
  if (perPx <= 2) {
    let pen = false, prevT = -Infinity;
    for (let i = i0; i < i1; i++) {
      const v = value(i);
      if (v === null || Number.isNaN(v)) { pen = false; continue; }
      const x = X(m[i]), yy = y(v);
      if (!pen || m[i] - prevT > 2.5 * stepMin) g.moveTo(x, yy); else g.lineTo(x, yy);
      pen = true; prevT = m[i];
    }
  } else {
    let px = -1, lo = 0, hi = 0, has = false;
    const flush = () => { if (has) { g.moveTo(px + 0.5, y(hi)); g.lineTo(px + 0.5, y(lo) + 0.5); } };
    for (let i = i0; i < i1; i++) {
      const v = value(i);
      if (v === null || Number.isNaN(v)) continue;
      const x = Math.floor(X(m[i]));
      if (x !== px) { flush(); px = x; lo = hi = v; has = true; } else { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    }
    flush();
  }
  g.stroke();
}

function drawCgm() {
  const c = $("cgm"), g = prepare(c), h = c.clientHeight;
  const y = (v) => 14 + (1 - (clamp(v, G_MIN, G_MAX) - G_MIN) / (G_MAX - G_MIN)) * (h - 30);
  g.fillStyle = "#e3f4e6"; g.fillRect(PAD_L, y(180), plotW(c), y(70) - y(180));
  grid(c, g, true);
  g.fillStyle = "#777"; g.font = "10px system-ui";
  for (const v of [54, 70, 180, 250, 400]) { g.fillText(String(v), 6, y(v) + 3); }
  g.strokeStyle = "#f0c8c8"; g.setLineDash([3, 3]);
  for (const v of [54, 250]) { g.beginPath(); g.moveTo(PAD_L, y(v)); g.lineTo(width(c) - PAD_R, y(v)); g.stroke(); }
  g.setLineDash([]);
  series(c, g, (i) => S.data.cgm[i], y, "#1f4e9c", 1.5);
  // carbs: triangles at the top, grams when there is room
  const i0 = lowerBound(S.t0), i1 = lowerBound(S.t1), showText = S.t1 - S.t0 <= 3 * DAY;
  g.fillStyle = "#d98200";
  const X = xMap(c);
  for (let i = i0; i < i1; i++) {
    const carbs = S.data.carbs_g[i];
    if (!(carbs > 0)) continue;
    const x = X(S.data.minute[i]);
    g.beginPath(); g.moveTo(x, 12); g.lineTo(x - 4, 3); g.lineTo(x + 4, 3); g.closePath(); g.fill();
    if (showText) g.fillText(Math.round(carbs) + " g", x + 5, 11);
  }
  cursorLine(c, g);
}

// A checkpoint's suggested basal at sample i, U/h (null without a suggestion lane).
function suggested(i) {
  const v = S.data.suggested_basal_u_per_h;
  return v ? v[i] : null;
}

function drawInsulin() {
  const c = $("insulin"), g = prepare(c), h = c.clientHeight;
  const i0 = Math.max(0, lowerBound(S.t0) - 1), i1 = Math.min(S.n, lowerBound(S.t1) + 1);
  let bmax = 0.5, bolusMax = 1;
  for (let i = i0; i < i1; i++) {
    const b = S.data.basal_u_per_h[i]; if (b !== null && b > bmax) bmax = b;
    const sb = suggested(i); if (sb !== null && sb > bmax) bmax = sb;
    if (S.data.bolus_u[i] > bolusMax) bolusMax = S.data.bolus_u[i];
  }
  bmax *= 1.15;
  const y = (v) => 12 + (1 - v / bmax) * (h - 26);
  grid(c, g, false);
  g.fillStyle = "#777"; g.font = "10px system-ui";
  g.fillText(bmax.toFixed(1), 6, 16); g.fillText("0", 6, y(0) + 3);
  g.fillText(bolusMax.toFixed(1) + " U", width(c) - PAD_R - 40, 10);
  g.fillStyle = "rgba(120, 60, 160, 0.75)";
  const X = xMap(c);
  for (let i = i0; i < i1; i++) {
    const u = S.data.bolus_u[i];
    if (!(u > 0)) continue;
    const x = X(S.data.minute[i]), bh = u / bolusMax * (h - 26);
    g.fillRect(x - 1.5, y(0) - bh, 3, bh);
  }
  series(c, g, (i) => S.data.basal_u_per_h[i], y, "#2a8a57", 1.5);
  if (S.data.suggested_basal_u_per_h) {
    g.setLineDash([4, 3]);
    series(c, g, suggested, y, "#e8590c", 1.5);
    g.setLineDash([]);
  }
  cursorLine(c, g);
}

function drawReward() {
  const c = $("reward"), g = prepare(c);
  g.fillStyle = "#fafbfc"; g.fillRect(PAD_L, laneTop(), plotW(c), laneH(c));
  grid(c, g, false);
  g.fillStyle = "#777"; g.font = "10px system-ui";
  for (const v of [1, 0.5, 0, -0.5, -1]) g.fillText((v > 0 ? "+" : "") + v, 8, yOfV(c, v) + 3);
  g.strokeStyle = "#c8ccd4"; g.beginPath(); g.moveTo(PAD_L, yOfV(c, 0) + 0.5); g.lineTo(width(c) - PAD_R, yOfV(c, 0) + 0.5); g.stroke();
  const lh = laneH(c);
  series(c, g, (i) => S.labels[i], (v) => laneTop() + (1 - v) / 2 * lh, "#d6336c", 2);
  cursorLine(c, g);
}

// The overview's CGM columns are drawn once per canvas size into an offscreen canvas; the
// labelled stretches are recomputed only when the labels change.
function drawOverview() {
  const c = $("overview"), g = prepare(c), w = c.clientWidth, h = c.clientHeight;
  const m = S.data.minute, a = m[0], b = m[S.n - 1] + S.data.step_min;
  const X = (t) => PAD_L + (t - a) / (b - a) * plotW(c);
  const key = c.width + "x" + c.height;
  if (!S.ov || S.ov.key !== key) {
    const off = document.createElement("canvas");
    off.width = c.width; off.height = c.height;
    const o = off.getContext("2d"), dpr = c.width / Math.max(1, w);
    o.setTransform(dpr, 0, 0, dpr, 0, 0);
    const y = (v) => 4 + (1 - (clamp(v, G_MIN, G_MAX) - G_MIN) / (G_MAX - G_MIN)) * (h - 14);
    o.fillStyle = "#e3f4e6"; o.fillRect(PAD_L, y(180), plotW(c), y(70) - y(180));
    const lo = new Float32Array(w + 1).fill(Infinity), hi = new Float32Array(w + 1).fill(-Infinity);
    for (let i = 0; i < S.n; i++) {
      const v = S.data.cgm[i]; if (v === null) continue;
      const x = clamp(Math.floor(X(m[i])), 0, w);
      if (v < lo[x]) lo[x] = v;
      if (v > hi[x]) hi[x] = v;
    }
    o.strokeStyle = "#7f97c4"; o.beginPath();
    for (let x = 0; x <= w; x++) if (lo[x] <= hi[x]) { o.moveTo(x + 0.5, y(hi[x])); o.lineTo(x + 0.5, y(lo[x]) + 0.5); }
    o.stroke();
    S.ov = { key, img: off };
  }
  g.drawImage(S.ov.img, 0, 0, w, h);
  if (S.ovRunsVersion !== S.labelsVersion) {
    S.ovRuns = []; let run = -1;
    for (let i = 0; i <= S.n; i++) {
      const labelled = i < S.n && !Number.isNaN(S.labels[i]);
      if (labelled && run < 0) run = i;
      if (!labelled && run >= 0) { S.ovRuns.push([run, i - 1]); run = -1; }
    }
    S.ovRunsVersion = S.labelsVersion;
  }
  g.fillStyle = "#3a6df0";
  for (const [i0, i1] of S.ovRuns) { const x0 = X(m[i0]), x1 = X(m[i1] + S.data.step_min); g.fillRect(x0, h - 6, Math.max(1, x1 - x0), 5); }
  g.strokeStyle = "#222"; g.lineWidth = 1.5;
  g.strokeRect(X(S.t0), 1, Math.max(2, X(S.t1) - X(S.t0)), h - 2);
}

function cursorLine(c, g) {
  if (S.cursor === null) return;
  const x = Math.round(xOf(c, S.cursor)) + 0.5;
  g.strokeStyle = "rgba(0,0,0,0.35)"; g.lineWidth = 1;
  g.beginPath(); g.moveTo(x, 0); g.lineTo(x, c.clientHeight); g.stroke();
}

function drawAll() { drawCgm(); drawInsulin(); drawReward(); drawOverview(); }
let frame = 0;
function redraw() {
  if (frame) return;
  frame = requestAnimationFrame(() => { frame = 0; drawAll(); });
}

// ---------- view ----------
function extent() { return [S.data.minute[0], S.data.minute[S.n - 1] + S.data.step_min]; }
function setView(t0, t1) {
  const [a, b] = extent();
  let span = clamp(t1 - t0, 30, Math.max(30, b - a));
  t0 = clamp(t0, a, Math.max(a, b - span));
  S.t0 = t0; S.t1 = t0 + span;
  redraw();
}
function zoom(factor, around) {
  const f = (around - S.t0) / (S.t1 - S.t0), span = (S.t1 - S.t0) * factor;
  setView(around - f * span, around - f * span + span);
}
function span(minutes) {
  // a day or a week from the midnight at or before the view's start
  const off = originOffset(), start = Math.floor((S.t0 + off) / DAY) * DAY - off;
  setView(start, start + minutes);
}

// ---------- labels ----------
function round4(v) { return Math.round(v * 1e4) / 1e4; }

function strokeTo(c, x, y) {
  const t = tOf(c, x), v = S.tool === "erase" ? NaN : round4(clamp(vOfY(c, y), -1, 1));
  const st = S.stroke, last = st.last || { t, v };
  const lo = Math.min(last.t, t), hi = Math.max(last.t, t);
  let i0 = lowerBound(lo), i1 = lowerBound(hi + 1e-9) - 1;
  if (i0 > i1) { i0 = i1 = nearest(t); }
  for (let i = Math.max(0, i0); i <= Math.min(S.n - 1, i1); i++) {
    if (S.data.cgm[i] === null) continue; // a gap holds no sample to label
    let value = v;
    if (!Number.isNaN(v) && hi > lo) value = round4(last.v + (v - last.v) * (S.data.minute[i] - last.t) / (t - last.t));
    if (!st.before.has(i)) st.before.set(i, S.labels[i]);
    S.labels[i] = value;
  }
  S.labelsVersion++;
  st.last = { t, v };
  redraw();
}

function finishStroke() {
  const st = S.stroke;
  S.stroke = null;
  if (!st || st.before.size === 0) return;
  const keys = [...st.before.keys()];
  const start = Math.min(...keys), end = Math.max(...keys) + 1;
  const after = Array.from(S.labels.subarray(start, end));
  const before = after.map((v, k) => st.before.has(start + k) ? st.before.get(start + k) : v);
  S.undo.push({ start, before, after });
  S.redo = [];
  send(start, after);
}

function applyEdit(start, values) {
  for (let k = 0; k < values.length; k++) S.labels[start + k] = values[k];
  S.labelsVersion++;
  send(start, values);
  redraw();
}
function undo() { const e = S.undo.pop(); if (!e) return; S.redo.push(e); applyEdit(e.start, e.before); }
function redoEdit() { const e = S.redo.pop(); if (!e) return; S.undo.push(e); applyEdit(e.start, e.after); }

function payload(start, values) {
  return JSON.stringify({ start, values: values.map((v) => Number.isNaN(v) ? null : v) });
}
function send(start, values) { S.queue.push(payload(start, values)); pump(); }

async function pump() {
  if (S.sending || S.queue.length === 0) { status(); return; }
  S.sending = true; status();
  try {
    const r = await api("/api/labels", { method: "POST", headers: { "Content-Type": "application/json" }, body: S.queue[0] });
    const body = await r.json().catch(() => ({}));
    if (r.ok) {
      S.queue.shift(); S.failed = null; S.saved += 1;
    } else if (r.status === 400) {
      S.queue.shift(); S.failed = "refused: " + (body.error || r.status);
    } else if (r.status === 403) {
      // a restarted server has a new token: retrying cannot succeed; the changes stay queued
      S.failed = "not saved (" + S.queue.length + " changes kept in this tab): " + (body.error || "HTTP 403");
      S.sending = false; status(); return;
    } else {
      S.failed = "not saved: " + (body.error || ("HTTP " + r.status)) + " (retrying)";
    }
  } catch (e) {
    S.failed = "not saved: the sketch server is unreachable (retrying)";
  }
  S.sending = false;
  if (S.failed && S.failed.startsWith("not saved")) setTimeout(pump, 2000); else pump();
  status();
}

function labelledCount() { let k = 0; for (let i = 0; i < S.n; i++) if (!Number.isNaN(S.labels[i])) k++; return k; }
function status() {
  const el = $("status");
  const pending = S.queue.length + (S.stroke ? 1 : 0);
  el.className = S.failed ? "bad" : "";
  el.textContent = labelledCount() + " of " + S.n + " samples labelled · " +
    (S.failed ? S.failed : pending ? "saving…" : "saved");
  document.body.dataset.pending = String(S.queue.length);
}

// ---------- readout ----------
function readout(t) {
  S.cursor = t;
  const i = nearest(t), d = S.data, f = (v, k) => v === null || v === undefined || Number.isNaN(v) ? "–" : v.toFixed(k);
  $("readout").textContent = timeText(d.minute[i], true) + " · CGM " + f(d.cgm[i], 0) + " mg/dL · basal " +
    f(d.basal_u_per_h[i], 2) + " U/h" + (d.suggested_basal_u_per_h ? " (suggested " + f(suggested(i), 2) + ")" : "") + " · bolus " + f(d.bolus_u[i], 2) + " U · carbs " + f(d.carbs_g[i], 0) +
    " g · reward " + f(S.labels[i], 2) + "   (episode " + d.episode[i] + ", step " + d.step[i] + ")";
  redraw();
}

// ---------- events ----------
function localX(c, e) { const r = c.getBoundingClientRect(); return [e.clientX - r.left, e.clientY - r.top]; }

function setTool(tool) {
  S.tool = tool;
  $("tool-draw").classList.toggle("on", tool === "draw");
  $("tool-erase").classList.toggle("on", tool === "erase");
  $("reward").classList.toggle("erase", tool === "erase");
}

function events() {
  const reward = $("reward");
  reward.addEventListener("pointerdown", (e) => {
    if (e.button !== 0) return;
    reward.setPointerCapture(e.pointerId);
    S.stroke = { before: new Map(), last: null };
    const [x, y] = localX(reward, e); strokeTo(reward, x, y); status();
  });
  reward.addEventListener("pointermove", (e) => {
    if (S.stroke) {
      // every position the pointer passed, not only the last one of this frame
      const all = e.getCoalescedEvents ? e.getCoalescedEvents() : [];
      for (const ev of all.length ? all : [e]) { const [x, y] = localX(reward, ev); strokeTo(reward, x, y); }
    }
    readout(tOf(reward, localX(reward, e)[0]));
  });
  const end = () => { if (S.stroke) { finishStroke(); redraw(); } };
  reward.addEventListener("pointerup", end);
  reward.addEventListener("pointercancel", end);

  for (const c of [$("cgm"), $("insulin")]) {
    c.addEventListener("pointerdown", (e) => {
      c.setPointerCapture(e.pointerId);
      S.pan = { x: localX(c, e)[0], t0: S.t0, t1: S.t1 }; c.style.cursor = "grabbing";
    });
    c.addEventListener("pointermove", (e) => {
      const [x] = localX(c, e);
      if (S.pan) {
        const dt = (x - S.pan.x) / plotW(c) * (S.pan.t1 - S.pan.t0);
        setView(S.pan.t0 - dt, S.pan.t1 - dt);
      }
      readout(tOf(c, x));
    });
    const stop = () => { S.pan = null; c.style.cursor = ""; };
    c.addEventListener("pointerup", stop);
    c.addEventListener("pointercancel", stop);
  }
  for (const c of [$("cgm"), $("insulin"), reward]) {
    c.addEventListener("wheel", (e) => {
      e.preventDefault();
      const [x] = localX(c, e);
      if (Math.abs(e.deltaX) > Math.abs(e.deltaY)) {
        const dt = e.deltaX / plotW(c) * (S.t1 - S.t0); setView(S.t0 + dt, S.t1 + dt);
      } else zoom(e.deltaY > 0 ? 1.25 : 0.8, tOf(c, x));
    }, { passive: false });
    c.addEventListener("pointerleave", () => { S.cursor = null; redraw(); });
  }
  const ov = $("overview");
  const jump = (e) => {
    const [x] = localX(ov, e), [a, b] = extent(), t = a + (x - PAD_L) / plotW(ov) * (b - a), half = (S.t1 - S.t0) / 2;
    setView(t - half, t + half);
  };
  ov.addEventListener("pointerdown", (e) => { ov.setPointerCapture(e.pointerId); S.ovDrag = true; jump(e); });
  ov.addEventListener("pointermove", (e) => { if (S.ovDrag) jump(e); });
  ov.addEventListener("pointerup", () => { S.ovDrag = false; });

  $("view-day").onclick = () => span(DAY);
  $("view-week").onclick = () => span(7 * DAY);
  $("view-all").onclick = () => { const [a, b] = extent(); setView(a, b); };
  $("pan-left").onclick = () => { const s = S.t1 - S.t0; setView(S.t0 - s, S.t1 - s); };
  $("pan-right").onclick = () => { const s = S.t1 - S.t0; setView(S.t0 + s, S.t1 + s); };
  $("tool-draw").onclick = () => setTool("draw");
  $("tool-erase").onclick = () => setTool("erase");
  $("undo").onclick = undo;
  $("redo").onclick = redoEdit;

  window.addEventListener("keydown", (e) => {
    const s = S.t1 - S.t0, mid = (S.t0 + S.t1) / 2;
    if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === "z") { e.preventDefault(); if (e.shiftKey) redoEdit(); else undo(); return; }
    if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === "y") { e.preventDefault(); redoEdit(); return; }
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    const keys = {
      ArrowLeft: () => setView(S.t0 - s / 4, S.t1 - s / 4), ArrowRight: () => setView(S.t0 + s / 4, S.t1 + s / 4),
      "+": () => zoom(0.8, mid), "=": () => zoom(0.8, mid), "-": () => zoom(1.25, mid),
      d: () => span(DAY), w: () => span(7 * DAY), a: () => $("view-all").onclick(),
      Home: () => { const [a] = extent(); setView(a, a + s); }, End: () => { const [, b] = extent(); setView(b - s, b); },
      e: () => setTool("erase"), b: () => setTool("draw"),
    };
    const f = keys[e.key];
    if (f) { e.preventDefault(); f(); }
  });
  window.addEventListener("resize", redraw);
  // a stroke in progress when the tab closes is finished and sent
  window.addEventListener("pagehide", () => {
    finishStroke();
    for (const body of S.queue) {
      api("/api/labels", { method: "POST", keepalive: true, headers: { "Content-Type": "application/json" }, body }).catch(() => {});
    }
    S.queue = [];
  });
}

// The λ slider: shown when the server links a running controller; each release of the
// slider sends the new λ, and the controller's answer (the tick it doses from, or why it
// refused) is shown in the status line.
async function slider() {
  const s = await getJson("/api/slider");
  if (!s.enabled) return;
  const input = $("lambda"), shown = $("lambda-value");
  input.max = String(s.max);
  $("slider-box").hidden = false;
  input.addEventListener("input", () => { shown.textContent = Number(input.value).toFixed(2); });
  input.addEventListener("change", async () => {
    const r = await api("/api/lambda", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify({ lambda: Number(input.value) }) });
    const a = await r.json().catch(() => ({}));
    $("status").className = r.ok ? "" : "bad";
    $("status").textContent = r.ok ? "λ = " + a.lambda + " from tick " + a.from_tick : "λ not moved: " + (a.error || r.status);
  });
}

async function main() {
  const started = performance.now();
  try {
    if (!TOKEN) throw new Error("this address has no token: open the one trainer sketch printed (it ends in ?token=…)");
    const [d, l] = await Promise.all([getJson("/api/series"), getJson("/api/labels")]);
    S.data = d; S.n = d.minute.length;
    S.labels = new Float32Array(S.n).fill(NaN);
    for (const [i, v] of l.values) S.labels[i] = v;
    $("source").textContent = d.source + " → " + l.file;
    if (d.train_hint) $("hint").textContent = "Then: " + d.train_hint.replace("LABELS", l.file);
    if (d.suggested_from) $("insulin-legend").textContent = "basal U/h: delivered (line), suggested by " + d.suggested_from + " (dashed) · bolus U (bars)";
    const a = d.minute[0];
    S.t0 = a; S.t1 = a + DAY;
    setView(a, a + DAY);
    events();
    status();
    slider().catch((e) => { $("status").className = "bad"; $("status").textContent = "λ slider: " + e; });
    S.loadMs = performance.now() - started;
    document.body.dataset.ready = "1";
  } catch (e) {
    $("status").className = "bad";
    $("status").textContent = "could not load the history: " + e;
  }
}

// for tests and the console: read the view and map times/values to page coordinates
window.sketch = {
  state: S,
  view: () => ({ t0: S.t0, t1: S.t1 }),
  setView,
  point: (id, t, v) => {
    const c = $(id), r = c.getBoundingClientRect();
    return { x: r.left + xOf(c, t), y: r.top + (v === undefined ? c.clientHeight / 2 : yOfV(c, v)) };
  },
  labels: () => Array.from(S.labels, (v) => Number.isNaN(v) ? null : v),
  // mean milliseconds to draw all four panels over minutes [t0, t1) (benches/sketch_render.sh)
  timeDraw: (t0, t1, reps) => {
    setView(t0, t1);
    const a = performance.now();
    for (let k = 0; k < reps; k++) drawAll();
    return (performance.now() - a) / reps;
  },
  loadMs: () => S.loadMs,
};
main();
