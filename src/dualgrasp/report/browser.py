"""Open a report in headless Chromium and check it, with the standard library only.

Chromium is driven through the Chrome DevTools Protocol over ``--remote-debugging-pipe``:
Chromium reads commands (JSON, each ended by a NUL byte) from its file descriptor 3 and
writes answers and events to descriptor 4. A pipe needs no port, no websocket client and no
extra package (no selenium, no playwright), and nothing else on the machine can talk to it.

:func:`check_page` loads a ``file://`` page, waits until ``window.dualgraspReady`` (the report
sets it when plotly has drawn the 3-D view), collects console errors, uncaught exceptions and
every URL the page requested, evaluates a JavaScript expression for DOM facts, and saves a
screenshot. Used by tests/test_report.py; docs/report.md describes it.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["BrowserError", "PageCheck", "check_page", "find_chromium"]

#: Chromium flags for a headless run as root on a machine without a GPU or a display.
FLAGS = (
    "--headless",
    "--no-sandbox",  # root in a container: Chromium refuses to start sandboxed
    "--disable-gpu",
    # WebGL (plotly's 3-D view) on the CPU: without a GPU Chromium no longer falls back to
    # SwiftShader by itself.
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-dev-shm-usage",  # small /dev/shm in containers
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-extensions",
    "--disable-background-networking",  # no update checks or other requests of its own
    "--disable-component-update",
    "--disable-sync",
    "--mute-audio",
    "--hide-scrollbars",
)

#: Console messages Chromium itself emits about the software renderer, not the page's errors.
IGNORED_MESSAGES = ("GL Driver Message", "GPU stall due to ReadPixels", "willReadFrequently")


class BrowserError(RuntimeError):
    """Chromium did not start, died, or did not answer in time."""


@dataclass
class PageCheck:
    """What :func:`check_page` saw.

    Attributes:
        ready: The page set ``window.dualgraspReady`` within the timeout.
        seconds: From navigation to ready (or to the timeout).
        errors: Console errors, uncaught exceptions and failed loads, as text.
        messages: Every console message (level: text), errors included.
        requests: Every URL the page requested (documents, scripts, images).
        dom: The value of the ``dom`` expression (JSON-compatible), or None.
        screenshot: Where the screenshot was saved, or None.
    """

    ready: bool = False
    seconds: float = 0.0
    errors: list[str] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)
    dom: object = None
    screenshot: Path | None = None


def find_chromium() -> str | None:
    """The Chromium executable on PATH (Debian's ``chromium``), or None."""
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


class _Pipe:
    """A CDP connection over Chromium's fds 3 (commands in) and 4 (messages out)."""

    def __init__(self, args: list[str], log_path: Path):
        cmd_r, self._cmd_w = os.pipe()
        self._out_r, out_w = os.pipe()
        # Chromium wants the pipe on fds 3 and 4 exactly. A tiny Python trampoline moves them
        # there and execs Chromium: no preexec_fn (unsafe with threads), no shell fd limits.
        tramp = ("import os, sys\n"
                 "r, w = int(sys.argv[1]), int(sys.argv[2])\n"
                 "os.dup2(r, 3); os.dup2(w, 4)\n"
                 "os.execv(sys.argv[3], sys.argv[3:])\n")
        self._log = open(log_path, "wb")  # noqa: SIM115 - Chromium's log, open for its lifetime
        try:
            self.proc = subprocess.Popen([sys.executable, "-c", tramp, str(cmd_r), str(out_w), *args],
                                         pass_fds=(cmd_r, out_w), stdin=subprocess.DEVNULL,
                                         stdout=self._log, stderr=subprocess.STDOUT)
        finally:
            os.close(cmd_r)
            os.close(out_w)
        self._next = 0
        self._answers: dict[int, dict] = {}
        self.events: list[dict] = []
        self._cond = threading.Condition()
        self._closed = False
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        buf = b""
        with os.fdopen(self._out_r, "rb", buffering=0) as f:
            while True:
                chunk = f.read(1 << 16)
                if not chunk:
                    break
                buf += chunk
                *msgs, buf = buf.split(b"\0")
                with self._cond:
                    for m in msgs:
                        if not m:
                            continue
                        msg = json.loads(m)
                        if "id" in msg:
                            self._answers[msg["id"]] = msg
                        else:
                            self.events.append(msg)
                    self._cond.notify_all()
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def send(self, method: str, params: dict | None = None, *, session: str | None = None,
             timeout: float = 60.0) -> dict:
        """Send a command and wait for its answer's ``result``."""
        with self._cond:
            self._next += 1
            mid = self._next
        msg = {"id": mid, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._cmd_w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        with self._cond:
            while mid not in self._answers:
                left = deadline - time.monotonic()
                if self._closed or left <= 0:
                    raise BrowserError(f"no answer to {method} ({'Chromium exited' if self._closed else 'timeout'})")
                self._cond.wait(left)
            answer = self._answers.pop(mid)
        if "error" in answer:
            raise BrowserError(f"{method}: {answer['error']}")
        return answer.get("result", {})

    def close(self) -> None:
        try:
            self.send("Browser.close", timeout=10)
        except (BrowserError, OSError):
            pass
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()  # our own child, by its pid
            self.proc.wait(timeout=15)
        try:
            os.close(self._cmd_w)
        except OSError:
            pass
        self._log.close()


def _event_errors(events: list[dict]) -> tuple[list[str], list[str], list[str]]:
    """(errors, messages, requested URLs) from the collected CDP events."""
    errors, messages, requests = [], [], []
    for ev in events:
        method, p = ev.get("method"), ev.get("params", {})
        if method == "Runtime.consoleAPICalled":
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", []))
            messages.append(f"{p.get('type')}: {text}")
            if p.get("type") in ("error", "assert") and not any(s in text for s in IGNORED_MESSAGES):
                errors.append(f"console.{p.get('type')}: {text}")
        elif method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            text = d.get("exception", {}).get("description") or d.get("text", "exception")
            messages.append(f"exception: {text}")
            errors.append(f"uncaught: {text}")
        elif method == "Log.entryAdded":
            e = p.get("entry", {})
            text = f"{e.get('source')}: {e.get('text')} {e.get('url', '')}".strip()
            messages.append(f"{e.get('level')}: {text}")
            if e.get("level") == "error" and not any(s in text for s in IGNORED_MESSAGES):
                errors.append(f"log: {text}")
        elif method == "Network.requestWillBeSent":
            url = p.get("request", {}).get("url", "")
            requests.append(url if len(url) <= 200 else url[:200] + "...")  # data: URIs are long
        elif method == "Network.loadingFailed":
            errors.append(f"load failed: {p.get('errorText')} ({p.get('type')})")
    return errors, messages, requests


def check_page(path: str | Path, *, screenshot: str | Path | None = None, dom: str | None = None,
               ready: str = "window.dualgraspReady === true", timeout: float = 60.0,
               width: int = 1280, height: int = 900, scroll_to: str | None = None,
               chromium: str | None = None) -> PageCheck:
    """Load the page ``path`` in headless Chromium and report what happened.

    Args:
        path: The HTML file (opened as a ``file://`` URL).
        screenshot: Save a PNG screenshot of the viewport here.
        dom: A JavaScript expression evaluated when the page is ready (its value, JSON-compatible,
            goes to :attr:`PageCheck.dom`).
        ready: A JavaScript expression that is true once the page has finished drawing.
        timeout: Seconds to wait for ``ready`` (generous: software WebGL on a loaded machine).
        width, height: Viewport in CSS pixels.
        scroll_to: A CSS selector to scroll into view before the screenshot.
        chromium: The executable (default: :func:`find_chromium`).

    Raises:
        BrowserError: no Chromium, or it failed to start or to answer.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise BrowserError("no chromium on PATH")
    url = Path(path).resolve().as_uri()
    result = PageCheck()
    with tempfile.TemporaryDirectory(prefix="dualgrasp-chromium-") as profile:
        args = [exe, *FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}",
                "--remote-debugging-pipe", "about:blank"]
        pipe = _Pipe(args, Path(profile) / "chromium.log")
        try:
            # Attach to a fresh page; "flatten" lets one pipe carry the page's session.
            target = pipe.send("Target.createTarget", {"url": "about:blank"}, timeout=timeout)["targetId"]
            session = pipe.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            for domain in ("Runtime", "Log", "Page", "Network"):
                pipe.send(f"{domain}.enable", session=session)
            pipe.send("Emulation.setDeviceMetricsOverride",
                      {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False}, session=session)
            t0 = time.monotonic()
            pipe.send("Page.navigate", {"url": url}, session=session, timeout=timeout)
            while time.monotonic() - t0 < timeout:
                r = pipe.send("Runtime.evaluate", {"expression": f"Boolean({ready})", "returnByValue": True},
                              session=session, timeout=timeout)
                if r.get("result", {}).get("value") is True:
                    result.ready = True
                    break
                time.sleep(0.25)
            result.seconds = time.monotonic() - t0
            if dom is not None:
                r = pipe.send("Runtime.evaluate", {"expression": dom, "returnByValue": True}, session=session)
                if "exceptionDetails" in r:
                    raise BrowserError(f"dom expression failed: {r['exceptionDetails'].get('text')}")
                result.dom = r.get("result", {}).get("value")
            if screenshot is not None:
                if scroll_to:
                    pipe.send("Runtime.evaluate", {"expression": f"document.querySelector({json.dumps(scroll_to)})"
                                                                 "?.scrollIntoView({block: 'start'})"},
                              session=session)
                    time.sleep(1.0)  # let plotly redraw the canvas at its new place
                shot = pipe.send("Page.captureScreenshot", {"format": "png"}, session=session, timeout=timeout)
                Path(screenshot).write_bytes(base64.b64decode(shot["data"]))
                result.screenshot = Path(screenshot)
            time.sleep(0.3)  # messages logged while drawing arrive just after
            with pipe._cond:
                events = list(pipe.events)
        finally:
            pipe.close()
    result.errors, result.messages, result.requests = _event_errors(events)
    return result
