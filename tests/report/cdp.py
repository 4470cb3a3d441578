"""A page in headless Chromium, driven over the DevTools protocol, as a reader's browser sees it.

Only for the tests: it starts the browser of :func:`loadid_cli.report.browser.find_browser` on a
throw-away profile with ``--remote-debugging-port=0`` (a loopback port the browser picks), opens
one tab, and records what a reader would notice: console errors, uncaught exceptions, failed
or external requests. :meth:`Page.check` measures the figures and tables at a window width.
"""

from __future__ import annotations

import base64
import json
import re
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import websocket

from loadid_cli.report.browser import browser_command

__all__ = ["Page", "PageReport"]

_LISTENING = re.compile(r"DevTools listening on (ws://\S+)")
_TIMEOUT_S = 60.0

# Measured in the page: figures (embedded images, inline SVGs and the linked figure files,
# loaded as images), tables (caption, cells wider than their column, table wider than its
# box) and the page's own width against the window's.
_MEASURE = """
(async () => {
  const loaded = (im) => new Promise((done) => {
    if (im.complete) { done(); return; }
    im.addEventListener('load', done); im.addEventListener('error', done);
  });
  const out = {images: [], files: [], tables: [], overflow: [],
               pageWidth: document.documentElement.scrollWidth, window: window.innerWidth};
  for (const im of document.images) {
    await loaded(im);
    out.images.push({alt: im.alt, width: im.naturalWidth, height: im.naturalHeight,
                     shown: im.getBoundingClientRect().width});
  }
  for (const svg of document.querySelectorAll('svg')) {
    const b = svg.getBoundingClientRect();
    out.images.push({alt: svg.getAttribute('aria-label') || '', width: b.width,
                     height: b.height, shown: b.width});
  }
  const links = [...document.querySelectorAll('a[href]')].map((a) => a.getAttribute('href'))
    .filter((h) => /\\.(png|svg)$/i.test(h));
  for (const href of links) {
    const im = new Image();
    const ok = new Promise((done) => {
      im.onload = () => done(true); im.onerror = () => done(false);
    });
    im.src = href;
    out.files.push({href, ok: await ok, width: im.naturalWidth, height: im.naturalHeight});
  }
  for (const t of document.querySelectorAll('table')) {
    const cap = t.querySelector(':scope > caption');
    const box = t.parentElement.getBoundingClientRect();
    out.tables.push({caption: cap ? cap.textContent.trim() : '',
                     width: t.getBoundingClientRect().width, room: box.width});
    for (const c of t.querySelectorAll('td, th')) {
      if (c.scrollWidth > c.clientWidth + 1) {
        out.overflow.push({table: cap ? cap.textContent.trim() : '',
                           text: c.textContent.slice(0, 60),
                           need: c.scrollWidth, have: c.clientWidth});
      }
    }
  }
  return out;
})()
"""


@dataclass
class PageReport:
    """What one page showed at one window width."""

    width: int
    images: list[dict]
    files: list[dict]
    tables: list[dict]
    overflow: list[dict]
    page_width: int
    window: int
    screenshot: Path | None = None

    def problems(self) -> list[str]:
        """Everything a reader would see as broken, one line each (empty: none)."""
        out = []
        for im in self.images:
            if not (im["width"] > 0 and im["height"] > 0):
                out.append(f"{self.width}px: figure {im['alt']!r} has no size (not loaded)")
            if not im.get("alt"):
                out.append(f"{self.width}px: a figure has no alt text")
        for f in self.files:
            if not (f["ok"] and f["width"] > 0 and f["height"] > 0):
                out.append(f"{self.width}px: linked figure file {f['href']} does not load")
        for t in self.tables:
            if not t["caption"]:
                out.append(f"{self.width}px: a table has no caption")
            if t["width"] > t["room"] + 1:
                out.append(f"{self.width}px: table {t['caption']!r} is {t['width']:.0f}px wide "
                           f"in {t['room']:.0f}px")
        out += [f"{self.width}px: cell {c['text']!r} of {c['table']!r} overflows "
                f"({c['need']} > {c['have']} px)" for c in self.overflow]
        if self.page_width > self.window:
            out.append(f"{self.width}px: the page is {self.page_width}px wide")
        return out


