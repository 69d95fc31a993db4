// The MPG dashboard: polls the read-only JSON under /dashboard/api/ every two seconds and
// draws it on canvases. No library, no network beyond this server.
"use strict";

const PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"];
const POLL_MS = 2000;
const state = {
  token: null, selected: null, runs: [], curves: null, report: null,
  detailSteps: -1, mapsSteps: -1, episodeFor: null, episodeTimer: null, polls: 0,
};
// For tests and the curious: what the page last drew.
window.dashboard = state;

function readToken() {
  const m = /(?:^#|&)token=([^&]*)/.exec(location.hash);
  if (m) {
    sessionStorage.setItem("mpg-token", decodeURIComponent(m[1]));
    history.replaceState(null, "", location.pathname + location.search);
  }
  state.token = sessionStorage.getItem("mpg-token");
}

async function api(path) {
  const headers = state.token ? { Authorization: "Bearer " + state.token } : {};
  const r = await fetch("/dashboard/api/" + path, { headers });
  if (r.status === 401) {
    document.getElementById("token-form").hidden = false;
    throw new Error("the server wants a bearer token");
  }
  const body = await r.json();
  if (!r.ok) throw new Error(body && body.error ? body.error.message : r.statusText);
  return body;
}

const pct = (v) => (v === null || v === undefined || Number.isNaN(v) ? "–" : (100 * v).toFixed(1));
function el(tag, attrs, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v; else if (k.startsWith("data-")) e.setAttribute(k, v); else e[k] = v;
  }
  for (const k of kids) e.append(k instanceof Node ? k : k === null || k === undefined ? "" : String(k));
  return e;
}
function colourOf(key, keys) { return PALETTE[Math.max(0, keys.indexOf(key)) % PALETTE.length]; }

// A line chart: series of {label, colour, points: [[x, y]], band: [[x, lo, hi]]}.
function lineChart(canvas, series, opts) {
  const ctx = canvas.getContext("2d");
  const W = canvas.width, H = canvas.height, L = 52, R = 12, T = 22, B = 38;
  ctx.clearRect(0, 0, W, H);
  ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, W, H);
  let xs = [], ys = [];
  for (const s of series) for (const p of s.points) { xs.push(p[0]); ys.push(p[1]); }
  const xmax = xs.length ? Math.max(...xs, 1) : 1;
  let ymin = opts.ymin, ymax = opts.ymax;
  if (ymin === undefined) ymin = ys.length ? Math.min(...ys) : 0;
  if (ymax === undefined) ymax = ys.length ? Math.max(...ys) : 1;
  if (ymax - ymin < 1e-12) { ymax += 0.5; ymin -= 0.5; }
  const X = (x) => L + (W - L - R) * x / xmax, Y = (y) => T + (H - T - B) * (1 - (y - ymin) / (ymax - ymin));
  ctx.strokeStyle = "#999"; ctx.fillStyle = "#333"; ctx.font = "11px sans-serif"; ctx.lineWidth = 1;
  ctx.beginPath(); ctx.moveTo(L, T); ctx.lineTo(L, H - B); ctx.lineTo(W - R, H - B); ctx.stroke();
  ctx.textAlign = "right";
  for (let i = 0; i <= 4; i++) {
    const y = ymin + (ymax - ymin) * i / 4;
    ctx.fillText(Math.abs(y) >= 1000 || (Math.abs(y) < 0.01 && y !== 0) ? y.toExponential(1) : +y.toFixed(2), L - 4, Y(y) + 4);
  }
  ctx.textAlign = "center";
  for (let i = 0; i <= 4; i++) {
    const x = xmax * i / 4;
    ctx.fillText(x >= 1000 ? (x / 1000).toFixed(x >= 10000 ? 0 : 1) + "k" : Math.round(x), X(x), H - B + 14);
  }
  ctx.fillText(opts.xlabel || "env steps", L + (W - L - R) / 2, H - 6);
  if (opts.title) { ctx.textAlign = "left"; ctx.fillText(opts.title, L, 14); }
  ctx.save(); ctx.translate(12, T + (H - T - B) / 2); ctx.rotate(-Math.PI / 2); ctx.textAlign = "center";
  ctx.fillText(opts.ylabel || "", 0, 0); ctx.restore();
  let ly = T + 4;
  for (const s of series) {
    if (s.band && s.band.length > 1) {
      ctx.globalAlpha = 0.18; ctx.fillStyle = s.colour; ctx.beginPath();
      s.band.forEach((b, i) => (i ? ctx.lineTo(X(b[0]), Y(b[2])) : ctx.moveTo(X(b[0]), Y(b[2]))));
      for (let i = s.band.length - 1; i >= 0; i--) ctx.lineTo(X(s.band[i][0]), Y(s.band[i][1]));
      ctx.closePath(); ctx.fill(); ctx.globalAlpha = 1;
    }
    ctx.strokeStyle = s.colour; ctx.fillStyle = s.colour; ctx.lineWidth = 2; ctx.beginPath();
    s.points.forEach((p, i) => (i ? ctx.lineTo(X(p[0]), Y(p[1])) : ctx.moveTo(X(p[0]), Y(p[1]))));
    ctx.stroke();
    for (const p of s.points) { ctx.beginPath(); ctx.arc(X(p[0]), Y(p[1]), 2.5, 0, 7); ctx.fill(); }
    if (s.label) {
      ctx.fillRect(W - R - 130, ly - 7, 14, 4); ctx.fillStyle = "#333"; ctx.textAlign = "left";
      ctx.fillText(s.label.slice(0, 22), W - R - 112, ly); ly += 14;
    }
  }
  canvas.dataset.points = String(xs.length);
}

