"""The VLM reasoner: any OpenAI-compatible chat-completions endpoint (OpenAI, vLLM, Ollama...).

One question is one conversation: the system prompt, then the user prompt (with the image
as a base64 PNG data URL where the request has one). Two kinds of failure are handled
separately:

- **Transport** (timeouts, dropped connections, 408, 429, 5xx): the same request is sent
  again, up to ``max_retries`` times, with exponential backoff from ``backoff_s`` (capped
  at ``max_backoff_s``) or what the server's ``Retry-After`` says on 429/503. The SDK's
  own retries are off (``max_retries=0``) so that this loop, its timing and its record
  are ours. A refused connection or an unknown host (nothing to wait for) gets one quick
  retry after ``QUICK_RETRY_S``, then a one-line error. 401/403/404 and other 4xx fail at once.
- **Answers** are read generously (:mod:`dualgrasp.reasoning.validate`): several cells for
  one hand are its region, ``num_hands_robot`` is what the cells say, names are compared
  without case and spacing, unknown keys and objects are ignored, a cell that does not exist
  or does not cover the object is dropped while others remain; each liberty is a note in the
  transcript entry (``notes``) and on the answer (``answer.notes``, the plan's warnings).
  Only when nothing usable is left (a prose reply, a refusal, no valid cell...) are the
  answer and a repair turn saying what was wrong appended to the conversation and the
  question asked again, up to ``max_repairs`` times.

Every HTTP attempt is one entry of :attr:`OpenAIReasoner.transcript` (images replaced
by their digest; the API key is never recorded, logged or put in an exception).
:meth:`OpenAIReasoner.select_cells` asks the per-object questions concurrently, so a
plan costs two sequential round trips (allocation, then all cells) however many
objects there are.
"""

from __future__ import annotations

import base64
import copy
import email.utils
import hashlib
import io
import logging
import os
import random
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from http import HTTPStatus
from typing import Any

import numpy as np
import openai
from PIL import Image

from dualgrasp.errors import InputError
from dualgrasp.reasoning import prompts
from dualgrasp.reasoning.base import AllocationRequest, CellRequest, GroundingRequest, ReasonerError, Transcript
from dualgrasp.reasoning.schemas import AllocationAnswer, CellAnswer, GroundingAnswer, ObjectsAnswer
from dualgrasp.reasoning.validate import Reading, read_allocation, read_cells, read_grounding, read_objects

__all__ = ["OpenAIReasoner", "encode_png", "image_digest", "retry_after_seconds", "NO_KEY", "DEFAULT_KEY_ENV",
           "QUICK_RETRY_S", "CHECK_TIMEOUT_S"]

log = logging.getLogger(__name__)

#: The API key sent to a local server (``base_url`` given) when no key variable was named and
#: ``OPENAI_API_KEY`` is unset.
NO_KEY = "not-needed"
#: The variable read when none is named.
DEFAULT_KEY_ENV = "OPENAI_API_KEY"
#: The wait before the one retry of a refused connection or an unknown host, seconds.
QUICK_RETRY_S = 0.25
#: The longest :meth:`OpenAIReasoner.check_connection` waits for any answer, seconds (a slower
#: server is not called unreachable: the questions wait for it with their own timeout).
CHECK_TIMEOUT_S = 3.0

#: Statuses worth sending the same request again for.
_RETRY_STATUSES = frozenset({408, 429, 500, 502, 503, 504})
#: Statuses whose Retry-After header is honoured.
_RETRY_AFTER_STATUSES = frozenset({429, 503})

# --------------------------------------------------------------------------- images


