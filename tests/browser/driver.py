"""Drive headless Chromium through the dashboard of a run that is training, and check what a
person would see.

The DevTools protocol runs over Chromium's `--remote-debugging-pipe` (JSON messages ended by
NUL on file descriptors 3 and 4), so the driver needs nothing beyond Python's standard library
and the browser: no WebSocket client, no Node, no Selenium.

usage: python3 driver.py CHROMIUM URL RUN_ID SCREENSHOT PROFILE_DIR COMMIT
"""

import base64
import fcntl
import json
import os
import re
import subprocess
import sys
import threading
import time

CHROMIUM, URL, RUN_ID, SHOT, PROFILE, COMMIT = sys.argv[1:7]
DEADLINE = time.monotonic() + 150


def log(*a):
    print("[browser]", *a, flush=True)


class Fail(Exception):
    pass


class Browser:
    """One Chromium process and its protocol pipe."""

    def __init__(self):
        to_r, to_w = os.pipe()  # we write commands, Chromium reads fd 3
        from_r, from_w = os.pipe()  # Chromium writes fd 4, we read
        # Chromium's ends, moved above 3 and 4 so that placing them there clobbers nothing.
        for name in ("to_r", "from_w"):
            fd = locals()[name]
            high = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10)
            os.close(fd)
            if name == "to_r":
                to_r = high
            else:
                from_w = high
        args = [
            "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
            "--no-first-run", "--no-default-browser-check", "--disable-extensions",
            "--remote-debugging-pipe", f"--user-data-dir={PROFILE}", "--window-size=1300,1000",
            "about:blank",
        ]
        # bash (dash takes one-digit descriptors only) puts the two pipe ends on the descriptors Chromium reads and writes.
        self.proc = subprocess.Popen(
            ["bash", "-c", f'exec "$0" "$@" 3<&{to_r} 4>&{from_w} {to_r}<&- {from_w}>&-',
             CHROMIUM, *args],
            pass_fds=(to_r, from_w), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        os.close(to_r)
        os.close(from_w)
        self.out = os.fdopen(to_w, "wb", buffering=0)
        self.inp = os.fdopen(from_r, "rb", buffering=0)
        self.next_id = 1
        self.replies = {}
        self.cv = threading.Condition()
        self.errors = []
        self.stderr_tail = []
        threading.Thread(target=self._read, daemon=True).start()
        threading.Thread(target=self._drain_stderr, daemon=True).start()

    def _drain_stderr(self):
        for line in self.proc.stderr:
            self.stderr_tail = (self.stderr_tail + [line.decode(errors="replace")])[-20:]

    def _read(self):
        buf = b""
        while True:
            chunk = self.inp.read(65536)
            if not chunk:
                with self.cv:
                    self.replies[None] = "closed"
                    self.cv.notify_all()
                return
            buf += chunk
            while b"\0" in buf:
                raw, buf = buf.split(b"\0", 1)
                self._message(json.loads(raw))

    def _message(self, m):
        if "id" in m:
            with self.cv:
                self.replies[m["id"]] = m
                self.cv.notify_all()
            return
        method, p = m.get("method"), m.get("params", {})
        if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in p["args"])
            self.errors.append(f"console.{p['type']}: {text}")
        elif method == "Runtime.exceptionThrown":
            d = p["exceptionDetails"]
            self.errors.append("exception: " + (d.get("exception", {}).get("description") or d["text"]))
        elif method == "Log.entryAdded" and p["entry"]["level"] == "error":
            self.errors.append(f"log: {p['entry']['text']} {p['entry'].get('url', '')}")

    def send(self, method, params=None, session=None, timeout=30):
        i = self.next_id
        self.next_id += 1
        msg = {"id": i, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        self.out.write(json.dumps(msg).encode() + b"\0")
        end = time.monotonic() + timeout
        with self.cv:
            while i not in self.replies:
                if None in self.replies:
                    raise Fail(f"chromium closed its pipe:\n{''.join(self.stderr_tail)}")
                left = end - time.monotonic()
                if left <= 0:
                    raise Fail(f"no reply to {method} in {timeout} s")
                self.cv.wait(left)
            r = self.replies.pop(i)
        if "error" in r:
            raise Fail(f"{method}: {json.dumps(r['error'])}")
        return r["result"]

    def close(self):
        try:
            self.proc.terminate()
            self.proc.wait(10)
        except Exception:  # already gone, or stuck: kill it
            self.proc.kill()


def main(b):
    target = b.send("Target.createTarget", {"url": "about:blank"})["targetId"]
    sid = b.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]

    def s(method, params=None):
        return b.send(method, params, sid)

    for domain in ["Runtime", "Log", "Page"]:
        s(f"{domain}.enable")
    s("Emulation.setDeviceMetricsOverride",
      {"width": 1300, "height": 1000, "deviceScaleFactor": 1, "mobile": False})
    s("Page.navigate", {"url": f"{URL}?run={RUN_ID}"})

    def js(expr):
        r = s("Runtime.evaluate", {"expression": expr, "returnByValue": True, "awaitPromise": True})
        if "exceptionDetails" in r:
            raise Fail("evaluate: " + json.dumps(r["exceptionDetails"]))
        return r["result"].get("value")

    def until(what, expr, pred=bool):
        while True:
            v = js(expr)
            if pred(v):
                return v
            if time.monotonic() > DEADLINE:
                raise Fail(f"timed out waiting for {what} (last: {json.dumps(v)}); "
                           f"errors: {'; '.join(b.errors)}")
            time.sleep(0.5)

    row = f"document.querySelector('tr.run[data-id={json.dumps(RUN_ID)}]')"
    row_state = (f"(() => {{ const r = {row}; return r ? {{ status: r.dataset.status, "
                 "evals: +r.dataset.evals } : null; })()")
    points = "+document.getElementById('runs-chart').dataset.points"
    episode_of = "document.getElementById('episode').dataset.iteration || null"

    # 1. The run appears, running, with a first evaluation on its curve.
    first = until("the run in the table", row_state, lambda v: v and v["evals"] >= 1)
    log("run listed:", json.dumps(first))
    if first["status"] != "running":
        raise Fail(f"the run was {first['status']} when first seen; it should still be training")
    pts1 = js(points)
    # 2. Its curve gains points while it trains (a later poll of the DOM, without a reload).
    second = until("the curve to gain points", row_state, lambda v: v and v["evals"] > first["evals"])
    pts2 = until("the chart to draw them", points, lambda v: v > pts1)
    log(f"curve grew: {first['evals']} → {second['evals']} evaluations, chart {pts1} → {pts2} "
        f"points (status {second['status']})")
    if js("performance.getEntriesByType('navigation').length") != 1:
        raise Fail("the page reloaded")
    # 3. A heatmap and a checkpoint's episode while it runs; the final policy's once it ends.
    until("the reward maps", "+(document.getElementById('map-d').dataset.cells || 0)",
          lambda v: v > 0)
    live = until("an episode of a checkpoint's policy", episode_of, lambda v: v is not None)
    status = js(f"{row}.dataset.status")
    log(f"episode of policy {live} shown while the run was {status}")
    if live == "final" and status != "finished":
        raise Fail("the final policy was replayed before the run finished")
    comps = until("the reward components chart",
                  "(() => { const f = document.getElementById('components'); "
                  "return f && !f.hidden ? +f.dataset.lines : 0; })()", lambda v: v >= 2)
    log(f"reward components chart: {comps} lines")
    until("the run to finish", row_state, lambda v: v and v["status"] == "finished")
    until("the final policy's episode", episode_of, lambda v: v == "final")
    until("the episode animation", "+(document.getElementById('episode').dataset.frames || 0)",
          lambda v: v > 1)
    f1 = js("document.getElementById('episode').dataset.frame")
    time.sleep(0.4)
    f2 = js("document.getElementById('episode').dataset.frame")
    if f1 == f2:
        raise Fail(f"the episode does not animate (frame {f1} then {f2})")
    log(f"episode plays: frame {f1} → {f2}")
    until("the report row", "document.querySelectorAll('#report tbody tr').length",
          lambda v: v >= 1)
    time.sleep(0.8)

    # 4. A screenshot; its pixels where the maps, the episode and the charts are must not be
    # blank.
    clip = js("(() => { const r = document.querySelector('main').getBoundingClientRect(); "
              "return { w: Math.ceil(document.documentElement.scrollWidth), "
              "h: Math.ceil(r.bottom + window.scrollY + 10) }; })()")
    shot = s("Page.captureScreenshot", {
        "format": "png", "captureBeyondViewport": True,
        "clip": {"x": 0, "y": 0, "width": clip["w"], "height": clip["h"], "scale": 1},
    })["data"]
    with open(SHOT, "wb") as f:
        f.write(base64.b64decode(shot))
    log(f"screenshot {clip['w']}×{clip['h']} → {SHOT}")
    ids = ["map-d", "map-p", "episode", "runs-chart", "methods-chart", "components"]
    blank = js("""new Promise((resolve) => {
  const img = new Image();
  img.onload = () => {
    const c = document.createElement('canvas'); c.width = img.width; c.height = img.height;
    const g = c.getContext('2d'); g.drawImage(img, 0, 0);
    const out = {};
    for (const id of %s) {
      let e = document.getElementById(id);
      if (e.tagName !== 'CANVAS') e = e.querySelector('canvas');
      const r = e.getBoundingClientRect();
      const x = Math.round(r.left + window.scrollX), y = Math.round(r.top + window.scrollY);
      const d = g.getImageData(x + 2, y + 2, Math.max(1, Math.round(r.width) - 4),
                               Math.max(1, Math.round(r.height) - 4)).data;
      const colours = new Set(); let notWhite = 0;
      for (let i = 0; i < d.length; i += 4) {
        if (d[i] < 245 || d[i + 1] < 245 || d[i + 2] < 245) notWhite++;
        if (colours.size < 64) colours.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]);
      }
      out[id] = { notWhite: notWhite / (d.length / 4), colours: colours.size };
    }
    resolve(out);
  };
  img.src = 'data:image/png;base64,%s';
})""" % (json.dumps(ids), shot))
    log("screenshot pixels:", json.dumps(blank))
    for i, v in blank.items():
        charts = i.endswith("chart") or i == "components"
        # Maps and frames fill their canvas; a chart's lines and labels cover a few percent.
        if v["colours"] < 3 or v["notWhite"] < (0.01 if charts else 0.3):
            raise Fail(f"#{i} is blank in the screenshot: {json.dumps(v)}")

    # 5. The expected elements, and a clean console.
    dom = js(f"""({{ rows: document.querySelectorAll('tr.run').length,
      cells: [...{row}.cells].map((c) => c.textContent),
      reportCells: [...document.querySelectorAll('#report tbody tr:first-child td')].map((c) => c.textContent),
      series: document.querySelectorAll('#series figure canvas').length,
      status: {row}.dataset.status, polls: window.dashboard.polls }})""")
    log("dom:", json.dumps(dom))
    if dom["series"] < 3:
        raise Fail("fewer than three series charts of the run")
    cells = dom["cells"]
    if len(cells) != 11 or cells[0] != RUN_ID or cells[2] != "mpg" or cells[6] != "finished":
        raise Fail("the run's row reads " + json.dumps(cells))
    if cells[5] != COMMIT:
        raise Fail(f"the commit cell reads {cells[5]!r}, the binary was built from {COMMIT!r}")
    rep = dom["reportCells"]
    if len(rep) != 6 or rep[1] != "mpg" or not re.fullmatch(r"\d+\.\d \(one seed\)", rep[2]):
        raise Fail("the report's row reads " + json.dumps(rep))
    if b.errors:
        raise Fail("browser console errors:\n  " + "\n  ".join(b.errors))
    log("ok: the run appeared, its curve grew live, maps and a checkpoint's episode rendered "
        "while it trained, the final episode after, no console errors")


if __name__ == "__main__":
    browser = Browser()
    try:
        main(browser)
    except Fail as e:
        print("[browser] FAIL:", e, file=sys.stderr, flush=True)
        sys.exit(1)
    finally:
        browser.close()