@dataclass
class Page:
    """One browser tab. Use as a context manager; :meth:`open` a file, then :meth:`check`."""

    browser: str
    profile: Path
    events: list[dict] = field(default_factory=list)

    def __enter__(self) -> Page:
        cmd = browser_command(self.browser, self.profile) + ["--remote-debugging-port=0",
                                                             "about:blank"]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True)
        url = None
        deadline = time.monotonic() + _TIMEOUT_S
        while url is None and time.monotonic() < deadline:
            line = self._proc.stderr.readline()
            if not line and self._proc.poll() is not None:
                break
            m = _LISTENING.search(line)
            url = m.group(1) if m else None
        if url is None:
            self._proc.kill()
            raise RuntimeError(f"{self.browser} did not open its DevTools port")
        self._ws = websocket.create_connection(url, timeout=_TIMEOUT_S, suppress_origin=True)
        self._id = 0
        target = self._send("Target.createTarget", {"url": "about:blank"})["targetId"]
        self._session = self._send("Target.attachToTarget",
                                   {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.send(f"{domain}.enable")
        return self

    def __exit__(self, *exc) -> None:
        try:
            self._send("Browser.close")
        except Exception:  # noqa: BLE001 - the browser may be gone already
            pass
        self._ws.close()
        try:
            self._proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._proc.stderr.close()

    # -- protocol ---------------------------------------------------------------------------
    def _send(self, method: str, params: dict | None = None, session: str | None = None):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        self._ws.send(json.dumps(msg))
        while True:
            reply = json.loads(self._ws.recv())
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            if "method" in reply:
                self.events.append(reply)

    def send(self, method: str, params: dict | None = None):
        return self._send(method, params, self._session)

    def _wait_for(self, method: str, since: int) -> None:
        deadline = time.monotonic() + _TIMEOUT_S
        while not any(e["method"] == method for e in self.events[since:]):
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {method} within {_TIMEOUT_S:g} s")
            self.events.append(json.loads(self._ws.recv()))

    # -- what a test uses --------------------------------------------------------------------
    def open(self, path: Path, width: int = 1280) -> None:
        """Load a file in a window ``width`` px wide and wait for its load event."""
        self.resize(width)
        since = len(self.events)
        self.send("Page.navigate", {"url": path.resolve().as_uri()})
        self._wait_for("Page.loadEventFired", since)

    def resize(self, width: int, height: int = 900) -> None:
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})

    def errors(self) -> list[str]:
        """Console errors, uncaught exceptions, failed requests and requests off the page's
        own file (a self-contained page makes none)."""
        out = []
        for e in self.events:
            m, p = e["method"], e.get("params", {})
            if m == "Runtime.exceptionThrown":
                d = p["exceptionDetails"]
                out.append("exception: " + d.get("exception", {}).get("description",
                                                                       d.get("text", "")))
            elif m == "Runtime.consoleAPICalled" and p["type"] in ("error", "assert"):
                out.append("console: " + " ".join(str(a.get("value", a.get("description")))
                                                  for a in p["args"]))
            elif m == "Log.entryAdded" and p["entry"]["level"] == "error":
                out.append(f"log: {p['entry']['text']} {p['entry'].get('url', '')}")
            elif m == "Network.loadingFailed":
                out.append(f"request failed: {p.get('errorText')} ({p.get('type')})")
            elif m == "Network.requestWillBeSent":
                url = p["request"]["url"]
                if not url.startswith(("file:", "data:", "about:")):
                    out.append(f"external request: {url}")
        return out

    def check(self, width: int, shot: Path | None = None) -> PageReport:
        """Measure the page at ``width`` px (and save a full-page screenshot to ``shot``)."""
        self.resize(width)
        res = self.send("Runtime.evaluate", {"expression": _MEASURE, "awaitPromise": True,
                                             "returnByValue": True})
        if "exceptionDetails" in res:
            raise RuntimeError(f"measuring the page failed: {res['exceptionDetails']}")
        v = res["result"]["value"]
        rep = PageReport(width, v["images"], v["files"], v["tables"], v["overflow"],
                         v["pageWidth"], v["window"])
        if shot is not None:
            size = self.send("Page.getLayoutMetrics")["cssContentSize"]
            png = self.send("Page.captureScreenshot", {
                "format": "png", "captureBeyondViewport": True,
                "clip": {"x": 0, "y": 0, "width": width, "height": size["height"], "scale": 1}})
            shot.write_bytes(base64.b64decode(png["data"]))
            rep.screenshot = shot
        return rep
