"""The OpenAI-compatible reasoner, through the real SDK against a loopback chat-completions server.

Nothing here talks to the internet: :mod:`chat_server` is a real HTTP server on
127.0.0.1 with scripted replies. Backoffs are small (0.05 s); the slow tests wait about
1 s each on purpose (a 1 s answer delay, Retry-After: 1, three concurrent 1 s answers).
"""

from __future__ import annotations

import base64
import io
import json
import logging
import time
import traceback

import numpy as np
import pytest
from PIL import Image

from chat_server import ChatServer, Received, answer, chat_server, close, free_port, hang, refusal, status  # noqa: F401
from dualgrasp.errors import InputError
from dualgrasp.reasoning import prompts
from dualgrasp.reasoning.base import (AllocationRequest, CellGeometry, CellRequest, GroundingRequest, ObjectSummary,
                                      Reasoner, ReasonerError, Transcript)
from dualgrasp.reasoning.openai_reasoner import OpenAIReasoner, retry_after_seconds
from dualgrasp.reasoning.replay import ReplayReasoner, read_transcript, write_transcript
from dualgrasp.reasoning.schemas import AllocationAnswer, CellAnswer, GroundingAnswer, ObjectsAnswer

ENV = "DUALGRASP_TEST_VLM_KEY"
KEY = "sk-test-Zq8XvT3kLm9pQ2rW7yB4nC6d"
MODEL = "test-vlm-7b"
TASK = "open the bottle and pour it into the cup"


# --------------------------------------------------------------------------- requests


def obj(name: str, proposal: int, y: float) -> ObjectSummary:
    return ObjectSummary(name, proposal, np.array([0.5, y, 0.1]), np.array([0.08, 0.07, 0.2]))


BOTTLE, CUP, POT = obj("bottle", 1, -0.2), obj("cup", 2, 0.2), obj("pot", 3, 0.0)


