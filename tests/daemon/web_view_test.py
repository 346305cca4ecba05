#!/usr/bin/env python3
"""The web view (docs/api.md, "Web view") end to end, python3 standard library only.

  web_view_test.py cli     --mozard-map EXE --world DIR
      mozard-map view: its errors (missing map, not a map, busy port), the page's files and the
      map endpoints with good and bad query strings, SIGTERM.
  web_view_test.py browser --mozardd EXE --mozard EXE --mozard-map EXE --world DIR --localizer YAML
                           --out DIR
      mozardd fed a session by `mozard feed` while headless Chromium shows the page: the pose
      marker and the status panel must follow the stream; then the map-only page of
      `mozard-map view`. Screenshots go to --out. Exit 77 (skipped) when Chromium is absent.

Chromium is driven over the DevTools protocol on a pipe (--remote-debugging-pipe: JSON messages
separated by NUL bytes on file descriptors 3 and 4), so no WebSocket client is needed.
"""
import argparse
import base64
import fcntl
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

SKIP = 77
TOKEN = "web-view-test-token"
failures = []


def check(condition, what):
    print(("ok    " if condition else "FAIL  ") + what, flush=True)
    if not condition:
        failures.append(what)
    return condition


def get(url):
    """(status, headers, body bytes) of a GET; HTTP errors are answers too."""
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status, r.headers, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.headers, e.read()


def get_json(url):
    status, _, body = get(url)
    return status, json.loads(body)


def wait_until(predicate, timeout_s, step_s=0.1):
    end = time.time() + timeout_s
    while time.time() < end:
        value = predicate()
        if value:
            return value
        time.sleep(step_s)
    return predicate()


