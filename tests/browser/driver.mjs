// Drives headless Chromium over its DevTools protocol (no npm package: Node's own WebSocket,
// `node --experimental-websocket` on Node 20, built in from Node 22) through the dashboard
// of a run that is training, and checks what a person would see.
//
// usage: node --experimental-websocket driver.mjs CHROMIUM URL RUN_ID SCREENSHOT PROFILE_DIR
import { spawn } from "node:child_process";
import { writeFileSync } from "node:fs";

const [chromiumBin, url, runId, shot, profile] = process.argv.slice(2);
const DEADLINE = Date.now() + 150_000;
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const log = (...a) => console.log("[browser]", ...a);
function fail(msg) {
  console.error("[browser] FAIL:", msg);
  cleanup();
  process.exit(1);
}

const chrome = spawn(chromiumBin, [
  "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
  "--no-first-run", "--no-default-browser-check", "--disable-extensions",
  "--remote-debugging-port=0", `--user-data-dir=${profile}`, "--window-size=1300,1000",
  "about:blank",
], { stdio: ["ignore", "ignore", "pipe"] });
function cleanup() { try { chrome.kill("SIGTERM"); } catch { /* gone */ } }
process.on("exit", cleanup);

const wsUrl = await new Promise((resolve, reject) => {
  let buf = "";
  const t = setTimeout(() => reject(new Error("chromium printed no DevTools address in 30 s:\n" + buf)), 30_000);
  chrome.stderr.on("data", (d) => {
    buf += d;
    const m = /DevTools listening on (ws:\/\/\S+)/.exec(buf);
    if (m) { clearTimeout(t); resolve(m[1]); }
  });
  chrome.on("exit", (c) => reject(new Error(`chromium exited (${c}):\n${buf}`)));
}).catch((e) => fail(e.message));

const ws = new WebSocket(wsUrl);
await new Promise((r, j) => { ws.onopen = r; ws.onerror = () => j(new Error("websocket")); });
let nextId = 1;
const pending = new Map();
const errors = [];
ws.onmessage = (ev) => {
  const m = JSON.parse(ev.data);
  if (m.id && pending.has(m.id)) {
    const { resolve, reject } = pending.get(m.id);
    pending.delete(m.id);
    if (m.error) reject(new Error(JSON.stringify(m.error))); else resolve(m.result);
    return;
  }
  if (m.method === "Runtime.consoleAPICalled" && (m.params.type === "error" || m.params.type === "assert")) {
    errors.push("console." + m.params.type + ": " + m.params.args.map((a) => a.value ?? a.description).join(" "));
  } else if (m.method === "Runtime.exceptionThrown") {
    const d = m.params.exceptionDetails;
    errors.push("exception: " + (d.exception ? d.exception.description : d.text));
  } else if (m.method === "Log.entryAdded" && m.params.entry.level === "error") {
    errors.push("log: " + m.params.entry.text + " " + (m.params.entry.url || ""));
  }
};
function send(method, params = {}, sessionId) {
  const id = nextId++;
  ws.send(JSON.stringify({ id, method, params, ...(sessionId ? { sessionId } : {}) }));
  return new Promise((resolve, reject) => pending.set(id, { resolve, reject }));
}

const { targetId } = await send("Target.createTarget", { url: "about:blank" });
const { sessionId } = await send("Target.attachToTarget", { targetId, flatten: true });
const s = (method, params) => send(method, params, sessionId);
await s("Runtime.enable");
await s("Log.enable");
await s("Page.enable");
await s("Emulation.setDeviceMetricsOverride", { width: 1300, height: 1000, deviceScaleFactor: 1, mobile: false });
await s("Page.navigate", { url: `${url}?run=${encodeURIComponent(runId)}` });
async function js(expr) {
  const r = await s("Runtime.evaluate", { expression: expr, returnByValue: true, awaitPromise: true });
  if (r.exceptionDetails) throw new Error("evaluate: " + JSON.stringify(r.exceptionDetails));
  return r.result.value;
}
async function until(what, expr, pred = (v) => !!v) {
  for (;;) {
    const v = await js(expr);
    if (pred(v)) return v;
    if (Date.now() > DEADLINE) fail(`timed out waiting for ${what} (last: ${JSON.stringify(v)}); errors: ${errors.join("; ")}`);
    await sleep(500);
  }
}
const row = `document.querySelector('tr.run[data-id=${JSON.stringify(runId)}]')`;
const rowState = `(() => { const r = ${row}; return r ? { status: r.dataset.status, evals: +r.dataset.evals } : null; })()`;