def image(h: int = 48, w: int = 64, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def cell_request(o: ObjectSummary, arm: str, *, seed: int = 1) -> CellRequest:
    """A 2 x 2 grid; cell 3 is off the object."""
    cells = tuple(CellGeometry(label=str(i + 1), row=i // 2, col=i % 2, num_points=0 if i == 2 else 20,
                               center=np.array([0.5, 0.0, 0.1]), top_height=0.2, bottom_height=0.0,
                               radial=0.02, thickness=0.03) for i in range(4))
    return CellRequest(task=TASK, obj=o, arm=arm, image=image(40, 40, seed), rows=2, cols=2, cells=cells,
                       image_right_in_rig=np.array([0.0, -1.0, 0.0]))


def allocation_request(with_image: bool = True) -> AllocationRequest:
    return AllocationRequest(task=TASK, objects=(BOTTLE, CUP), image=image(30, 50, 3) if with_image else None)


def grounding_request() -> GroundingRequest:
    return GroundingRequest(task=TASK, names=("bottle", "cup"), image=image(48, 64, 7), marks={1: BOTTLE, 4: CUP})


ALLOC_OK = {"objects": [{"name": "bottle", "arm": "right"}, {"name": "cup", "arm": "left"}]}
RIGHT_CELL = {"objects": ["bottle"], "num_hands_robot": 1, "cell_robot_right": ["2"], "cell_robot_left": []}
BIMANUAL_CELLS = {"objects": ["pot"], "num_hands_robot": 2, "cell_robot_right": ["2"], "cell_robot_left": ["1"]}


# --------------------------------------------------------------------------- fixtures and helpers


@pytest.fixture(autouse=True)
def key_env(monkeypatch):
    monkeypatch.setenv(ENV, KEY)


def make(server: ChatServer, **kw) -> OpenAIReasoner:
    opts = dict(model=MODEL, base_url=server.base_url, api_key_env=ENV, timeout_s=5.0, max_retries=2,
                backoff_s=0.05, max_repairs=2)
    opts.update(kw)
    return OpenAIReasoner(**opts)


def decode_data_url(url: str) -> Image.Image:
    prefix = "data:image/png;base64,"
    assert url.startswith(prefix)
    return Image.open(io.BytesIO(base64.b64decode(url[len(prefix):])))


def object_in_prompt(rec: Received) -> str:
    """The object a cells prompt is about ("a crop of the <name> (")."""
    text = rec.text(1)
    return text.split("crop of the ", 1)[1].split(" (", 1)[0]


# --------------------------------------------------------------------------- valid answers


def test_is_a_reasoner(chat_server):
    r = make(chat_server)
    assert isinstance(r, Reasoner)
    assert r.name == "openai"
    assert KEY not in repr(r)


def test_extract_objects(chat_server):
    chat_server.script(answer({"objects": ["bottle", "cup"]}))
    r = make(chat_server)
    got = r.extract_objects(TASK)
    assert isinstance(got, ObjectsAnswer) and got.objects == ["bottle", "cup"]
    [rec] = chat_server.requests
    assert rec.path == "/v1/chat/completions"
    assert rec.headers["authorization"] == f"Bearer {KEY}"
    assert rec.body["model"] == MODEL
    assert rec.body["temperature"] == 0.0
    assert rec.body["response_format"] == {"type": "json_object"}
    system, user = rec.messages
    assert system == {"role": "system", "content": prompts.SYSTEM}
    assert user["role"] == "user" and user["content"] == prompts.extraction_prompt(TASK)
    assert TASK in rec.text(1)
    [entry] = r.transcript.entries
    assert entry["step"] == "extract" and entry["object"] is None and entry["attempt"] == 1
    assert entry["parsed"] == {"objects": ["bottle", "cup"]} and entry["accepted"] is True
    assert entry["response"] == json.dumps({"objects": ["bottle", "cup"]})
    assert entry["request"]["model"] == MODEL and entry["seconds"] >= 0


def test_ground_sends_the_image(chat_server):
    req = grounding_request()
    chat_server.script(answer({"objects": [{"name": "bottle", "mark": 1}, {"name": "cup", "mark": 4}]}))
    r = make(chat_server)
    got = r.ground(req)
    assert isinstance(got, GroundingAnswer)
    assert {o.name: o.mark for o in got.objects} == {"bottle": 1, "cup": 4}
    [rec] = chat_server.requests
    text = rec.text(1)
    assert "bottle" in text and "cup" in text and TASK in text
    [url] = rec.image_urls()
    img = decode_data_url(url)
    assert img.format == "PNG" and img.size == (64, 48)
    np.testing.assert_array_equal(np.asarray(img.convert("RGB")), req.image)
    # The transcript keeps a digest, not the pixels.
    entry = r.transcript.entries[0]
    part = entry["request"]["messages"][1]["content"][1]
    assert part["type"] == "image" and (part["width"], part["height"]) == (64, 48) and len(part["sha256"]) == 64
    assert "base64" not in json.dumps(r.transcript.entries)


@pytest.mark.parametrize("with_image", [True, False])
def test_allocate(chat_server, with_image):
    chat_server.script(answer(ALLOC_OK))
    r = make(chat_server)
    got = r.allocate(allocation_request(with_image))
    assert isinstance(got, AllocationAnswer) and got.as_dict() == {"bottle": "right", "cup": "left"}
    [rec] = chat_server.requests
    assert "bottle" in rec.text(1) and "cup" in rec.text(1)
    if with_image:
        assert decode_data_url(rec.image_urls()[0]).size == (50, 30)
    else:
        assert rec.messages[1]["content"] == prompts.allocation_prompt(allocation_request(False))
        assert rec.image_urls() == []


def test_select_cells_in_request_order(chat_server):
    answers = {"bottle": RIGHT_CELL, "pot": BIMANUAL_CELLS}
    chat_server.handler = lambda rec: answer(answers[object_in_prompt(rec)])
    r = make(chat_server)
    reqs = [cell_request(POT, "bimanual"), cell_request(BOTTLE, "right", seed=2)]
    got = r.select_cells(reqs)
    assert all(isinstance(a, CellAnswer) for a in got)
    assert [a.objects for a in got] == [["pot"], ["bottle"]]
    assert got[0].cell_robot_left == ["1"] and got[1].cell_robot_right == ["2"]
    assert sorted(object_in_prompt(rec) for rec in chat_server.requests) == ["bottle", "pot"]
    for rec in chat_server.requests:
        assert decode_data_url(rec.image_urls()[0]).size == (40, 40)
    assert sorted(e["object"] for e in r.transcript.entries) == ["bottle", "pot"]
    assert {e["step"] for e in r.transcript.entries} == {"cells"}
    assert r.select_cells([]) == []


# --------------------------------------------------------------------------- answers that need no repair


@pytest.mark.parametrize("text", [
    "```json\n" + json.dumps(RIGHT_CELL) + "\n```",
    "Here is my answer: " + json.dumps(RIGHT_CELL) + " Hope it helps.",
    json.dumps({**RIGHT_CELL, "reasoning": "the body is the functional grasp", "confidence": 0.9}),
], ids=["fenced", "in-prose", "extra-keys"])
def test_tolerated_answers(chat_server, text):
    chat_server.script(answer(text))
    r = make(chat_server)
    [got] = r.select_cells([cell_request(BOTTLE, "right")])
    assert got.cell_robot_right == ["2"]
    assert len(chat_server.requests) == 1


# --------------------------------------------------------------------------- generous reading


def cells_answer(chat_server, content, arm="right", o=BOTTLE):
    before = len(chat_server.requests)
    chat_server.script(answer(content))
    r = make(chat_server)
    [got] = r.select_cells([cell_request(o, arm)])
    assert len(chat_server.requests) == before + 1, "a usable answer is not asked again"
    [entry] = r.transcript.entries
    assert entry["accepted"] is True and list(got.notes) == entry["notes"]
    assert entry["parsed"] == got.model_dump()
    return got


def test_several_cells_for_one_hand_are_its_region(chat_server):
    got = cells_answer(chat_server, {**RIGHT_CELL, "cell_robot_right": ["1", "2", "4"]})
    assert got.cell_robot_right == ["1", "2", "4"] and got.cell_robot_left == []
    assert any("3 cells for the right hand" in n and "union" in n for n in got.notes)


def test_several_cells_one_off_the_object(chat_server):
    got = cells_answer(chat_server, {**RIGHT_CELL, "cell_robot_right": ["2", 3, "9"]})
    assert got.cell_robot_right == ["2"]
    assert any("cell '3' does not cover the bottle" in n for n in got.notes)
    assert any("cell '9'" in n and "does not exist" in n for n in got.notes)


def test_num_hands_robot_is_what_the_cells_say(chat_server):
    got = cells_answer(chat_server, {**RIGHT_CELL, "num_hands_robot": 2})
    assert got.num_hands_robot == 1 and got.cell_robot_right == ["2"]
    assert any("num_hands_robot 2 disagrees" in n for n in got.notes)
    got = cells_answer(chat_server, {**BIMANUAL_CELLS, "num_hands_robot": "1"}, arm="bimanual", o=POT)
    assert got.num_hands_robot == 2 and (got.cell_robot_left, got.cell_robot_right) == (["1"], ["2"])


@pytest.mark.parametrize("content, right", [
    ({"objects": ["Bottle"], "num_hands_robot": 1, "cell_robot_right": [2]}, ["2"]),
    ({"objects": "the bottle", "cell_robot_right": "cell 2"}, ["2"]),
    ({"objects": ["bottle"], "num_hands_robot": 1, "cell_robot_right": ["1, 2"], "cell_robot_left": None}, ["1", "2"]),
    ({"objects": ["bottle"], "num_hands_robot": 1, "cell_robot_right": [], "cell_robot_left": ["2"]}, ["2"]),
    ({"objects": ["bottle"], "num_hands_robot": 1, "cell_robot_right": ["2", "2.0", 2.0]}, ["2"]),
    ({"objects": ["mug"], "num_hands_robot": 1, "cell_robot_right": ["2"], "why": "it is the body"}, ["2"]),
], ids=["case-and-number", "strings", "comma-list", "other-hand", "repeats", "other-name"])
def test_cells_read_generously(chat_server, content, right):
    got = cells_answer(chat_server, content)
    assert got.cell_robot_right == right and got.cell_robot_left == [] and got.objects == ["bottle"]


def test_bimanual_shared_cell(chat_server):
    got = cells_answer(chat_server, {**BIMANUAL_CELLS, "cell_robot_right": ["1", "2"], "cell_robot_left": ["1"]},
                       arm="bimanual", o=POT)
    assert (got.cell_robot_left, got.cell_robot_right) == (["1"], ["2"])


def test_allocation_read_generously(chat_server):
    chat_server.script(answer({"objects": [{"name": " Bottle", "arm": "Right arm"}, {"name": "CUP", "arm": "both"},
                                           {"name": "table", "arm": "left"}], "comment": "easy"}))
    r = make(chat_server)
    got = r.allocate(allocation_request())
    assert got.as_dict() == {"bottle": "right", "cup": "bimanual"}
    assert len(chat_server.requests) == 1
    assert any("'table'" in n and "ignored" in n for n in got.notes)
    assert r.transcript.entries[0]["notes"] == list(got.notes)


def test_allocation_missing_object_is_left_to_the_planner(chat_server):
    chat_server.script(answer({"objects": [{"name": "cup", "arm": "left"}]}))
    r = make(chat_server)
    got = r.allocate(allocation_request())
    assert got.as_dict() == {"cup": "left"} and len(chat_server.requests) == 1
    assert any("no arm for the bottle" in n for n in got.notes)


def test_allocation_as_a_mapping(chat_server):
    chat_server.script(answer({"bottle": "right", "cup": "left"}))
    got = make(chat_server).allocate(allocation_request())
    assert got.as_dict() == {"bottle": "right", "cup": "left"} and got.notes


def test_grounding_read_generously(chat_server):
    chat_server.script(answer({"objects": [{"name": "BOTTLE", "mark": "#1"}, {"name": "cup", "mark": 9},
                                           {"name": "plate", "mark": 4}]}))
    got = make(chat_server).ground(grounding_request())
    assert {o.name: o.mark for o in got.objects} == {"bottle": 1}  # the cup: mark 9 does not exist
    assert any("mark 9" in n for n in got.notes) and any("no mark for the cup" in n for n in got.notes)
    assert len(chat_server.requests) == 1


def test_extraction_read_generously(chat_server):
    chat_server.script(answer({"objects": ["Bottle", " ", "bottle", "cup", 3.5, {"name": "pot"}]}))
    got = make(chat_server).extract_objects(TASK)
    assert got.objects == ["Bottle", "cup", "3.5", "pot"]
    assert any("twice" in n for n in got.notes) and any("empty" in n for n in got.notes)


def test_replay_keeps_the_notes(chat_server, tmp_path):
    chat_server.script(answer({**RIGHT_CELL, "cell_robot_right": ["1", "2"], "num_hands_robot": 2}))
    r = make(chat_server)
    [live] = r.select_cells([cell_request(BOTTLE, "right")])
    path = write_transcript(r.transcript, tmp_path / "transcript.jsonl")
    [again] = ReplayReasoner(path).select_cells([cell_request(BOTTLE, "right")])
    assert again == live and again.notes == live.notes and len(live.notes) == 2


# --------------------------------------------------------------------------- repairs


REPAIR_CASES = {
    "prose": ("allocate", "I think the right arm should take the bottle and the left one the cup.",
              "not a JSON object"),
    "refusal": ("allocate", refusal("I'm sorry, I can't help with that."), "not a JSON object"),
    "unknown-objects": ("allocate", {"objects": [{"name": "bottel", "arm": "right"}, {"name": "cupp", "arm": "left"}]},
                        "unknown object 'bottel'"),
    "bad-arms": ("allocate", {"objects": [{"name": "bottle", "arm": "up"}, {"name": "cup", "arm": "sideways"}]},
                 "the arm for 'bottle' must be 'left', 'right' or 'bimanual'"),
    "cell-out-of-range": ("cells", {**RIGHT_CELL, "cell_robot_right": ["7"]}, "cell '7' for the right hand does not exist"),
    "no-cells": ("cells", {**RIGHT_CELL, "cell_robot_right": []}, "no cell for the right hand"),
    "off-object-cell": ("cells", {**RIGHT_CELL, "cell_robot_right": ["3"]}, "does not cover the bottle"),
}


@pytest.mark.parametrize("case", list(REPAIR_CASES))
def test_repair_turn(chat_server, case):
    step, bad, problem = REPAIR_CASES[case]
    first = bad if hasattr(bad, "kind") else answer(bad)
    good = ALLOC_OK if step == "allocate" else RIGHT_CELL
    chat_server.script(first, answer(good))
    r = make(chat_server)
    if step == "allocate":
        got = r.allocate(allocation_request())
        assert got.as_dict() == {"bottle": "right", "cup": "left"}
    else:
        [got] = r.select_cells([cell_request(BOTTLE, "right")])
        assert got.cell_robot_right == ["2"]
    assert len(chat_server.requests) == 2
    second = chat_server.requests[1]
    system, user, assistant, repair = second.messages
    assert system["role"] == "system" and user == chat_server.requests[0].messages[1]
    bad_text = bad.content if hasattr(bad, "kind") else json.dumps(bad) if isinstance(bad, dict) else bad
    assert assistant == {"role": "assistant", "content": bad_text}
    assert repair["role"] == "user" and problem in repair["content"]
    assert prompts.expected_format(step) in repair["content"]
    first_entry, second_entry = r.transcript.entries
    assert problem in first_entry["problem"] and first_entry["accepted"] is False
    assert second_entry["accepted"] is True and second_entry["turn"] == 1 and second_entry["attempt"] == 2


def test_never_valid_json(chat_server):
    chat_server.handler = lambda rec: answer("I would grasp the bottle by its body.")
    r = make(chat_server, max_repairs=2)
    with pytest.raises(ReasonerError) as err:
        r.select_cells([cell_request(BOTTLE, "right")])
    assert len(chat_server.requests) == 3
    msg = str(err.value)
    assert "'cells'" in msg and "'bottle'" in msg and "not a JSON object" in msg and "3 exchange" in msg
    assert len(r.transcript.entries) == 3
    assert [e["turn"] for e in r.transcript.entries] == [0, 1, 2]
    # Each repair turn carries the whole conversation so far.
    assert [len(rec.messages) for rec in chat_server.requests] == [2, 4, 6]


def test_no_repairs(chat_server):
    chat_server.script(answer("nope"))
    r = make(chat_server, max_repairs=0)
    with pytest.raises(ReasonerError, match="'extract'"):
        r.extract_objects(TASK)
    assert len(chat_server.requests) == 1


# --------------------------------------------------------------------------- delays and transport errors


def test_slow_answer_still_works(chat_server):
    chat_server.script(answer({"objects": ["cup"]}, delay=1.0))
    r = make(chat_server, timeout_s=5.0)
    t0 = time.monotonic()
    assert r.extract_objects("pick up the cup").objects == ["cup"]
    assert time.monotonic() - t0 >= 1.0
    assert len(chat_server.requests) == 1 and r.transcript.entries[0]["seconds"] >= 1.0


def test_hang_is_retried_then_answered(chat_server):
    chat_server.script(hang(10), answer({"objects": ["cup"]}))
    r = make(chat_server, timeout_s=0.3, max_retries=2)
    assert r.extract_objects("pick up the cup").objects == ["cup"]
    assert len(chat_server.requests) == 2
    assert r.transcript.entries[0]["error"].startswith("timeout")


def test_hang_beyond_timeout_fails(chat_server):
    chat_server.script(hang(10), hang(10))
    r = make(chat_server, timeout_s=0.3, max_retries=1)
    t0 = time.monotonic()
    with pytest.raises(ReasonerError, match=r"no answer within 0.3 s.*2 attempt") as err:
        r.extract_objects("pick up the cup")
    assert time.monotonic() - t0 < 3.0
    assert chat_server.base_url in str(err.value)
    assert len(chat_server.requests) == 2
    assert [e["attempt"] for e in r.transcript.entries] == [1, 2]


def test_retry_after_is_honoured(chat_server):
    chat_server.script(status(429, "Rate limit reached", retry_after=1), answer({"objects": ["cup"]}))
    r = make(chat_server, backoff_s=0.05)
    assert r.extract_objects("pick up the cup").objects == ["cup"]
    first, second = chat_server.requests
    assert second.start - first.start >= 1.0
    assert r.transcript.entries[0]["error"].startswith("429 Too Many Requests")
    assert r.transcript.entries[0]["status"] == 429


def test_429_without_retry_after_backs_off(chat_server):
    chat_server.script(status(429), status(429), answer({"objects": ["cup"]}))
    r = make(chat_server, backoff_s=0.05, max_retries=3)
    assert r.extract_objects("pick up the cup").objects == ["cup"]
    a, b, c = (rec.start for rec in chat_server.requests)
    assert 0.05 <= b - a < 0.9      # backoff_s (+ jitter)
    assert 0.1 <= c - b < 0.9       # doubled


@pytest.mark.parametrize("code", [500, 502, 503])
def test_server_errors_are_retried(chat_server, code):
    chat_server.script(status(code), status(code), answer({"objects": ["cup"]}))
    r = make(chat_server, max_retries=2)
    assert r.extract_objects("pick up the cup").objects == ["cup"]
    assert len(chat_server.requests) == 3
    assert [e["status"] for e in r.transcript.entries[:2]] == [code, code]


def test_503_retry_after_is_honoured(chat_server):
    chat_server.script(status(503, retry_after="0.6"), answer({"objects": ["cup"]}))
    r = make(chat_server)
    r.extract_objects("pick up the cup")
    first, second = chat_server.requests
    assert second.start - first.start >= 0.6


def test_server_errors_exhaust_retries(chat_server):
    chat_server.handler = lambda rec: status(500, "upstream exploded")
    r = make(chat_server, max_retries=2)
    with pytest.raises(ReasonerError, match=r"server error.*500 Internal Server Error: upstream exploded.*3 attempt"):
        r.extract_objects("pick up the cup")
    assert len(chat_server.requests) == 3


def test_dropped_connection_is_retried(chat_server):
    chat_server.script(close(), answer({"objects": ["cup"]}))
    r = make(chat_server)
    assert r.extract_objects("pick up the cup").objects == ["cup"]
    assert r.transcript.entries[0]["error"].startswith("connection error")


def test_connection_refused():
    port = free_port()
    r = OpenAIReasoner(model=MODEL, base_url=f"http://127.0.0.1:{port}/v1", api_key_env=ENV, max_retries=2,
                       backoff_s=0.05, timeout_s=2.0)
    t0 = time.monotonic()
    with pytest.raises(ReasonerError, match=rf"cannot reach http://127.0.0.1:{port}/v1: .*(refused|connect)") as err:
        r.extract_objects("pick up the cup")
    assert time.monotonic() - t0 < 3.0
    # Nothing listens: one quick retry, not the configured backoff, then one line.
    assert "2 attempt" in str(err.value) and "nothing listens" in str(err.value) and "\n" not in str(err.value)
    assert len(r.transcript.entries) == 2 and all(e["error"] for e in r.transcript.entries)



def test_the_connection_check_fails_at_once_when_nothing_listens():
    port = free_port()
    r = OpenAIReasoner(model=MODEL, base_url=f"http://127.0.0.1:{port}/v1", api_key_env=ENV, max_retries=4,
                       backoff_s=5.0, timeout_s=30.0)
    waits = []
    r._sleep = waits.append
    with pytest.raises(ReasonerError, match=rf"cannot reach http://127.0.0.1:{port}/v1: connection refused.*"
                                            r"connection check, after 2 attempt") as err:
        r.check_connection()
    assert waits == [pytest.approx(0.25)]  # the one quick retry, not the backoff
    assert "\n" not in str(err.value) and KEY not in str(err.value)


def test_the_connection_check_passes_on_any_http_answer_and_asks_nothing(chat_server):
    # The loopback server answers GET /v1/models with 404: a server is there. Nothing is asked
    # (no chat request, no transcript entry).
    r = make(chat_server)
    r.check_connection()
    assert chat_server.requests == [] and r.transcript.entries == []


def test_unknown_host_fails_after_one_retry():
    r = OpenAIReasoner(model=MODEL, base_url="http://dualgrasp-test.invalid/v1", api_key_env=ENV, max_retries=4,
                       backoff_s=5.0)
    r._sleep = lambda s: None  # no wait: the count of attempts is the point
    with pytest.raises(ReasonerError, match=r"unknown host 'dualgrasp-test.invalid'.*2 attempt"):
        r.extract_objects("pick up the cup")
    assert len(r.transcript.entries) == 2


def test_timeouts_keep_their_backoff(chat_server):
    chat_server.script(hang(10), hang(10), answer({"objects": ["cup"]}))
    r = make(chat_server, timeout_s=0.2, max_retries=3)
    waits = []
    r._sleep = waits.append
    assert r.extract_objects("pick up the cup").objects == ["cup"]
    assert len(waits) == 2 and waits[1] > waits[0] >= 0.05  # exponential, not the quick retry


@pytest.mark.parametrize("code", [401, 403])
def test_rejected_key(chat_server, code):
    # Real servers echo (part of) the key in their message: it must go nowhere.
    chat_server.script(status(code, f"Incorrect API key provided: {KEY}"))
    r = make(chat_server)
    with pytest.raises(ReasonerError) as err:
        r.extract_objects("pick up the cup")
    msg = str(err.value)
    assert ENV in msg and "rejected" in msg and KEY not in msg
    assert len(chat_server.requests) == 1  # no retry
    assert KEY not in json.dumps(r.transcript.entries)


def test_missing_key_with_local_server(chat_server, monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    chat_server.script(answer({"objects": ["cup"]}), status(401))
    r = make(chat_server, api_key_env=None)  # no variable named: a local server may need no key
    assert r.extract_objects("pick up the cup").objects == ["cup"]
    assert chat_server.requests[0].headers["authorization"] == "Bearer not-needed"
    with pytest.raises(ReasonerError, match="requires an API key.*OPENAI_API_KEY"):
        r.extract_objects("pick up the cup")


@pytest.mark.parametrize("value", [None, "", "   "], ids=["unset", "empty", "blank"])
def test_named_key_variable_must_hold_a_key(chat_server, monkeypatch, value):
    if value is None:
        monkeypatch.delenv(ENV)
    else:
        monkeypatch.setenv(ENV, value)
    with pytest.raises(InputError) as err:
        make(chat_server)  # a local server, but a variable was named: it must hold the key
    msg = str(err.value)
    assert ENV in msg and ("not set" if value is None else "empty") in msg and "\n" not in msg
    assert chat_server.requests == []


def test_missing_key_without_base_url(monkeypatch):
    monkeypatch.delenv(ENV)
    with pytest.raises(InputError, match=ENV):
        OpenAIReasoner(model=MODEL, api_key_env=ENV)
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(InputError, match="OPENAI_API_KEY is not set"):
        OpenAIReasoner(model=MODEL)


def test_default_base_url_and_options(monkeypatch):
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    r = OpenAIReasoner(model=MODEL, api_key_env=ENV)
    assert r.base_url == "https://api.openai.com/v1"
    assert r._client.max_retries == 0  # the retry loop is ours
    for bad in ({"max_retries": -1}, {"concurrency": 0}, {"timeout_s": 0}, {"model": ""}):
        with pytest.raises(InputError):
            OpenAIReasoner(**{"model": MODEL, "api_key_env": ENV, **bad})


def test_model_not_found(chat_server):
    chat_server.script(status(404, f"The model `{MODEL}` does not exist"))
    r = make(chat_server)
    with pytest.raises(ReasonerError, match=f"model '{MODEL}' not found"):
        r.extract_objects("pick up the cup")
    assert len(chat_server.requests) == 1


def test_other_client_error_fails_at_once(chat_server):
    chat_server.script(status(422, "messages: too long"))
    r = make(chat_server)
    with pytest.raises(ReasonerError, match="422 Unprocessable Entity: messages: too long"):
        r.extract_objects("pick up the cup")
    assert len(chat_server.requests) == 1


def test_retry_after_parsing():
    assert retry_after_seconds({"retry-after": "2"}) == 2.0
    assert retry_after_seconds({"retry-after": "0.5"}) == 0.5
    assert retry_after_seconds({"retry-after-ms": "250", "retry-after": "9"}) == 0.25
    now = 1_700_000_000.0
    date = "Tue, 14 Nov 2023 22:13:23 GMT"  # now + 3 s
    assert retry_after_seconds({"retry-after": date}, now=now) == pytest.approx(3.0)
    assert retry_after_seconds({"retry-after": date}, now=now + 10) == 0.0
    assert retry_after_seconds({"retry-after": "soon"}) is None
    assert retry_after_seconds({}) is None


# --------------------------------------------------------------------------- json mode


def rejects_response_format(rec: Received):
    if "response_format" in rec.body:
        return status(400, "Unsupported parameter: 'response_format' is not supported with this model.",
                      param="response_format")
    return answer({"objects": ["cup"]})


def test_json_mode_fallback(chat_server):
    chat_server.handler = rejects_response_format
    r = make(chat_server)
    assert r.extract_objects("pick up the cup").objects == ["cup"]
    assert ["response_format" in rec.body for rec in chat_server.requests] == [True, False]
    assert r.extract_objects("pick up the cup").objects == ["cup"]  # remembered: asked once, without
    assert ["response_format" in rec.body for rec in chat_server.requests] == [True, False, False]
    assert r.transcript.entries[0]["status"] == 400
    assert r.transcript.entries[1]["request"]["response_format"] is None


def test_json_mode_forced_on_is_an_error(chat_server):
    chat_server.handler = rejects_response_format
    r = make(chat_server, json_mode=True)
    with pytest.raises(ReasonerError, match="400 Bad Request"):
        r.extract_objects("pick up the cup")
    assert len(chat_server.requests) == 1


def test_json_mode_off(chat_server):
    chat_server.handler = rejects_response_format
    r = make(chat_server, json_mode=False)
    assert r.extract_objects("pick up the cup").objects == ["cup"]
    assert "response_format" not in chat_server.requests[0].body


# --------------------------------------------------------------------------- concurrency


def test_select_cells_concurrently(chat_server):
    objs = [obj("bottle", 1, -0.2), obj("cup", 2, 0.2), obj("mug", 3, 0.1)]

    def slow(rec: Received):
        name = object_in_prompt(rec)
        return answer({**RIGHT_CELL, "objects": [name]}, delay=1.0)

    chat_server.handler = slow
    r = make(chat_server, concurrency=8)
    t0 = time.monotonic()
    got = r.select_cells([cell_request(o, "right", seed=i) for i, o in enumerate(objs)])
    elapsed = time.monotonic() - t0
    assert elapsed < 2.5, elapsed
    assert [a.objects for a in got] == [["bottle"], ["cup"], ["mug"]]
    assert chat_server.max_in_flight >= 2
    recs = chat_server.requests
    deadline = time.monotonic() + 5.0  # the server notes a request's end just after sending the answer
    while any(x.end is None for x in recs) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert len(recs) == 3 and max(x.start for x in recs) < min(x.end for x in recs)  # all overlapped
    assert sorted(e["object"] for e in r.transcript.entries) == ["bottle", "cup", "mug"]


def test_select_cells_failure_is_raised(chat_server):
    chat_server.handler = lambda rec: (answer(RIGHT_CELL) if object_in_prompt(rec) == "bottle"
                                       else answer("no idea"))
    r = make(chat_server, max_repairs=1)
    with pytest.raises(ReasonerError, match="'cup'"):
        r.select_cells([cell_request(BOTTLE, "right"), cell_request(obj("cup", 2, 0.2), "right")])


# --------------------------------------------------------------------------- secrets


def test_key_never_leaks(chat_server, caplog):
    caplog.set_level(logging.DEBUG)
    chat_server.script(
        answer({"objects": ["bottle", "cup"]}),
        status(429, f"slow down, {KEY}", retry_after="0.05"),
        answer(f"my key is {KEY}, not JSON"),          # a model echoing the key: redacted in the record
        answer(ALLOC_OK),
        status(400, f"bad request from key {KEY}"),
        status(401, f"Incorrect API key provided: {KEY}"),
    )
    r = make(chat_server)
    r.extract_objects(TASK)
    r.allocate(allocation_request())
    errors = []
    for _ in range(2):
        with pytest.raises(ReasonerError) as err:
            r.extract_objects(TASK)
        errors.append(err.value)
    assert chat_server.requests[-1].headers["authorization"] == f"Bearer {KEY}"  # it was sent...
    # ...and recorded, logged or raised nowhere.
    assert KEY not in json.dumps(r.transcript.entries)
    assert KEY not in caplog.text
    for record in caplog.records:
        assert KEY not in record.getMessage()
        assert KEY not in repr(record.args)
    for exc in errors:
        assert KEY not in str(exc) and KEY not in repr(exc)
        assert KEY not in "".join(traceback.format_exception(exc))
    assert KEY not in repr(r)
    assert caplog.records, "expected some log records at DEBUG"


# --------------------------------------------------------------------------- replay


def record_session(server: ChatServer) -> tuple[OpenAIReasoner, list]:
    cells = {"bottle": RIGHT_CELL, "pot": BIMANUAL_CELLS}
    server.script(
        answer({"objects": ["bottle", "cup"]}),
        answer({"objects": [{"name": "bottle", "mark": 1}, {"name": "cup", "mark": 4}]}),
        status(500),
        answer("let me think"),
        answer(ALLOC_OK),
    )
    calls = {"bottle": 0}

    def cells_handler(rec: Received):
        name = object_in_prompt(rec)
        if name == "bottle" and calls["bottle"] == 0:  # one bad answer, repaired
            calls["bottle"] += 1
            return answer({**RIGHT_CELL, "cell_robot_right": ["9"]})
        return answer(cells[name])

    r = make(server)
    got = [r.extract_objects(TASK), r.ground(grounding_request()), r.allocate(allocation_request())]
    server.handler = cells_handler
    got.append(r.select_cells([cell_request(BOTTLE, "right"), cell_request(POT, "bimanual")]))
    return r, got


def replay_all(rr) -> list:
    return [rr.extract_objects(TASK), rr.ground(grounding_request()), rr.allocate(allocation_request()),
            rr.select_cells([cell_request(BOTTLE, "right"), cell_request(POT, "bimanual")])]


def test_replay_gives_the_recorded_answers(chat_server, tmp_path):
    r, recorded = record_session(chat_server)
    assert len(r.transcript.entries) == 8  # 1 + 1 + (500, prose, ok) + (bad, ok) + 1
    path = write_transcript(r.transcript, tmp_path / "transcript.jsonl")
    assert len(path.read_text().splitlines()) == 8
    assert not [p for p in tmp_path.iterdir() if p.name != "transcript.jsonl"]  # no temp file left
    chat_server.stop()  # no server from here on
    rr = ReplayReasoner(path)
    assert isinstance(rr, Reasoner) and rr.name == "replay"
    assert replay_all(rr) == recorded
    assert rr.remaining() == {}
    # A replay's transcript replays too.
    assert replay_all(ReplayReasoner(rr.transcript)) == recorded
    with pytest.raises(ReasonerError, match=r"no recorded answer left for step 'cells' for 'bottle'"):
        rr.select_cells([cell_request(BOTTLE, "right")])


def test_replay_missing_entries(tmp_path):
    t = Transcript()
    t.add(step="extract", object=None, parsed={"objects": ["cup"]}, response='{"objects": ["cup"]}',
          accepted=True, attempt=1)
    t.add(step="cells", object="cup", parsed={**RIGHT_CELL, "objects": ["cup"]}, accepted=False,
          problem="x", attempt=1)
    path = write_transcript(t, tmp_path / "transcript.jsonl")
    assert read_transcript(path).entries == t.entries
    rr = ReplayReasoner(path)
    assert rr.extract_objects("pick up the cup").objects == ["cup"]
    with pytest.raises(ReasonerError, match="no recorded answer left for step 'extract'"):
        rr.extract_objects("pick up the cup")
    with pytest.raises(ReasonerError, match="step 'allocate'"):
        rr.allocate(allocation_request())
    with pytest.raises(ReasonerError, match="step 'cells' for 'cup'"):  # only a rejected answer was recorded
        rr.select_cells([cell_request(obj("cup", 2, 0.2), "right")])


def test_replay_answer_that_does_not_fit(tmp_path):
    rr = ReplayReasoner([{"step": "allocate", "object": None, "parsed": ALLOC_OK, "accepted": True}])
    other = AllocationRequest(task=TASK, objects=(POT,))
    with pytest.raises(ReasonerError, match="does not fit this request: unknown object 'bottle'"):
        rr.allocate(other)


def test_read_transcript_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_transcript(tmp_path / "nope.jsonl")
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"step": "extract"}\n{oops\n')
    with pytest.raises(InputError, match="line 2"):
        ReplayReasoner(bad)