class Server:
    """A child process that prints its URL on its first stdout line."""

    def __init__(self, argv, marker, log_path):
        self.log = open(log_path, "w")
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self.log, text=True)
        line = self.proc.stdout.readline()
        self.url = None
        if marker in line:
            rest = line.split(marker, 1)[1]
            self.url = "http://" + rest.split()[0].rstrip("/")
        self.first_line = line

    def stop(self):
        """SIGTERM; the exit code (None when it did not exit within 30 s)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return None
        finally:
            self.log.close()


def start_view(mozard_map, map_path, tmp, port=0):
    return Server([mozard_map, "view", map_path, "--port", str(port)], "on http://",
                  os.path.join(tmp, "view.log"))


def box_query(extent, shrink=0.0):
    (x0, y0), (x1, y1) = extent["min"], extent["max"]
    dx, dy = (x1 - x0) * shrink, (y1 - y0) * shrink
    return "min_x=%.3f&min_y=%.3f&max_x=%.3f&max_y=%.3f" % (x0 + dx, y0 + dy, x1 - dx, y1 - dy)


# ---- mozard-map view without a browser ----------------------------------------------------------

def run_cli(args):
    tmp = tempfile.mkdtemp(prefix="mozard_web_cli_")
    map_path = os.path.join(args.world, "map.mzmap")

    def view_fails(map_arg, port, code, text, what):
        r = subprocess.run([args.mozard_map, "view", map_arg, "--port", str(port)],
                           capture_output=True, text=True, timeout=30)
        check(r.returncode == code and text in r.stderr,
              "%s: exit %d, stderr says '%s' (got %d: %s)" % (what, code, text, r.returncode,
                                                               r.stderr.strip()))

    view_fails(os.path.join(tmp, "missing.mzmap"), 0, 3, "missing.mzmap", "a missing map")
    corrupt = os.path.join(tmp, "corrupt.mzmap")
    with open(corrupt, "w") as f:
        f.write("this is not an SQLite file\n" * 100)
    view_fails(corrupt, 0, 4, "corrupt.mzmap", "a file that is not a map")
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    view_fails(map_path, busy.getsockname()[1], 1, "the port is in use", "a busy port")
    busy.close()

    view = start_view(args.mozard_map, map_path, tmp)
    if not check(view.url is not None, "mozard-map view prints its URL: " + view.first_line.strip()):
        view.stop()
        return
    url = view.url
    status, headers, body = get(url + "/")
    check(status == 200 and headers["Content-Type"].startswith("text/html") and
          b"/web/view.js" in body, "GET / is the page")
    check("default-src 'self'" in (headers["Content-Security-Policy"] or ""),
          "the page has a content security policy")
    status, _, body = get(url + "/web/vendor/leaflet-1.9.4/leaflet.js")
    check(status == 200 and b"Leaflet 1.9.4" in body[:300], "the vendored Leaflet is served")
    status, _, body = get(url + "/web/vendor/leaflet-1.9.4/LICENSE")
    check(status == 200 and b"BSD" in body, "Leaflet's license is served")

    status, info = get_json(url + "/v1/map/info")
    check(status == 200 and info["code"] == "ok" and len(info["sessions"]) == 1 and
          info["extent"] is not None and info["geo_reference"] is not None,
          "/v1/map/info: one session, an extent, the geo-reference")
    status, layers = get_json(url + "/v1/map/layers")
    names = {l["name"]: l["kind"] for l in layers["layers"]}
    check(status == 200 and names.get("curb_points") == "curb_points",
          "/v1/map/layers lists the map's layers with their kinds: %s" % names)

    whole = box_query(info["extent"])
    status, all_points = get_json(url + "/v1/map/elements?layer=curb_points&" + whole)
    ids_all = {e["id"] for e in all_points["elements"]}
    check(status == 200 and len(ids_all) > 0 and all_points["kind"] == "curb_points" and
          all(len(e["points"]) > 0 for e in all_points["elements"]),
          "/v1/map/elements: %d raw curb point sets in the extent" % len(ids_all))
    # Thinning for drawing: one point per 1 m cell, and every cell of the full set still has one.
    status, thin = get_json(url + "/v1/map/elements?layer=curb_points&resolution=1&" + whole)
    cells = lambda elements: {(math.floor(x), math.floor(y)) for e in elements for x, y in e["points"]}
    thin_points = sum(len(e["points"]) for e in thin["elements"])
    all_cells, thin_cells = cells(all_points["elements"]), cells(thin["elements"])
    check(status == 200 and thin_points <= 1.01 * len(all_cells) + 5 and
          len(thin_cells) >= 0.99 * len(all_cells),
          "resolution=1 thins %d raw curb points to %d, covering %d of %d occupied 1 m cells" %
          (sum(len(e["points"]) for e in all_points["elements"]), thin_points, len(thin_cells),
           len(all_cells)))
    status, part = get_json(url + "/v1/map/elements?layer=curb_points&" +
                            box_query(info["extent"], 0.3))
    ids_part = {e["id"] for e in part["elements"]}
    check(status == 200 and 0 < len(ids_part) < len(ids_all) and ids_part <= ids_all,
          "a smaller box gives a subset (%d of %d)" % (len(ids_part), len(ids_all)))
    status, far = get_json(url + "/v1/map/elements?layer=curb_points&min_x=1e6&min_y=1e6"
                                 "&max_x=1000100&max_y=1000100")
    check(status == 200 and far["elements"] == [], "a box far from the map is empty")
    status, vertices = get_json(url + "/v1/map/vertices?" + box_query(info["extent"], 0.3))
    (x0, y0), (x1, y1) = info["extent"]["min"], info["extent"]["max"]
    inside = all(x0 + 0.3 * (x1 - x0) - 1e-3 <= v["position"][0] <= x1 - 0.3 * (x1 - x0) + 1e-3
                 for v in vertices["vertices"])
    check(status == 200 and len(vertices["vertices"]) > 0 and inside,
          "/v1/map/vertices: %d vertices, all inside the box" % len(vertices["vertices"]))

    bad = [
        ("/v1/map/elements?" + whole, 400, "layer: required"),
        ("/v1/map/elements?layer=poles&" + whole, 404, "no layer 'poles'"),
        ("/v1/map/elements?layer=curb_points&min_x=abc&min_y=0&max_x=1&max_y=1", 400,
         "min_x: required finite number"),
        ("/v1/map/elements?layer=curb_points&min_x=nan&min_y=0&max_x=1&max_y=1", 400, "min_x"),
        ("/v1/map/elements?layer=curb_points&min_x=0&min_y=0&max_x=1e400&max_y=1", 400, "max_x"),
        ("/v1/map/elements?layer=curb_points&min_y=0&max_x=1&max_y=1", 400, "min_x: required"),
        ("/v1/map/elements?layer=curb_points&min_x=5&min_y=0&max_x=1&max_y=1", 400,
         "the box is empty"),
        ("/v1/map/elements?layer=curb_points&min_x=0&min_y=0&max_x=2001&max_y=1", 400,
         "larger than 2000 m"),
        ("/v1/map/vertices?min_x=0&min_y=0&max_x=1&max_y=1&resolution=-1", 400,
         "resolution: must be in [0, 100]"),
        ("/v1/map/vertices?min_x=0&min_y=0&max_x=1&max_y=1&session=1", 400,
         "unknown query parameter 'session'"),
        ("/v1/map/layers?x=1", 400, "unknown query parameter 'x'"),
        ("/v1/status", 404, "mozard-map view serves the map only"),
    ]
    for path, code, text in bad:
        status, body = get_json(url + path)
        check(status == code and text in body.get("message", "") and "code" in body,
              "GET %s: %d '%s' (got %d: %s)" % (path, code, text, status, body.get("message")))
    check(view.stop() == 0, "mozard-map view exits 0 on SIGTERM")
    shutil.rmtree(tmp, ignore_errors=True)


# ---- the browser -------------------------------------------------------------------------------

class Chromium:
    """Headless Chromium and one page, over the DevTools protocol on a pipe."""

    def __init__(self, exe, tmp):
        cmd_r, self.cmd_w = os.pipe()  # we write commands; Chromium reads them on fd 3
        self.res_r, res_w = os.pipe()  # Chromium answers on fd 4

        def to_fds_3_and_4():
            r = fcntl.fcntl(cmd_r, fcntl.F_DUPFD, 10)
            w = fcntl.fcntl(res_w, fcntl.F_DUPFD, 10)
            os.dup2(r, 3)
            os.dup2(w, 4)

        self.log = open(os.path.join(tmp, "chromium.log"), "w")
        self.proc = subprocess.Popen(
            [exe, "--headless", "--no-sandbox", "--disable-gpu", "--remote-debugging-pipe",
             "--user-data-dir=" + os.path.join(tmp, "profile"), "--no-first-run",
             "--no-default-browser-check", "--disable-extensions", "--disable-sync",
             "--disable-background-networking", "--disable-component-update",
             "--hide-scrollbars", "--mute-audio", "about:blank"],
            preexec_fn=to_fds_3_and_4, close_fds=False, stdin=subprocess.DEVNULL,
            stdout=self.log, stderr=self.log)
        os.close(cmd_r)
        os.close(res_w)
        self.buffer = b""
        self.next_id = 0
        self.session = None
        self.errors = []  # exceptions and console errors of the page

    def _read_message(self):
        while b"\0" not in self.buffer:
            chunk = os.read(self.res_r, 1 << 16)
            if not chunk:
                raise RuntimeError("Chromium closed the DevTools pipe (see chromium.log)")
            self.buffer += chunk
        message, self.buffer = self.buffer.split(b"\0", 1)
        return json.loads(message)

    def send(self, method, params=None, session=True):
        self.next_id += 1
        message = {"id": self.next_id, "method": method, "params": params or {}}
        if session and self.session:
            message["sessionId"] = self.session
        os.write(self.cmd_w, json.dumps(message).encode() + b"\0")
        while True:
            m = self._read_message()
            if m.get("id") == self.next_id:
                if "error" in m:
                    raise RuntimeError("%s: %s" % (method, m["error"]))
                return m["result"]
            self._event(m)

    def _event(self, m):
        method, p = m.get("method"), m.get("params", {})
        if method == "Runtime.exceptionThrown":
            self.errors.append(p["exceptionDetails"].get("exception", {}).get(
                "description", p["exceptionDetails"].get("text")))
        elif method == "Runtime.consoleAPICalled" and p.get("type") == "error":
            self.errors.append(" ".join(str(a.get("value", a.get("description")))
                                        for a in p.get("args", [])))
        elif method == "Log.entryAdded" and p["entry"]["level"] == "error":
            self.errors.append(p["entry"]["text"] + " " + p["entry"].get("url", ""))

    def open(self, url, width=1400, height=860):
        target = self.send("Target.createTarget", {"url": "about:blank"}, session=False)
        self.session = self.send("Target.attachToTarget",
                                 {"targetId": target["targetId"], "flatten": True},
                                 session=False)["sessionId"]
        for domain in ("Runtime", "Log", "Page"):
            self.send(domain + ".enable")
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
        self.send("Page.navigate", {"url": url})

    def eval(self, expression):
        r = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True})
        if "exceptionDetails" in r:
            details = r["exceptionDetails"]
            raise RuntimeError("%s: %s" % (expression, details.get("exception", {}).get(
                "description", details["text"])))
        return r["result"].get("value")

    def mouse(self, kind, x, y, **extra):
        self.send("Input.dispatchMouseEvent", dict(type=kind, x=x, y=y, **extra))

    def screenshot(self, path):
        data = base64.b64decode(self.send("Page.captureScreenshot", {"format": "png"})["data"])
        with open(path, "wb") as f:
            f.write(data)
        return len(data)

    def close(self):
        try:
            self.send("Browser.close", session=False)
            self.proc.wait(timeout=10)
        except Exception:  # a browser that does not close is killed
            self.proc.kill()
            self.proc.wait()
        os.close(self.cmd_w)
        os.close(self.res_r)
        self.log.close()


# What the test reads from the page: the panel's fields, the layer counts, the live shapes.
PAGE_STATE = """(() => {
  if (document.readyState !== 'complete') return {mode: 'none', ready: false, sequence: 0};
  const text = (id) => document.getElementById(id).textContent;
  const marker = document.querySelector('path.pose-marker');
  const traj = document.querySelector('path.trajectory');
  return {
    mode: document.body.dataset.mode, ready: document.body.dataset.ready === '1',
    sequence: Number(document.body.dataset.sequence || 0),
    state: text('state'), position: text('position'), connection: text('connection'),
    error: text('error'),
    marker: marker ? marker.getAttribute('d') : null,
    ellipse: !!document.querySelector('path.pose-ellipse'),
    heading: !!document.querySelector('path.pose-heading'),
    trajectory: traj ? traj.getAttribute('d').split('L').length : 0,
    layers: Object.fromEntries([...document.querySelectorAll('#layer-counts li')]
        .map((li) => [li.dataset.layer, Number(li.dataset.count || -1)])),
    switcher: [...document.querySelectorAll('.leaflet-control-layers-overlays label')]
        .map((l) => l.textContent.trim()),
    modalities: [...document.querySelectorAll('#modalities .modality')].map((m) => ({
        plugin: m.dataset.plugin, accepted: m.dataset.accepted === 'true',
        reason: m.querySelector('.reason').textContent})),
    trajectoryPoses: typeof live === 'undefined' ? 0 : live.trajectory.getLatLngs().length,
  };
})()"""


def check_map_layers(page, layer_names, what):
    check(set(page["layers"]) == set(layer_names) | {"vertices"},
          "%s: the layer list is the map's layers and the vertices: %s" % (what, page["layers"]))
    check(all(page["layers"][n] >= 0 for n in page["layers"]) and
          page["layers"].get("curb_points", 0) > 0 and page["layers"].get("vertices", 0) > 0,
          "%s: every layer is loaded; raw curb points and vertices are drawn" % what)
    check(len(page["switcher"]) >= len(page["layers"]),
          "%s: the layer switch has an entry per layer: %s" % (what, page["switcher"]))


def check_interaction(browser):
    """Leaflet's own pan, zoom and popups, by mouse events as a user makes them."""
    view = lambda: browser.eval("({zoom: map.getZoom(), x: map.getCenter().lng, "
                                "y: map.getCenter().lat})")
    before = view()
    browser.mouse("mouseMoved", 500, 400)
    browser.mouse("mouseWheel", 500, 400, deltaX=0, deltaY=-300)
    zoomed = wait_until(lambda: (lambda v: v if v["zoom"] > before["zoom"] else None)(view()), 5)
    check(zoomed is not None, "the mouse wheel zooms in (zoom %.2f -> %s)" %
          (before["zoom"], zoomed and "%.2f" % zoomed["zoom"]))
    time.sleep(0.5)
    start = view()
    browser.mouse("mousePressed", 500, 400, button="left", clickCount=1)
    for step in range(1, 11):
        browser.mouse("mouseMoved", 500 - 20 * step, 400, button="left")
    browser.mouse("mouseReleased", 300, 400, button="left", clickCount=1)
    moved = wait_until(lambda: (lambda v: v if v["x"] > start["x"] + 1 else None)(view()), 5)
    check(moved is not None, "dragging the map to the left pans it east (x %.1f -> %s)" %
          (start["x"], moved and "%.1f" % moved["x"]))
    # A click on a drawn vertex opens its popup. The pan glides on after the release (Leaflet's
    # inertia): aim only when the view holds still, or the click lands where the vertex was.
    def still():
        a = view()
        time.sleep(0.25)
        return a == view()
    wait_until(still, 5)
    point = browser.eval("""(() => {
      const group = layers.find((l) => l.kind === 'vertex').group;
      const size = map.getSize();
      for (const v of group.getLayers()) {
        const p = map.latLngToContainerPoint(v.getLatLng());
        if (p.x > 250 && p.y > 250 && p.x < size.x - 50 && p.y < size.y - 50) return [p.x, p.y];
      }
      return null;
    })()""")
    if check(point is not None, "a vertex is in view to click"):
        browser.mouse("mouseMoved", point[0], point[1])
        browser.mouse("mousePressed", point[0], point[1], button="left", clickCount=1)
        browser.mouse("mouseReleased", point[0], point[1], button="left", clickCount=1)
        popup = wait_until(lambda: browser.eval(
            "(document.querySelector('.leaflet-popup-content') || {}).textContent"), 5)
        check(popup is not None and popup.startswith("vertex · s1"),
              "clicking a vertex opens its popup: %s" % popup)
    # The layer switch: clicking "vertices" takes the layer off the map.
    box = browser.eval("""(() => {
      const label = [...document.querySelectorAll('.leaflet-control-layers-overlays label')]
          .find((l) => l.textContent.trim() === 'vertices');
      const r = label.querySelector('input').getBoundingClientRect();
      return [r.x + r.width / 2, r.y + r.height / 2];
    })()""")
    shown = "map.hasLayer(layers.find((l) => l.kind === 'vertex').group)"
    was_shown = browser.eval(shown)
    browser.mouse("mousePressed", box[0], box[1], button="left", clickCount=1)
    browser.mouse("mouseReleased", box[0], box[1], button="left", clickCount=1)
    hidden = wait_until(lambda: browser.eval("!" + shown), 5)
    check(was_shown and hidden, "the layer switch hides the vertices")