// 1. The run appears, running, with a first evaluation on its curve.
const first = await until("the run in the table", rowState, (v) => v && v.evals >= 1);
log("run listed:", JSON.stringify(first));
if (first.status !== "running") fail(`the run was ${first.status} when first seen; it should still be training`);
const pts1 = await js("+document.getElementById('runs-chart').dataset.points");
// 2. Its curve gains points while it trains (a later poll of the DOM, without a reload).
const second = await until("the curve to gain points", rowState, (v) => v && v.evals > first.evals);
const pts2 = await until("the chart to draw them", "+document.getElementById('runs-chart').dataset.points", (v) => v > pts1);
log(`curve grew: ${first.evals} → ${second.evals} evaluations, chart ${pts1} → ${pts2} points (status ${second.status})`);
const navigations = await js("performance.getEntriesByType('navigation').length");
if (navigations !== 1) fail("the page reloaded");
// 3. A heatmap while it runs, then the episode once the run has finished and saved its policy.
await until("the reward maps", "+(document.getElementById('map-d').dataset.cells || 0)", (v) => v > 0);
await until("the run to finish", rowState, (v) => v && v.status === "finished");
await until("the episode animation", "+(document.getElementById('episode').dataset.frames || 0)", (v) => v > 1);
const f1 = await js("document.getElementById('episode').dataset.frame");
await sleep(400);
const f2 = await js("document.getElementById('episode').dataset.frame");
if (f1 === f2) fail(`the episode does not animate (frame ${f1} then ${f2})`);
log(`episode plays: frame ${f1} → ${f2}`);
await until("the report row", "document.querySelectorAll('#report tbody tr').length", (v) => v >= 1);
await sleep(800);

// 4. A screenshot; its pixels where the maps, the episode and the charts are must not be blank.
const clipOf = await js(`(() => { const r = document.querySelector('main').getBoundingClientRect();
  return { w: Math.ceil(document.documentElement.scrollWidth), h: Math.ceil(r.bottom + window.scrollY + 10) }; })()`);
const shotRes = await s("Page.captureScreenshot", {
  format: "png", captureBeyondViewport: true, clip: { x: 0, y: 0, width: clipOf.w, height: clipOf.h, scale: 1 },
});
writeFileSync(shot, Buffer.from(shotRes.data, "base64"));
log(`screenshot ${clipOf.w}×${clipOf.h} → ${shot}`);
const blank = await js(`new Promise((resolve) => {
  const img = new Image();
  img.onload = () => {
    const c = document.createElement('canvas'); c.width = img.width; c.height = img.height;
    const g = c.getContext('2d'); g.drawImage(img, 0, 0);
    const out = {};
    for (const id of ['map-d', 'map-p', 'episode', 'runs-chart', 'methods-chart']) {
      const r = document.getElementById(id).getBoundingClientRect();
      const x = Math.round(r.left + window.scrollX), y = Math.round(r.top + window.scrollY);
      const d = g.getImageData(x + 2, y + 2, Math.max(1, Math.round(r.width) - 4), Math.max(1, Math.round(r.height) - 4)).data;
      const colours = new Set(); let notWhite = 0;
      for (let i = 0; i < d.length; i += 4) {
        if (d[i] < 245 || d[i + 1] < 245 || d[i + 2] < 245) notWhite++;
        if (colours.size < 64) colours.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]);
      }
      out[id] = { notWhite: notWhite / (d.length / 4), colours: colours.size };
    }
    resolve(out);
  };
  img.src = 'data:image/png;base64,${shotRes.data}';
})`);
log("screenshot pixels:", JSON.stringify(blank));
for (const [id, v] of Object.entries(blank)) {
  const charts = id.endsWith("chart");
  // Maps and frames fill their canvas; a chart's lines and labels cover a few percent.
  if (v.colours < 3 || v.notWhite < (charts ? 0.01 : 0.3)) fail(`#${id} is blank in the screenshot: ${JSON.stringify(v)}`);
}
// 5. The expected elements, and a clean console.
const dom = await js(`({ rows: document.querySelectorAll('tr.run').length,
  cells: [...${row}.cells].map((c) => c.textContent),
  reportCells: [...document.querySelectorAll('#report tbody tr:first-child td')].map((c) => c.textContent),
  series: document.querySelectorAll('#series figure canvas').length,
  status: ${row}.dataset.status, polls: window.dashboard.polls })`);
log("dom:", JSON.stringify(dom));
if (dom.series < 3) fail("fewer than three series charts of the run");
if (dom.cells.length !== 11 || dom.cells[0] !== runId || dom.cells[2] !== "mpg" || dom.cells[6] !== "finished")
  fail("the run's row reads " + JSON.stringify(dom.cells));
if (dom.reportCells.length !== 6 || dom.reportCells[1] !== "mpg" || !/^\d+\.\d \(one seed\)$/.test(dom.reportCells[2]))
  fail("the report's row reads " + JSON.stringify(dom.reportCells));
if (errors.length) fail("browser console errors:\n  " + errors.join("\n  "));
log("ok: the run appeared, its curve grew live, maps and the episode rendered, no console errors");
cleanup();
process.exit(0);