function renderRuns(list) {
  document.getElementById("dir").textContent = list.dir;
  const tbody = document.querySelector("#runs tbody");
  tbody.replaceChildren();
  for (const r of list.runs) {
    const tr = el("tr", { class: "run" + (r.id === state.selected ? " selected" : ""), "data-id": r.id,
      "data-status": r.status, "data-evals": r.evals },
      el("td", {}, r.id), el("td", {}, r.experiment), el("td", {}, r.method || "?"), el("td", {}, r.env || "?"),
      el("td", {}, r.seed ?? "?"), el("td", {}, r.commit || "–"),
      el("td", { class: "status-" + r.status, title: r.error || "" }, r.status + (r.error ? ": " + r.error : "")),
      el("td", {}, pct(r.final_success)), el("td", {}, pct(r.latest_success)), el("td", {}, r.env_steps),
      el("td", {}, r.evals));
    tr.addEventListener("click", () => select(r.id));
    tbody.append(tr);
  }
  const ra = document.getElementById("cmp-ra"), rb = document.getElementById("cmp-rb");
  const ids = list.runs.filter((r) => r.status !== "failed").map((r) => r.id);
  for (const s of [ra, rb]) {
    const keep = s.value;
    s.replaceChildren(...ids.map((id) => el("option", { value: id }, id)));
    if (ids.includes(keep)) s.value = keep;
  }
  if (!rb.dataset.touched && ids.length > 1 && rb.value === ra.value) rb.value = ids[1];
}

function renderCurves(c) {
  const mkeys = c.methods.map((m) => m.env + " " + m.label);
  lineChart(document.getElementById("methods-chart"), c.methods.map((m, i) => ({
    label: m.label + (new Set(c.methods.map((x) => x.env)).size > 1 ? " · " + m.env : ""),
    colour: colourOf(mkeys[i], mkeys), points: m.points, band: m.band,
  })), { ymin: 0, ymax: 1, ylabel: "success rate" });
  const rkeys = c.runs.map((r) => r.id);
  lineChart(document.getElementById("runs-chart"), c.runs.map((r) => ({
    label: r.id, colour: colourOf(r.id, rkeys), points: r.points,
  })), { ymin: 0, ymax: 1, ylabel: "success rate" });
}