def _as_uint8_image(image: np.ndarray) -> np.ndarray:
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] in (3, 4))) or arr.size == 0:
        raise ValueError(f"expected an (H, W), (H, W, 3) or (H, W, 4) image, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        if np.issubdtype(arr.dtype, np.floating) and np.nanmax(arr) <= 1.0:
            arr = arr * 255.0
        arr = np.clip(np.nan_to_num(arr), 0, 255).round().astype(np.uint8)
    return np.ascontiguousarray(arr)


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an (H, W, 3) RGB image (uint8, or float in [0, 1]); also gray and RGBA."""
    buf = io.BytesIO()
    Image.fromarray(_as_uint8_image(image)).save(buf, format="PNG")
    return buf.getvalue()


def image_digest(png: bytes, image: np.ndarray) -> dict[str, Any]:
    """What the transcript keeps of an image: the SHA-256 of the PNG sent, and its size."""
    h, w = np.asarray(image).shape[:2]
    return {"type": "image", "sha256": hashlib.sha256(png).hexdigest(), "width": int(w), "height": int(h)}


# --------------------------------------------------------------------------- retry timing


def retry_after_seconds(headers: Any, *, now: float | None = None) -> float | None:
    """The wait a response asks for: ``retry-after-ms``, or ``Retry-After`` as seconds or an HTTP date.

    Returns None when there is no (readable) header; never negative.
    """
    if headers is None:
        return None
    ms = headers.get("retry-after-ms")
    if ms is not None:
        try:
            return max(0.0, float(ms) / 1000.0)
        except ValueError:
            pass
    value = headers.get("retry-after")
    if value is None:
        return None
    value = value.strip()
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError, IndexError):
        return None
    if when is None:
        return None
    return max(0.0, when.timestamp() - (time.time() if now is None else now))


# --------------------------------------------------------------------------- the reasoner


class _Fail(Exception):
    """Internal: a transport failure that ends a question (turned into ReasonerError by the caller)."""


class OpenAIReasoner:
    """A reasoner backed by an OpenAI-compatible chat-completions endpoint.

    Args:
        model: The model name (``gpt-4o``, ``Qwen/Qwen2.5-VL-7B-Instruct``...).
        base_url: The API base URL (``http://localhost:8000/v1`` for vLLM); None for
            OpenAI's (or ``OPENAI_BASE_URL``, as the SDK does).
        api_key_env: The environment variable holding the key, read once here. A variable
            named here that is unset or empty is an InputError naming it. None (the default):
            ``OPENAI_API_KEY``; if that is unset and ``base_url`` is given (a local server), the
            placeholder ``"not-needed"`` is sent; unset without ``base_url`` is an InputError.
        timeout_s: Per HTTP attempt (connect, and each read of the response).
        max_retries: Transport retries per exchange (timeouts, connection errors, 408, 429, 5xx).
        backoff_s: First retry delay; it doubles per retry (plus up to 25 % jitter).
        max_backoff_s: Cap of the exponential delay.
        max_retry_after_s: Cap of a server's ``Retry-After`` wait.
        max_repairs: Repair turns per question after an unusable answer.
        temperature: Sampling temperature.
        json_mode: Send ``response_format={"type": "json_object"}``. None: send it, and if
            the server rejects the parameter (a 400 naming it), resend without and stop
            sending it.
        concurrency: Worker threads for :meth:`select_cells`.
        max_tokens: Optional completion-token limit (not sent when None).
        transcript: Record into this transcript (a new one by default).

    Raises:
        InputError: The key variable is unset and no ``base_url`` was given, or an option
            is out of range.
    """

    name = "openai"

    def __init__(self, *, model: str, base_url: str | None = None, api_key_env: str | None = None,
                 timeout_s: float = 60.0, max_retries: int = 4, backoff_s: float = 1.0,
                 max_backoff_s: float = 30.0, max_retry_after_s: float = 120.0, max_repairs: int = 2,
                 temperature: float = 0.0, json_mode: bool | None = None, concurrency: int = 8,
                 max_tokens: int | None = None, transcript: Transcript | None = None):
        if not model or not str(model).strip():
            raise InputError("the reasoner needs a model name")
        for label, value, low in (("timeout_s", timeout_s, 0.0), ("backoff_s", backoff_s, 0.0),
                                  ("max_backoff_s", max_backoff_s, 0.0),
                                  ("max_retry_after_s", max_retry_after_s, 0.0)):
            if not value >= low:
                raise InputError(f"{label} must be >= {low}, got {value}")
        if timeout_s <= 0:
            raise InputError(f"timeout_s must be > 0, got {timeout_s}")
        for label, value, low in (("max_retries", max_retries, 0), ("max_repairs", max_repairs, 0),
                                  ("concurrency", concurrency, 1)):
            if int(value) != value or value < low:
                raise InputError(f"{label} must be an integer >= {low}, got {value}")
        named = api_key_env is not None
        api_key_env = DEFAULT_KEY_ENV if api_key_env is None else str(api_key_env)
        key = (os.environ.get(api_key_env) or "").strip()
        if not key:
            state = "is empty" if api_key_env in os.environ else "is not set"
            if named:
                raise InputError(f"the environment variable {api_key_env} {state}: set it to your API key, or "
                                 "name another (a local server that needs no key: leave the option out)",
                                 field="api_key_env")
            if base_url is None:
                raise InputError(f"the environment variable {api_key_env} {state}: set it to your API key "
                                 "(or give base_url for a local server that needs none)", field="api_key_env")
            key = NO_KEY
        self.model = str(model)
        self.api_key_env = api_key_env
        self.timeout_s = float(timeout_s)
        self.max_retries = int(max_retries)
        self.backoff_s = float(backoff_s)
        self.max_backoff_s = float(max_backoff_s)
        self.max_retry_after_s = float(max_retry_after_s)
        self.max_repairs = int(max_repairs)
        self.temperature = float(temperature)
        self.json_mode = json_mode
        self.concurrency = int(concurrency)
        self.max_tokens = max_tokens
        self.transcript = transcript if transcript is not None else Transcript()
        self._key_is_placeholder = key == NO_KEY
        self._secret = key if not self._key_is_placeholder else None
        self._lock = threading.Lock()
        self._json_ok: bool | None = json_mode  # None: not known yet; False once the server refused it
        self._sleep: Callable[[float], None] = time.sleep
        self._client = openai.OpenAI(api_key=key, base_url=base_url, timeout=self.timeout_s, max_retries=0)
        self.base_url = str(self._client.base_url).rstrip("/")

    def __repr__(self) -> str:  # never the key
        return f"OpenAIReasoner(model={self.model!r}, base_url={self.base_url!r})"

    def close(self) -> None:
        """Close the HTTP connections."""
        self._client.close()

    def check_connection(self) -> None:
        """Raise :class:`ReasonerError` now when nothing can answer at ``base_url``: a refused
        connection or an unknown host, after one quick retry (as for a question). One
        ``GET {base_url}/models``, no prompt and no tokens; any HTTP answer, an error status
        too, means a server is there, and so does a wait longer than :data:`CHECK_TIMEOUT_S`
        (the questions then wait with their own timeout and retries). :func:`~dualgrasp.planning.plan.plan_task`
        calls it while perception runs, so that a server that is not there fails the plan in a
        second, not after the grasp generation."""
        client = self._client.with_options(timeout=min(self.timeout_s, CHECK_TIMEOUT_S), max_retries=0)
        attempts = 1 + min(1, self.max_retries)
        for attempt in range(attempts):
            try:
                client.models.list()
                return
            except openai.APIConnectionError as exc:  # includes APITimeoutError
                unreachable = None if isinstance(exc, openai.APITimeoutError) else _unreachable(exc, self.base_url)
                if unreachable is None:
                    return
                log.debug("connection check: attempt %d: %s", attempt + 1, unreachable)
                if attempt + 1 == attempts:
                    raise ReasonerError(self._redact(f"cannot reach {self.base_url}: {unreachable} (connection check, "
                                                     f"after {attempts} attempt(s))")) from None
                self._sleep(QUICK_RETRY_S)
            except openai.APIError:  # an HTTP status, or a body the SDK could not read: a server answered
                return

    def __enter__(self) -> OpenAIReasoner:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------------ the four questions

    def extract_objects(self, task: str) -> ObjectsAnswer:
        """The target objects the task sentence names."""
        return self._ask("extract", None, prompts.extraction_prompt(task), None, read_objects)

    def ground(self, request: GroundingRequest) -> GroundingAnswer:
        """Which mark each named object is (set-of-marks image)."""
        return self._ask("ground", None, prompts.grounding_prompt(request), request.image,
                         lambda raw: read_grounding(request, raw))

    def allocate(self, request: AllocationRequest) -> AllocationAnswer:
        """Step 1: left, right or bimanual per object."""
        return self._ask("allocate", None, prompts.allocation_prompt(request), request.image,
                         lambda raw: read_allocation(request, raw))

    def select_cells(self, requests: list[CellRequest]) -> list[CellAnswer]:
        """Step 2 for every object, asked concurrently; answers in request order.

        Raises the first failure in request order (after every question has finished).
        """
        requests = list(requests)
        if len(requests) <= 1:
            return [self._cells(r) for r in requests]
        with ThreadPoolExecutor(max_workers=min(self.concurrency, len(requests)),
                                thread_name_prefix="dualgrasp-cells") as pool:
            futures = [pool.submit(self._cells, r) for r in requests]
            return [f.result() for f in futures]

    def _cells(self, request: CellRequest) -> CellAnswer:
        return self._ask("cells", request.obj.name, prompts.cells_prompt(request), request.image,
                         lambda raw: read_cells(request, raw))

    # ------------------------------------------------------------------ one question, with repairs

    def _ask(self, step: str, obj: str | None, text: str, image: np.ndarray | None,
             read: Callable[[str | None], Reading]) -> Any:
        user, user_record = self._user_message(text, image)
        messages: list[dict[str, Any]] = [{"role": "system", "content": prompts.SYSTEM}, user]
        record: list[dict[str, Any]] = [{"role": "system", "content": prompts.SYSTEM}, user_record]
        counter = [0]  # HTTP attempts for this question, across retries and repairs
        problem = "no answer"
        for turn in range(self.max_repairs + 1):
            raw, entry = self._exchange(step, obj, messages, record, turn, counter)
            # Read generously (dualgrasp.reasoning.validate): asked again only when nothing usable is left.
            reading = read(raw)
            answer, problem = reading.answer, reading.problem
            notes = [self._redact(n) for n in reading.notes]
            entry.update(parsed=None if answer is None else answer.model_dump(), problem=problem,
                         accepted=answer is not None, notes=notes)
            self._add(entry)
            if answer is not None:
                for note in notes:
                    log.info("%s: read generously: %s", _where(step, obj), note)
                return answer
            log.info("%s: unusable answer (%s)%s", _where(step, obj), self._redact(problem),
                     "; asking again" if turn < self.max_repairs else "")
            repair = prompts.repair_prompt(problem, prompts.expected_format(step))
            messages += [{"role": "assistant", "content": raw or ""}, {"role": "user", "content": repair}]
            record += [{"role": "assistant", "content": self._redact(raw or "")},
                       {"role": "user", "content": self._redact(repair)}]
        raise ReasonerError(self._redact(
            f"{_where(step, obj)}: no usable answer from {self.model!r} after {self.max_repairs + 1} exchange(s) "
            f"({self.max_repairs} repair turn(s)); last problem: {problem}"))

    def _user_message(self, text: str, image: np.ndarray | None) -> tuple[dict, dict]:
        if image is None:
            return {"role": "user", "content": text}, {"role": "user", "content": text}
        png = encode_png(image)
        url = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
        sent = {"role": "user", "content": [{"type": "text", "text": text},
                                            {"type": "image_url", "image_url": {"url": url}}]}
        kept = {"role": "user", "content": [{"type": "text", "text": text}, image_digest(png, image)]}
        return sent, kept

    # ------------------------------------------------------------------ one exchange, with retries

    def _exchange(self, step: str, obj: str | None, messages: list[dict], record: list[dict], turn: int,
                  counter: list[int]) -> tuple[str | None, dict[str, Any]]:
        """Send the conversation until the server answers 200; return (answer text, its unfinished entry).

        Failed attempts are added to the transcript here; the successful one is returned
        for the caller to complete with the parsed answer.
        """
        where = _where(step, obj)
        retries = 0
        json_fallback_used = False
        while True:
            counter[0] += 1
            use_json = self._use_json()
            kwargs: dict[str, Any] = {"model": self.model, "messages": messages, "temperature": self.temperature}
            if use_json:
                kwargs["response_format"] = {"type": "json_object"}
            if self.max_tokens is not None:
                kwargs["max_tokens"] = self.max_tokens
            entry: dict[str, Any] = {
                "step": step, "object": obj, "attempt": counter[0], "turn": turn,
                "request": {"model": self.model, "messages": copy.deepcopy(record),
                            "response_format": kwargs.get("response_format"), "temperature": self.temperature},
                "response": None, "parsed": None, "problem": None, "accepted": False, "error": None,
            }
            t0 = time.monotonic()
            try:
                completion = self._client.chat.completions.create(**kwargs)
            except openai.APIStatusError as exc:
                entry["seconds"] = time.monotonic() - t0
                code = exc.status_code
                detail = _error_detail(exc) if code not in (401, 403) else ""  # 401 bodies echo the key
                if detail.lower() == _phrase(exc).lower():
                    detail = ""
                entry["error"] = self._redact(f"{code} {_phrase(exc)}" + (f": {detail}" if detail else ""))
                entry["status"] = code
                self._add(entry)
                log.debug("%s: attempt %d: HTTP %d", where, counter[0], code)
                if code == 400 and use_json and self.json_mode is None and not json_fallback_used \
                        and _mentions_response_format(exc):
                    log.info("%s does not accept response_format; asking without it from now on", self.base_url)
                    with self._lock:
                        self._json_ok = False
                    json_fallback_used = True
                    continue
                if code in (401, 403):
                    if self._key_is_placeholder:
                        msg = (f"{self.base_url} requires an API key ({code} {_phrase(exc)}): set the environment "
                               f"variable {self.api_key_env}")
                    else:
                        msg = (f"the API key in {self.api_key_env} was rejected by {self.base_url} "
                               f"({code} {_phrase(exc)})")
                    raise ReasonerError(f"{where}: {msg}") from None
                if code == 404:
                    raise ReasonerError(self._redact(
                        f"{where}: model {self.model!r} not found at {self.base_url} (404: {detail or 'not found'}); "
                        "check the model name and that base_url ends in /v1")) from None
                if code not in _RETRY_STATUSES:
                    raise ReasonerError(self._redact(
                        f"{where}: {self.base_url} refused the request: {entry['error']}")) from None
                if retries >= self.max_retries:
                    what = "rate limited" if code == 429 else "server error"
                    raise ReasonerError(self._redact(
                        f"{where}: {what} from {self.base_url}: {entry['error']} "
                        f"(after {retries + 1} attempt(s))")) from None
                wait = None
                if code in _RETRY_AFTER_STATUSES:
                    wait = retry_after_seconds(exc.response.headers)
                self._pause(where, retries, wait, entry["error"])
                retries += 1
                continue
            except openai.APIConnectionError as exc:  # includes APITimeoutError
                entry["seconds"] = time.monotonic() - t0
                timed_out = isinstance(exc, openai.APITimeoutError)
                if timed_out:
                    reason = f"no answer within {self.timeout_s:g} s"
                elif exc.__cause__ is not None:
                    reason = str(exc.__cause__) or type(exc.__cause__).__name__
                else:
                    reason = str(exc)
                unreachable = None if timed_out else _unreachable(exc, self.base_url)
                entry["error"] = self._redact(("timeout: " if timed_out else "connection error: ") + reason)
                self._add(entry)
                log.debug("%s: attempt %d: %s", where, counter[0], entry["error"])
                if unreachable is not None:
                    # Nothing to wait for: one quick retry (a server just starting), then one line.
                    if retries >= min(1, self.max_retries):
                        raise ReasonerError(self._redact(
                            f"cannot reach {self.base_url}: {unreachable} ({where}, after {retries + 1} "
                            "attempt(s))")) from None
                    log.info("%s: %s; retrying once in %.2f s", where, unreachable, QUICK_RETRY_S)
                    self._sleep(QUICK_RETRY_S)
                    retries += 1
                    continue
                if retries >= self.max_retries:
                    raise ReasonerError(self._redact(
                        f"cannot reach {self.base_url}: {reason} ({where}, after {retries + 1} attempt(s))")) from None
                self._pause(where, retries, None, entry["error"])
                retries += 1
                continue
            except openai.OpenAIError as exc:  # e.g. a 200 whose body is not a chat completion
                entry["seconds"] = time.monotonic() - t0
                entry["error"] = self._redact(f"{type(exc).__name__}: {exc}")
                self._add(entry)
                raise ReasonerError(self._redact(
                    f"{where}: unexpected response from {self.base_url}: {entry['error']}")) from None
            entry["seconds"] = time.monotonic() - t0
            text, finish = _answer_text(completion)
            entry["response"] = None if text is None else self._redact(text)
            entry["finish_reason"] = finish
            usage = getattr(completion, "usage", None)
            if usage is not None:
                try:
                    entry["usage"] = usage.model_dump()
                except Exception:  # noqa: BLE001 - usage is informative only
                    pass
            if use_json and self._json_ok is None:
                with self._lock:
                    self._json_ok = True
            log.debug("%s: attempt %d: answered in %.2f s", where, counter[0], entry["seconds"])
            return text, entry

    def _use_json(self) -> bool:
        if self.json_mode is not None:
            return self.json_mode
        with self._lock:
            return self._json_ok is not False

    def _pause(self, where: str, retries: int, retry_after: float | None, error: str) -> None:
        if retry_after is not None:
            wait = min(retry_after, self.max_retry_after_s)
        else:
            # Exponential, with up to 25 % upward jitter so that concurrent workers spread out.
            wait = min(self.max_backoff_s, self.backoff_s * 2.0 ** retries * (1.0 + 0.25 * random.random()))
        log.info("%s: %s; retrying in %.2f s (retry %d of %d)", where, error, wait, retries + 1, self.max_retries)
        self._sleep(wait)

    def _add(self, entry: dict[str, Any]) -> None:
        entry = self._scrub(entry)
        with self._lock:
            self.transcript.add(**entry)

    def _scrub(self, value: Any) -> Any:
        """``value`` with the key redacted from every string in it (a model may echo it back)."""
        if not self._secret:
            return value
        if isinstance(value, str):
            return self._redact(value)
        if isinstance(value, dict):
            return {k: self._scrub(v) for k, v in value.items()}
        if isinstance(value, list):
            return [self._scrub(v) for v in value]
        return value

    def _redact(self, text: str) -> str:
        if self._secret and self._secret in text:
            text = text.replace(self._secret, "<redacted>")
        return text


# --------------------------------------------------------------------------- helpers


def _where(step: str, obj: str | None) -> str:
    return f"step {step!r}" + (f" for {obj!r}" if obj is not None else "")


_REFUSED_TEXT = ("connection refused", "errno 111", "errno 61", "winerror 10061")
_UNKNOWN_HOST_TEXT = ("name or service not known", "nodename nor servname", "no address associated",
                      "temporary failure in name resolution", "getaddrinfo failed", "name resolution")


def _unreachable(exc: BaseException, base_url: str) -> str | None:
    """What makes a connection error final (nothing to wait for), in words, or None: a refused
    connection (nothing listens at that port) or a host name that does not resolve."""
    import socket
    from urllib.parse import urlsplit

    chain: list[BaseException] = []
    seen = exc
    while seen is not None and seen not in chain and len(chain) < 10:
        chain.append(seen)
        seen = seen.__cause__ or seen.__context__
    text = " ".join(str(e) for e in chain).lower()
    parts = urlsplit(base_url)
    if any(isinstance(e, ConnectionRefusedError) for e in chain) or any(t in text for t in _REFUSED_TEXT):
        return f"connection refused: nothing listens at {parts.netloc} (is the server running, on that port?)"
    if any(isinstance(e, socket.gaierror) for e in chain) or any(t in text for t in _UNKNOWN_HOST_TEXT):
        return f"unknown host {parts.hostname!r} (check the base URL)"
    return None


def _phrase(exc: openai.APIStatusError) -> str:
    phrase = getattr(exc.response, "reason_phrase", "") or ""
    if not phrase:
        try:
            phrase = HTTPStatus(exc.status_code).phrase
        except ValueError:
            phrase = "error"
    return phrase


def _error_detail(exc: openai.APIStatusError) -> str:
    """The server's error message (from an OpenAI-style body), shortened."""
    body = exc.body
    msg: Any = None
    if isinstance(body, dict):
        msg = body.get("message")
        if msg is None and isinstance(body.get("error"), dict):
            msg = body["error"].get("message")
        if msg is None and isinstance(body.get("error"), str):
            msg = body["error"]
        if msg is None and isinstance(body.get("detail"), str):
            msg = body["detail"]
    elif isinstance(body, str):
        msg = body
    text = " ".join(str(msg).split()) if msg else ""
    return text[:300] + ("..." if len(text) > 300 else "")


def _mentions_response_format(exc: openai.APIStatusError) -> bool:
    if getattr(exc, "param", None) == "response_format":
        return True
    hay = f"{exc.message} {exc.body}".lower()
    return "response_format" in hay or "response format" in hay


def _answer_text(completion: Any) -> tuple[str | None, str | None]:
    """The assistant's text (or its refusal), and the finish reason."""
    choices = getattr(completion, "choices", None) or []
    if not choices:
        return None, None
    choice = choices[0]
    message = getattr(choice, "message", None)
    text = getattr(message, "content", None) if message is not None else None
    if not text and message is not None and getattr(message, "refusal", None):
        text = message.refusal
    return text, getattr(choice, "finish_reason", None)
