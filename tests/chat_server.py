"""A loopback HTTP server speaking the OpenAI chat-completions protocol, for tests.

It is a real server (``http.server.ThreadingHTTPServer`` on ``127.0.0.1``, a random free
port, serving from a daemon thread), so the reasoner under test goes through the real
SDK, real HTTP and real sockets. It records every request it receives (headers, parsed
JSON body, arrival and finish times, how many requests were in flight) and answers
with scripted behaviours:

- :func:`answer`: a 200 chat completion whose message content is the given text (a dict
  is dumped as JSON), optionally after ``delay`` seconds;
- :func:`refusal`: a 200 completion with ``content: null`` and a ``refusal`` text;
- :func:`status`: an HTTP error (401, 404, 429, 500, 503, ...) with an OpenAI-style error
  body and optional ``Retry-After``;
- :func:`hang`: answer nothing for a while (longer than the client's timeout), then drop
  the connection;
- :func:`close`: drop the connection without any response.

Behaviours come from a queue (:meth:`ChatServer.script`, one per request, in order) or,
when the queue is empty, from a handler function ``handler(received) -> Reply``
(:attr:`ChatServer.handler`); with neither, the server answers 500 "nothing scripted",
so a test that asks more than it scripted fails loudly.

Everything is bounded: hangs and delays wait on an event that :meth:`ChatServer.stop`
sets, handler threads are daemons, and the :func:`chat_server` fixture stops the server
in its teardown.

Usage::

    from chat_server import answer, chat_server, status  # noqa: F401  (the fixture)

    def test_x(chat_server):
        chat_server.script(status(429, retry_after=1), answer({"objects": ["cup"]}))
        ...  # point the client at chat_server.base_url
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import pytest

__all__ = ["Reply", "Received", "ChatServer", "answer", "refusal", "status", "hang", "close", "chat_server",
           "free_port", "completion_body"]


@dataclass
class Reply:
    """One scripted behaviour.

    Attributes:
        kind: ``answer``, ``refusal``, ``status``, ``hang`` or ``close``.
        content: The answer text (``answer``) or the refusal text (``refusal``).
        status: HTTP status for ``status``.
        message: The error message in the error body (``status``).
        param: The error's ``param`` field (``status``), e.g. ``"response_format"``.
        headers: Extra response headers (``Retry-After``...).
        delay: Seconds to wait before doing it.
        finish_reason: For answers.
    """

    kind: str
    content: str | None = None
    status: int = 200
    message: str | None = None
    param: str | None = None
    headers: dict[str, str] = field(default_factory=dict)
    delay: float = 0.0
    finish_reason: str = "stop"


def answer(content: str | dict | list, *, delay: float = 0.0, finish_reason: str = "stop") -> Reply:
    """A 200 completion with ``content`` (dicts and lists are dumped as JSON)."""
    text = content if isinstance(content, str) else json.dumps(content)
    return Reply("answer", content=text, delay=delay, finish_reason=finish_reason)


def refusal(text: str = "I'm sorry, but I can't help with that.", *, delay: float = 0.0) -> Reply:
    """A 200 completion whose message is a refusal (``content`` null, ``refusal`` set)."""
    return Reply("refusal", content=text, delay=delay)


def status(code: int, message: str | None = None, *, retry_after: str | float | None = None,
           param: str | None = None, headers: dict[str, str] | None = None, delay: float = 0.0) -> Reply:
    """An HTTP error with an OpenAI-style body ``{"error": {"message": ...}}``."""
    h = dict(headers or {})
    if retry_after is not None:
        h["Retry-After"] = str(retry_after)
    return Reply("status", status=code, message=message or HTTPStatus(code).phrase, param=param, headers=h,
                 delay=delay)


def hang(seconds: float = 30.0) -> Reply:
    """Say nothing for ``seconds`` (or until the server stops), then drop the connection."""
    return Reply("hang", delay=seconds)


def close(*, delay: float = 0.0) -> Reply:
    """Drop the connection without sending a response."""
    return Reply("close", delay=delay)


@dataclass
class Received:
    """One request as the server saw it.

    Attributes:
        method, path: The request line.
        headers: Header names lowercased.
        body: The parsed JSON body (None if it was not JSON; then ``raw`` has the bytes).
        raw: The raw body.
        start: ``time.monotonic()`` when the request had been read.
        end: When the server finished with it (None while in flight).
        reply: The behaviour it got.
    """

    method: str
    path: str
    headers: dict[str, str]
    body: Any
    raw: bytes
    start: float
    end: float | None = None
    reply: Reply | None = None

    @property
    def messages(self) -> list[dict]:
        return (self.body or {}).get("messages", [])

    def text(self, index: int = -1) -> str:
        """All text parts of message ``index`` (default: the last), joined by newlines."""
        content = self.messages[index]["content"]
        if isinstance(content, str):
            return content
        return "\n".join(p.get("text", "") for p in content if p.get("type") == "text")

    def image_urls(self) -> list[str]:
        """Every image URL in every message."""
        out = []
        for m in self.messages:
            if isinstance(m.get("content"), list):
                out += [p["image_url"]["url"] for p in m["content"] if p.get("type") == "image_url"]
        return out


def completion_body(content: str | None, model: str, *, refusal_text: str | None = None,
                    finish_reason: str = "stop", n: int = 0) -> dict:
    """The standard chat-completion JSON."""
    return {
        "id": f"chatcmpl-test{n}",
        "object": "chat.completion",
        "created": int(time.time()),
        "model": model,
        "choices": [{
            "index": 0,
            "message": {"role": "assistant", "content": content, "refusal": refusal_text},
            "finish_reason": finish_reason,
            "logprobs": None,
        }],
        "usage": {"prompt_tokens": 10, "completion_tokens": 5, "total_tokens": 15},
    }


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    server: _Server

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - keep test output quiet
        pass

    def do_GET(self) -> None:  # noqa: N802
        self._json(404, {"error": {"message": "not found", "type": "invalid_request_error"}})

    def do_POST(self) -> None:  # noqa: N802
        length = int(self.headers.get("Content-Length") or 0)
        raw = self.rfile.read(length) if length else b""
        try:
            body = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            body = None
        owner = self.server.owner
        rec = Received(self.command, self.path, {k.lower(): v for k, v in self.headers.items()}, body, raw,
                       time.monotonic())
        with owner._lock:
            owner.requests.append(rec)
            owner._in_flight += 1
            owner.max_in_flight = max(owner.max_in_flight, owner._in_flight)
            n = len(owner.requests)
        try:
            if self.path.rstrip("/") != "/v1/chat/completions":
                self._json(404, {"error": {"message": f"unknown path {self.path}", "type": "invalid_request_error"}})
                return
            reply = owner._next_reply(rec)
            rec.reply = reply
            self._serve(reply, rec, n)
        finally:
            with owner._lock:
                owner._in_flight -= 1
                rec.end = time.monotonic()

    def _serve(self, reply: Reply, rec: Received, n: int) -> None:
        stop = self.server.owner._stop
        if reply.kind == "hang":
            stop.wait(reply.delay)
            self._drop()
            return
        if reply.delay > 0 and stop.wait(reply.delay):
            self._drop()
            return
        model = (rec.body or {}).get("model", "unknown")
        if reply.kind == "close":
            self._drop()
        elif reply.kind == "answer":
            self._json(200, completion_body(reply.content, model, finish_reason=reply.finish_reason, n=n),
                       reply.headers)
        elif reply.kind == "refusal":
            self._json(200, completion_body(None, model, refusal_text=reply.content, n=n), reply.headers)
        elif reply.kind == "status":
            err = {"message": reply.message, "type": "test_error", "param": reply.param, "code": None}
            self._json(reply.status, {"error": err}, reply.headers)
        else:  # pragma: no cover - a test bug
            self._json(500, {"error": {"message": f"bad scripted reply {reply.kind!r}"}})

    def _json(self, code: int, data: dict, headers: dict[str, str] | None = None) -> None:
        payload = json.dumps(data).encode()
        try:
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(payload)))
            for k, v in (headers or {}).items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(payload)
            self.wfile.flush()
        except OSError:  # the client gave up (timed out) meanwhile
            self.close_connection = True

    def _drop(self) -> None:
        self.close_connection = True
        try:
            self.connection.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = False
    owner: ChatServer

    def handle_error(self, request, client_address) -> None:  # quiet: clients drop connections on purpose
        pass


class ChatServer:
    """The loopback chat-completions server (see the module docstring).

    Attributes:
        requests: Every request received, in arrival order.
        handler: Called for a request when the script queue is empty.
        max_in_flight: The most requests that were being served at the same time.
    """

    def __init__(self) -> None:
        self.requests: list[Received] = []
        self.handler: Callable[[Received], Reply] | None = None
        self.max_in_flight = 0
        self._in_flight = 0
        self._queue: deque[Reply] = deque()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._httpd: _Server | None = None
        self._thread: threading.Thread | None = None

    # -- lifecycle
    def start(self) -> ChatServer:
        self._httpd = _Server(("127.0.0.1", 0), _Handler)
        self._httpd.owner = self
        self._thread = threading.Thread(target=self._httpd.serve_forever, kwargs={"poll_interval": 0.05},
                                        name="chat-server", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()  # releases hanging and delayed handlers
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._httpd = None

    def __enter__(self) -> ChatServer:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    @property
    def port(self) -> int:
        assert self._httpd is not None, "server not started"
        return self._httpd.server_address[1]

    @property
    def base_url(self) -> str:
        """The OpenAI-style base URL (``http://127.0.0.1:<port>/v1``)."""
        return f"http://127.0.0.1:{self.port}/v1"

    # -- scripting
    def script(self, *replies: Reply) -> ChatServer:
        """Queue behaviours, one per request, in order."""
        with self._lock:
            self._queue.extend(replies)
        return self

    @property
    def pending(self) -> int:
        """Scripted behaviours not used yet."""
        with self._lock:
            return len(self._queue)

    def _next_reply(self, rec: Received) -> Reply:
        with self._lock:
            if self._queue:
                return self._queue.popleft()
        if self.handler is not None:
            return self.handler(rec)
        return status(500, "nothing scripted for this request")


def free_port() -> int:
    """A port on 127.0.0.1 with nothing listening (bound, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def chat_server() -> Iterator[ChatServer]:
    """A started :class:`ChatServer`, stopped after the test."""
    server = ChatServer().start()
    try:
        yield server
    finally:
        server.stop()