function renderReport(v) {
  const rows = v.report.rows;
  const ci = (r, m, c) => (r.seeds.length < 2 ? pct(r[m]) + " (one seed)" : pct(r[m]) + " ± " + pct(r[c]));
  document.querySelector("#report tbody").replaceChildren(...rows.map((r) => el("tr", {},
    el("td", {}, r.env), el("td", {}, r.label), el("td", {}, ci(r, "mean", "ci95")),
    el("td", {}, ci(r, "tail_mean", "tail_ci95")), el("td", {}, r.seeds.length), el("td", {}, r.env_steps))));
  document.querySelector("#paired tbody").replaceChildren(...v.report.paired.map((p) => el("tr", {},
    el("td", {}, p.env), el("td", {}, p.a + " − " + p.b), el("td", {}, p.seeds.length),
    el("td", {}, (p.mean >= 0 ? "+" : "") + pct(p.mean) + " ± " + pct(p.ci95)),
    el("td", {}, p.ahead + " / " + p.tied + " / " + p.behind), el("td", {}, p.clear ? "yes" : "no"))));
  const opts = rows.map((r) => r.env + "\u0000" + r.label);
  for (const id of ["cmp-a", "cmp-b"]) {
    const s = document.getElementById(id), keep = s.value;
    s.replaceChildren(...rows.map((r, i) => el("option", { value: opts[i] }, r.label + " · " + r.env)));
    if (opts.includes(keep)) s.value = keep;
  }
}

async function compareMethods() {
  const [ea, a] = document.getElementById("cmp-a").value.split("\u0000");
  const [, b] = document.getElementById("cmp-b").value.split("\u0000");
  const text = document.getElementById("cmp-text");
  if (!a || !b) { text.textContent = "no finished runs to compare yet"; return; }
  const c = await api(`compare?env=${encodeURIComponent(ea)}&a=${encodeURIComponent(a)}&b=${encodeURIComponent(b)}`);
  const [ra, rb] = c.rows;
  const p = c.paired;
  text.textContent = `${ra.label}: ${pct(ra.mean)} ± ${pct(ra.ci95)}% over ${ra.seeds.length} seeds; ` +
    `${rb.label}: ${pct(rb.mean)} ± ${pct(rb.ci95)}% over ${rb.seeds.length} seeds. ` +
    (p ? `Paired on ${p.seeds.length} shared seeds: ${p.a} − ${p.b} = ${pct(p.mean)} ± ${pct(p.ci95)} points ` +
      `(${p.ahead} ahead / ${p.tied} level / ${p.behind} behind; ${p.clear ? "clear" : "not clear"}).`
      : "They share fewer than two seeds: no paired difference.");
  lineChart(document.getElementById("compare-chart"), c.curves.map((cv, i) => ({
    label: cv.label, colour: PALETTE[i], points: cv.points, band: cv.band })), { ymin: 0, ymax: 1, ylabel: "success rate" });
}

function compareRuns() {
  const a = document.getElementById("cmp-ra").value, b = document.getElementById("cmp-rb").value;
  const runs = (state.curves ? state.curves.runs : []).filter((r) => r.id === a || r.id === b);
  const sum = state.runs.filter((r) => r.id === a || r.id === b);
  const fin = (id) => { const s = sum.find((r) => r.id === id); return s ? (s.final_success ?? s.latest_success) : null; };
  const fa = fin(a), fb = fin(b);
  document.getElementById("cmp-text").textContent = `${a}: ${pct(fa)}%; ${b}: ${pct(fb)}%` +
    (fa !== null && fb !== null ? `; difference ${pct(fa - fb)} points (one seed each: no interval).` : ".");
  lineChart(document.getElementById("compare-chart"), runs.map((r, i) => ({ label: r.id, colour: PALETTE[i], points: r.points })),
    { ymin: 0, ymax: 1, ylabel: "success rate" });
}

