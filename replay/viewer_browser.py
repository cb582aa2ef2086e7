"""Rerun's own web viewer in headless Chromium: serve a recording on 127.0.0.1 and take still frames of it.

* :func:`ensure_browser` finds Debian's ``chromium``, ``node`` and the npm package
  ``playwright-core`` (in :data:`CACHE`); with ``install=True`` it installs what is
  missing (apt-get as root, npm), bounded by timeouts. Without them it returns
  ``None`` and the reason, so a caller can say what to install or skip visibly.
* :class:`ServedRecording` serves the files on a loopback HTTP port and runs the real
  ``rerun_cli/rerun`` binary (not the Python wrapper, whose child keeps the ports when
  the wrapper is killed) with ``--serve-web`` bound to 127.0.0.1 on a free port,
  analytics off, hosting the web viewer that opens them.
* :class:`ViewerPage` drives one browser page over a line protocol on stdin/stdout
  (a small Node script): ``shot NAME`` waits until two consecutive screenshots are
  identical and saves ``NAME.png``. Software WebGL (SwiftShader); WebGPU crashes
  under software rendering.

Used by :mod:`replay.viewer_snapshot` (``cpa-stream snapshot``) and the browser tests.
"""
from __future__ import annotations

import contextlib
import fcntl
import http.server
import json
import os
import shutil
import socket
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote, urlsplit

import numpy as np

__all__ = ["CACHE", "BrowserSetup", "ensure_browser", "ServedRecording", "ViewerPage", "ShotResult", "load_rgb",
           "distinct_colours", "install_hint"]

CACHE = Path(os.environ.get("CPA_STREAM_VIEWER_CACHE", "/tmp/cpa-stream-viewer"))
PLAYWRIGHT = "playwright-core@1"
GL_ARGS = ["--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox",
           "--disable-dev-shm-usage", "--no-first-run", "--disable-extensions"]


@dataclass(frozen=True)
class BrowserSetup:
    """Where the browser pieces are, and what installing them cost."""

    chromium: str
    node: str
    node_modules: Path
    install_s: float


def _run(cmd: list[str], timeout_s: float, log: list[str]) -> bool:
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s,
                           env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
    except (OSError, subprocess.TimeoutExpired) as exc:
        log.append(f"{' '.join(cmd[:4])}: {exc}")
        return False
    if p.returncode != 0:
        log.append(f"{' '.join(cmd[:4])}: exit {p.returncode}: {(p.stderr or p.stdout).strip()[-300:]}")
    return p.returncode == 0


def _apt_install(packages: list[str], timeout_s: float, log: list[str]) -> bool:
    if not shutil.which("apt-get") or os.geteuid() != 0:
        log.append(f"cannot install {', '.join(packages)}: no apt-get or not root")
        return False
    return (_run(["apt-get", "update", "-q"], timeout_s, log)
            and _run(["apt-get", "install", "-y", "-q", "--no-install-recommends", *packages], timeout_s, log))


def install_hint() -> str:
    """What a user runs to get the browser pieces (what ``install=True`` does)."""
    return (f"apt-get install chromium nodejs npm; npm install --prefix {CACHE} {PLAYWRIGHT} "
            "(or pass --install-browser)")


def ensure_browser(*, install: bool = False, timeout_s: float = 600.0) -> tuple[BrowserSetup | None, str]:
    """``(setup, "")`` when Chromium, node and playwright-core are there (installed first with ``install``),
    else ``(None, reason)``."""
    t0, log = time.monotonic(), []
    CACHE.mkdir(parents=True, exist_ok=True)
    with open(CACHE / ".lock", "w") as lock:          # other sessions may install at the same time
        fcntl.flock(lock, fcntl.LOCK_EX)
        if install and not shutil.which("chromium"):
            _apt_install(["chromium"], timeout_s, log)
        if install and not (shutil.which("node") and shutil.which("npm")):
            _apt_install(["nodejs", "npm"], timeout_s, log)
        node, npm, chromium = shutil.which("node"), shutil.which("npm"), shutil.which("chromium")
        modules = CACHE / "node_modules"
        if install and node and npm and not (modules / "playwright-core" / "package.json").is_file():
            _run([npm, "install", "--prefix", str(CACHE), "--no-audit", "--no-fund", "--silent", PLAYWRIGHT],
                 timeout_s, log)
    if not chromium:
        return None, "no chromium" + (" and it could not be installed: " + "; ".join(log) if install else "")
    if not node or not (modules / "playwright-core" / "package.json").is_file():
        return None, (f"no node or no npm playwright-core in {modules}"
                      + (" and it could not be installed: " + "; ".join(log) if install else ""))
    return BrowserSetup(chromium, node, modules, time.monotonic() - t0), ""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rerun_binary() -> Path:
    """The real viewer/server binary shipped inside the rerun-sdk wheel."""
    import rerun_cli

    return Path(rerun_cli.__file__).with_name("rerun")