def run_browser(args):
    exe = shutil.which(os.environ.get("MOZARD_CHROMIUM", "chromium"))
    if not exe:
        print("SKIPPED: no 'chromium' on PATH (Debian package chromium, installed by "
              "scripts/setup.sh; or set MOZARD_CHROMIUM)")
        return SKIP
    tmp = tempfile.mkdtemp(prefix="mozard_web_browser_")
    os.makedirs(args.out, exist_ok=True)
    map_path = os.path.abspath(os.path.join(args.world, "map.mzmap"))
    config = os.path.join(tmp, "mozardd.yaml")
    with open(config, "w") as f:
        f.write("daemon:\n  port: 0\n  map: %s\n  localizer: %s\n  rig: %s\n  token: %s\n" %
                (map_path, os.path.abspath(args.localizer),
                 os.path.abspath(os.path.join(args.world, "s2", "session.yaml")), TOKEN))
    daemon = Server([args.mozardd, "--config", config], "listening on http://",
                    os.path.join(tmp, "mozardd.log"))
    browser = Chromium(exe, tmp)
    children = []  # killed if the test stops early
    try:
        if not check(daemon.url is not None, "mozardd listens: " + daemon.first_line.strip()):
            print(open(os.path.join(tmp, "mozardd.log")).read())
            return 1
        url = daemon.url
        layer_names = [l["name"] for l in get_json(url + "/v1/map/layers")[1]["layers"]]
        browser.open(url + "/")
        page = wait_until(lambda: (lambda p: p if p["ready"] and p["mode"] == "live" else None)(
            browser.eval(PAGE_STATE)), 30)
        if not check(page is not None, "the page loads in live mode"):
            print(browser.eval(PAGE_STATE), browser.errors)
            return 1
        check(page["marker"] is None and page["sequence"] == 0,
              "before any data: no pose marker, no frame")
        check_map_layers(page, layer_names, "live")

        # The first 30 s of the session: the estimator initializes from the GNSS fixes along the
        # motion and tracks on the curbs.
        feed_start = time.time()
        feed = subprocess.Popen([args.mozard, "feed", "--session", os.path.join(args.world, "s2"),
                                 "--url", url, "--speed", "max", "--duration", "30",
                                 "--token", TOKEN],
                                stdout=subprocess.DEVNULL, stderr=open(os.path.join(tmp, "feed.log"), "w"))
        children.append(feed)
        sequences, markers = set(), set()
        while feed.poll() is None:
            page = browser.eval(PAGE_STATE)
            if page["sequence"]:
                sequences.add(page["sequence"])
            if page["marker"]:
                markers.add(page["marker"])
            time.sleep(0.05)
        check(feed.returncode == 0, "mozard feed sends 30 s of the session (exit %d, %.1f s)" %
              (feed.returncode, time.time() - feed_start))
        check(len(sequences) >= 3 and len(markers) >= 3,
              "while the feed runs the panel and the marker update live: %d frame numbers, "
              "%d marker positions seen" % (len(sequences), len(markers)))

        final = get_json(url + "/v1/pose")[1]
        report = final["report"]
        page = wait_until(lambda: (lambda p: p if p["sequence"] == final["sequence"] else None)(
            browser.eval(PAGE_STATE)), 10)
        if not check(page is not None, "the panel reaches the daemon's last frame %d" %
                     final["sequence"]):
            return 1
        x, y = report["pose"]["position"][:2]
        check(page["state"] == report["state"] and
              page["position"] == "x %.2f m, y %.2f m" % (x, y),
              "the panel shows the last report: %s, %s" % (page["state"], page["position"]))
        check(page["marker"] is not None and page["ellipse"] and page["heading"],
              "the pose marker, its heading and its covariance ellipse are drawn")
        poses = len(get_json(url + "/v1/trajectory")[1]["poses"])
        check(page["trajectory"] >= 2 and page["trajectoryPoses"] == poses,
              "the trajectory is drawn and holds the daemon's %d poses (page: %d)" %
              (poses, page["trajectoryPoses"]))
        rows = {m["plugin"]: m for m in page["modalities"]}
        check("curbstones" in rows and all(
            rows[p["plugin"]]["accepted"] == p["accepted"] and
            rows[p["plugin"]]["reason"] == p["reason"] for p in report["plugins"]),
              "the modality table shows each plugin's verdict: %s" %
              [(m["plugin"], m["accepted"]) for m in page["modalities"]])
        check(page["connection"] == "live" and page["error"] == "",
              "the stream is connected and no error is shown")
        # Let the follow-pan's map requests land before the picture.
        time.sleep(0.5)
        size = browser.screenshot(os.path.join(args.out, "web_view_live.png"))
        check(size > 20000, "screenshot web_view_live.png (%d bytes)" % size)

        view = start_view(args.mozard_map, map_path, tmp)
        children.append(view.proc)
        if not check(view.url is not None, "mozard-map view starts: " + view.first_line.strip()):
            return 1
        browser.send("Page.navigate", {"url": view.url + "/"})
        page = wait_until(lambda: (lambda p: p if p["ready"] and p["mode"] == "map" else None)(
            browser.eval(PAGE_STATE)), 20)
        if check(page is not None, "mozard-map view: the page loads in map-only mode"):
            check_map_layers(page, layer_names, "map-only")
            check(page["connection"] == "map only" and page["marker"] is None,
                  "map-only: no live pose")
            size = browser.screenshot(os.path.join(args.out, "web_view_map.png"))
            check(size > 20000, "screenshot web_view_map.png (%d bytes)" % size)
            check_interaction(browser)
        view.stop()
        check(not browser.errors, "no script error or failed request in the page: %s" %
              browser.errors)
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
                child.wait()
        browser.close()
        check(daemon.stop() == 0, "mozardd exits 0 on SIGTERM")
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


def main():
    start = time.time()
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("part", choices=["cli", "browser"])
    parser.add_argument("--mozard-map", required=True)
    parser.add_argument("--world", required=True)
    parser.add_argument("--mozardd")
    parser.add_argument("--mozard")
    parser.add_argument("--localizer")
    parser.add_argument("--out", default=".")
    args = parser.parse_args()
    if not os.path.exists(os.path.join(args.world, "map.mzmap")):
        print("FAIL: no test world in %s (the daemon_world ctest fixture makes it)" % args.world)
        return 1
    code = run_cli(args) if args.part == "cli" else run_browser(args)
    if code == SKIP:
        return SKIP
    print(("%d failed" % len(failures) if failures else "all checks passed") +
          " (%.1f s)" % (time.time() - start))
    return 1 if failures or code else 0


if __name__ == "__main__":
    sys.exit(main())