// Blue (low) → yellow (high), roughly viridis; null (a wall) is grey.
function heat(v) {
  if (v === null || Number.isNaN(v)) return [160, 160, 160];
  const stops = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  const t = Math.min(1, Math.max(0, v)) * (stops.length - 1), i = Math.min(stops.length - 2, Math.floor(t)), f = t - i;
  return stops[i].map((c, k) => Math.round(c + f * (stops[i + 1][k] - c)));
}
function drawMap(canvas, grid, lo, hi) {
  const ctx = canvas.getContext("2d"), rows = grid.length, cols = rows ? grid[0].length : 0;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  if (!rows || !cols) return;
  const cw = canvas.width / cols, ch = canvas.height / rows;
  for (let y = 0; y < rows; y++) for (let x = 0; x < cols; x++) {
    const v = grid[y][x];
    ctx.fillStyle = `rgb(${heat(v === null ? null : (v - lo) / (hi - lo)).join(",")})`;
    ctx.fillRect(Math.floor(x * cw), Math.floor(y * ch), Math.ceil(cw), Math.ceil(ch));
  }
  canvas.dataset.cells = String(rows * cols);
}

// The reward's two parts in one chart: which of them moves is the first question about
// a learned reward that does not train (an inert or a drowning shaping term).
const COMPONENTS = [["reward_stats.d_term_mean", "d term"], ["reward_stats.shaping_mean", "λ·Δp"], ["reward_mean", "reward"]];
function renderComponents(series) {
  const fig = document.getElementById("components");
  const parts = COMPONENTS.filter(([k]) => series[k] && series[k].length && k !== "reward_mean");
  fig.hidden = !parts.length;
  if (!parts.length) return;
  const lines = COMPONENTS.filter(([k]) => series[k] && series[k].length)
    .map(([k, label], i) => ({ colour: PALETTE[i], label, points: series[k] }));
  lineChart(fig.querySelector("canvas"), lines, { title: "reward components (mean per step)", ylabel: "reward" });
  fig.dataset.lines = String(lines.length);
}

function renderSeries(series) {
  renderComponents(series);
  const div = document.getElementById("series");
  const keys = Object.keys(series).sort((a, b) => (a === "success" ? -1 : b === "success" ? 1 : a.localeCompare(b)));
  const have = new Map([...div.querySelectorAll("figure")].map((f) => [f.dataset.key, f]));
  for (const k of keys) {
    let f = have.get(k);
    if (!f) {
      f = el("figure", { "data-key": k }, "");
      const c = el("canvas", { width: 280, height: 150, class: "series-chart" });
      f.append(c, el("figcaption", {}, k));
      div.append(f);
    }
    lineChart(f.querySelector("canvas"), [{ colour: PALETTE[0], points: series[k] }],
      k === "success" || k === "train_success" ? { ymin: 0, ymax: 1 } : {});
  }
}