def _wait_port(port: int, deadline: float, proc: subprocess.Popen) -> None:
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"rerun exited with {proc.returncode} before listening on {port}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise TimeoutError(f"rerun did not listen on 127.0.0.1:{port}")


class _Files(http.server.SimpleHTTPRequestHandler):
    """Serves exactly the files of one :class:`ServedRecording` (``/k/name``), readable by the viewer's origin."""

    files: dict[str, Path] = {}

    def translate_path(self, path: str) -> str:
        found = self.files.get(urlsplit(path).path)
        return str(found) if found is not None else "/nonexistent"

    def list_directory(self, path):
        self.send_error(404)

    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")   # the viewer is served from the other loopback port
        super().end_headers()

    def log_message(self, *args) -> None:
        pass


class ServedRecording(contextlib.AbstractContextManager):
    """Rerun's web viewer on 127.0.0.1 opening ``paths`` (.rrd / .rbl), which a loopback HTTP server serves.

    ``rerun --serve-web FILE`` would load the files into its own gRPC proxy, and in 0.41 that
    server then spins a core at 100 % for as long as it runs (two threads polling a finished
    source), which starved the browser on a 2-core machine: a picture took 35-40 s instead
    of 18-25. Given HTTP URLs, ``rerun`` hosts only the viewer and the page fetches the files.
    A file opened that way plays its timeline from the start unless its blueprint says
    ``following`` (:func:`recorders.blueprints.make_blueprint` does).
    """

    def __init__(self, *paths: str | Path, log_path: Path | None = None):
        self.paths = [Path(p).resolve() for p in paths]
        self.web_port = free_port()
        self.log_path = log_path
        self.proc: subprocess.Popen | None = None
        self._httpd: http.server.ThreadingHTTPServer | None = None
        self.urls: list[str] = []

    @property
    def viewer_url(self) -> str:
        query = "&".join(f"url={quote(u, safe='')}" for u in self.urls)
        return f"http://127.0.0.1:{self.web_port}/?{query}&renderer=webgl"

    def __enter__(self) -> ServedRecording:
        files = {f"/{k}/{quote(p.name)}": p for k, p in enumerate(self.paths)}
        handler = type("Files", (_Files,), {"files": files})
        self._httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=self._httpd.serve_forever, name="rrd-files", daemon=True).start()
        self.urls = [f"http://127.0.0.1:{self._httpd.server_address[1]}{name}" for name in files]
        out = open(self.log_path, "wb") if self.log_path else subprocess.DEVNULL
        self.proc = subprocess.Popen(
            [str(rerun_binary()), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(self.web_port),
             *self.urls],
            stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            env={**os.environ, "RERUN_ANALYTICS": "false"})
        _wait_port(self.web_port, time.monotonic() + 30, self.proc)
        return self

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()