async function refreshDetail(summary) {
  if (summary.env_steps !== state.detailSteps || summary.status !== state.detailStatus) {
    const d = await api("run?id=" + encodeURIComponent(summary.id));
    document.getElementById("detail-status").textContent =
      `${d.summary.method || "?"} on ${d.summary.env || "?"}, seed ${d.summary.seed ?? "?"}: ${d.summary.status}` +
      (d.summary.error ? " (" + d.summary.error + ")" : "") + `, ${d.summary.env_steps} env steps`;
    renderSeries(d.series);
    state.detailSteps = summary.env_steps; state.detailStatus = summary.status;
  }
  const note = document.getElementById("maps-note");
  if (!summary.has_maps) {
    note.textContent = "(grid-corners and Maze2D runs, once they have a checkpoint)";
  } else if (summary.env_steps !== state.mapsSteps) {
    const m = await api("run/maps?id=" + encodeURIComponent(summary.id));
    drawMap(document.getElementById("map-d"), m.discriminator, 0, 1);
    drawMap(document.getElementById("map-p"), m.proximity, 0, m.proximity_max);
    document.getElementById("map-p-cap").textContent = `p(s): proximity, 0 → ${m.proximity_max.toPrecision(3)}`;
    note.textContent = `(${m.method}, checkpoint of iteration ${m.iteration})`;
    state.mapsSteps = summary.env_steps;
  }
  const enote = document.getElementById("episode-note");
  // The policy replayed: the final one, or while training the latest checkpoint's.
  const version = summary.id + "@" + (summary.policy_iteration ?? "final");
  if (!summary.has_policy) {
    enote.textContent = "(replayed once the run has saved a checkpoint)";
  } else if (state.episodeFor !== version) {
    state.episodeFor = version;
    const e = await api("run/episode?id=" + encodeURIComponent(summary.id));
    const which = e.iteration === null || e.iteration === undefined ? "final policy" : `policy of iteration ${e.iteration}`;
    enote.textContent = `(${which}, seed ${e.seed}: ${e.steps} steps, ${e.success ? "success" : "no success"}; a frame every ${e.every} step${e.every > 1 ? "s" : ""})`;
    document.getElementById("episode").dataset.iteration = String(e.iteration ?? "final");
    playEpisode(e);
  }
}

function playEpisode(e) {
  const img = new Image();
  const canvas = document.getElementById("episode"), ctx = canvas.getContext("2d");
  img.onload = () => {
    clearInterval(state.episodeTimer);
    let i = 0;
    const draw = () => {
      ctx.drawImage(img, 0, i * e.height, e.width, e.height, 0, 0, canvas.width, canvas.height);
      canvas.dataset.frame = String(i);
      i = (i + 1) % e.frames;
    };
    draw();
    state.episodeTimer = setInterval(draw, 100);
    canvas.dataset.frames = String(e.frames);
  };
  img.src = "data:image/png;base64," + e.sheet_png;
}

function select(id) {
  state.selected = id; state.detailSteps = -1; state.mapsSteps = -1; state.detailStatus = null;
  if (!(state.episodeFor || "").startsWith(id + "@")) { clearInterval(state.episodeTimer); state.episodeFor = null; }
  document.getElementById("detail").hidden = false;
  document.getElementById("detail-id").textContent = id;
  for (const tr of document.querySelectorAll("tr.run")) tr.classList.toggle("selected", tr.dataset.id === id);
  tick();
}

let busy = false;
async function tick() {
  if (busy) return;
  busy = true;
  const err = document.getElementById("error");
  try {
    const list = await api("runs");
    state.runs = list.runs;
    renderRuns(list);
    state.curves = await api("curves");
    renderCurves(state.curves);
    state.report = await api("report");
    renderReport(state.report);
    const sel = list.runs.find((r) => r.id === state.selected);
    if (sel) await refreshDetail(sel);
    state.polls += 1;
    document.getElementById("updated").textContent = "updated " + new Date().toLocaleTimeString();
    err.textContent = "";
  } catch (e) {
    err.textContent = String(e.message || e);
  } finally {
    busy = false;
  }
}

document.getElementById("token-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  sessionStorage.setItem("mpg-token", document.getElementById("token").value);
  state.token = sessionStorage.getItem("mpg-token");
  document.getElementById("token-form").hidden = true;
  tick();
});
document.getElementById("cmp-go").addEventListener("click", () => compareMethods().catch((e) => {
  document.getElementById("cmp-text").textContent = String(e.message || e);
}));
document.getElementById("cmp-runs").addEventListener("click", compareRuns);
document.getElementById("cmp-rb").addEventListener("change", (ev) => { ev.target.dataset.touched = "1"; });
readToken();
const first = new URLSearchParams(location.search).get("run");
if (first) select(first); else tick();
setInterval(tick, POLL_MS);