_DRIVER = r"""
const { chromium } = require('playwright-core');
const fs = require('fs'); const path = require('path'); const readline = require('readline');
const [exe, url, width, height, argsJson] = process.argv.slice(2);
(async () => {
  const browser = await chromium.launch({ executablePath: exe, headless: true, args: JSON.parse(argsJson) });
  const page = await browser.newPage({ viewport: { width: +width, height: +height } });
  const errors = [];
  page.on('pageerror', e => errors.push(String(e).slice(0, 300)));
  page.on('console', m => { if (m.type() === 'error') errors.push(m.text().slice(0, 300)); });
  if (url !== '-') await page.goto(url);
  const rl = readline.createInterface({ input: process.stdin });
  for await (const line of rl) {
    const [cmd, out, timeoutS, intervalMs] = line.trim().split(' ');
    if (cmd === 'quit') break;
    if (cmd === 'goto') { await page.goto(out); console.log(JSON.stringify({ goto: out })); continue; }
    const t0 = Date.now(); let prev = null, stable = false, buf = null;
    while ((Date.now() - t0) / 1000 < +timeoutS) {
      await page.waitForTimeout(+intervalMs);
      buf = await page.screenshot();
      if (prev && buf.equals(prev)) { stable = true; break; }
      prev = buf;
    }
    fs.writeFileSync(out, buf);
    console.log(JSON.stringify({ out, stable, seconds: (Date.now() - t0) / 1000, errors }));
  }
  await browser.close();
})().catch(e => { console.log(JSON.stringify({ fatal: String(e) })); process.exit(3); });
"""


@dataclass(frozen=True)
class ShotResult:
    """One screenshot: where it is, whether two consecutive frames agreed, how long it took."""

    png: Path
    stable: bool
    seconds: float
    page_errors: tuple[str, ...]


class ViewerPage(contextlib.AbstractContextManager):
    """One headless-Chromium page on ``url``; :meth:`shot` waits for a still frame and saves it."""

    def __init__(self, setup: BrowserSetup, url: str = "-", *, width: int = 1600, height: int = 1000):
        self.setup, self.url, self.size = setup, url, (width, height)
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> ViewerPage:
        script = CACHE / "viewer_driver.js"
        script.write_text(_DRIVER)
        self.proc = subprocess.Popen(
            [self.setup.node, str(script), self.setup.chromium, self.url, *map(str, self.size), json.dumps(GL_ARGS)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1,
            env={**os.environ, "NODE_PATH": str(self.setup.node_modules)}, cwd=str(CACHE))
        return self

    def goto(self, url: str) -> None:
        """Open another viewer URL in the same page (the browser and its compiled viewer stay)."""
        self._send(f"goto {url}")

    def _send(self, line: str) -> dict:
        assert self.proc is not None and self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        reply = self.proc.stdout.readline()
        if not reply:
            raise RuntimeError(f"browser driver exited ({self.proc.poll()})")
        msg = json.loads(reply)
        if "fatal" in msg:
            raise RuntimeError(f"browser driver failed: {msg['fatal']}")
        return msg

    def shot(self, png: str | Path, *, timeout_s: float = 60.0, interval_ms: int = 700) -> ShotResult:
        msg = self._send(f"shot {Path(png).resolve()} {timeout_s:g} {interval_ms}")
        return ShotResult(Path(msg["out"]), bool(msg["stable"]), float(msg["seconds"]), tuple(msg["errors"]))

    def shot_until(self, png: str | Path, ready, *, timeout_s: float = 120.0) -> ShotResult:
        """Still frames until ``ready(rgb)`` holds (the viewer shows a static welcome screen
        while the recording streams in, so "still" alone is not "drawn"); the last frame if never."""
        t0 = time.monotonic()
        while True:
            left = timeout_s - (time.monotonic() - t0)
            res = self.shot(png, timeout_s=max(5.0, min(60.0, left)))
            if (res.stable and ready(load_rgb(res.png))) or time.monotonic() - t0 > timeout_s:
                return ShotResult(res.png, res.stable, time.monotonic() - t0, res.page_errors)

    def __exit__(self, *exc) -> None:
        if self.proc is None:
            return
        with contextlib.suppress(OSError, ValueError):
            self.proc.stdin.write("quit\n")
            self.proc.stdin.close()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)


def load_rgb(png: str | Path) -> np.ndarray:
    """``(H, W, 3)`` uint8 pixels of a PNG (Pillow comes with rerun-sdk)."""
    from PIL import Image

    with Image.open(png) as im:
        return np.asarray(im.convert("RGB"))


def distinct_colours(rgb: np.ndarray) -> int:
    """How many distinct colours (quantised to 5 bits) a picture has: a loading screen has few."""
    q = (rgb >> 3).astype(np.int32)
    return int(np.unique(q[..., 0] << 10 | q[..., 1] << 5 | q[..., 2]).size)
