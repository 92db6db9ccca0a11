"""The planning service under attack (issue 30; app/service.py, docs/reliability.md
"Service"): a dead worker is replaced, workers die with the server, bodies and echoes are
bounded, no 500 echoes internals, slow clients are cut off, abandoned work stops.

In-process (FastAPI's TestClient, a Planner on one thread, the Guard layer on its own) where the
promise is the application's; against ONE real ``throwing serve --workers 1`` (started once for
this module, on a free port, killed at the end) where it takes real processes, sockets and signals.
The test that kills the server runs last."""

from __future__ import annotations

import asyncio
import dataclasses
import http.client
import json
import logging
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest

fastapi = pytest.importorskip("fastapi", reason="the optional package fastapi is not installed")
pytest.importorskip("uvicorn", reason="the optional package uvicorn is not installed")
from fastapi.testclient import TestClient  # noqa: E402

from app import service  # noqa: E402
from conftest import EXTREME_MOTION, bad_cli  # noqa: E402
from throwing.errors import UserError  # noqa: E402

LINUX = sys.platform.startswith("linux")
SMALL_PLAN = {"situation": "l1", "target": 1.0, "budget": 64, "popsize": 8, "trajectories": False}
#: A plan that never solves (no landing window: an exact landing) and would run for its whole time
#: limit: 10,000 updates of 16 analytic throws in the action space (about 13 ms an update).
ENDLESS_PLAN = {"situation": {"name": "exact", "landing_tolerance": 0.0}, "target": 1.0, "method": "cma",
                "space": "action", "popsize": 16, "max_updates": 10_000, "trajectories": False}
MOTION = {"theta_init": [0.5, 0.5, 0.5], "weights": [[0.0] * 10] * 3, "trajectories": False}
#: The live server's --client-timeout [s].
CLIENT_TIMEOUT = 2.0


# ---------------------------------------------------------------- in-process: one planner on a thread
@pytest.fixture(scope="module")
def planner():
    p = service.Planner(workers=1, queue=2, time_limit=30.0)
    yield p
    p.close()


@pytest.fixture(scope="module")
def client(planner):
    # raise_server_exceptions=False: a 500 is answered to the client, as a real server answers it
    with TestClient(service.create_app(planner=planner), raise_server_exceptions=False) as c:
        yield c


def _plan_request(body):
    req = service.PlanRequest(**body).validated()
    return dataclasses.replace(req, situation=service.situation_of(req.situation))


# ---------------------------------------------------------------- bounded bodies and echoes
def test_a_body_over_the_limit_is_413_without_echo(client):
    marker = "Zq" * 16
    filler = (marker * (service.MAX_BODY_BYTES // len(marker) + 1))
    body = json.dumps({"situation": {"name": "x", "description": filler}, "target": 1.0}).encode()
    assert len(body) > service.MAX_BODY_BYTES
    # with a Content-Length (refused before it is read) and chunked, without one (refused once it passes)
    for content in (body, (body[i:i + 65536] for i in range(0, len(body), 65536))):
        r = client.post("/plan", content=content, headers={"Content-Type": "application/json"})
        assert r.status_code == 413, r.text[:300]
        assert marker not in r.text and len(r.content) < 500, r.text[:300]
        assert f"{service.MAX_BODY_BYTES:,} bytes" in r.json()["detail"]
    # one just under the limit is read (and refused for its description, not its size)
    under = json.dumps({"situation": {"name": "x", "description": "a" * (service.MAX_BODY_BYTES - 200)},
                        "target": 1.0}).encode()
    assert len(under) <= service.MAX_BODY_BYTES
    r = client.post("/plan", content=under, headers={"Content-Type": "application/json"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "situation"], r.text[:300]
    assert client.get("/health").json()["status"] == "ok"


@pytest.mark.parametrize("path, body", [
    ("/plan", {"target": 1.0, "budget": 64, "popsize": 8, "trajectories": False}),
    ("/simulate", {**MOTION, "target": 1.0}),
    ("/export/motion", {**MOTION, "target": 1.0}),
    ("/export/situation", {}),
])
def test_a_description_over_the_limit_is_422_without_echo(client, path, body):
    marker = "Kw7" * 10
    text = (marker * (service.MAX_DESCRIPTION // len(marker) + 1))[:service.MAX_DESCRIPTION + 1]
    r = client.post(path, json={**body, "situation": {"name": "x", "description": text}})
    assert r.status_code == 422, r.text[:300]
    d = r.json()["detail"]
    assert d[0]["loc"] == ["body", "situation"] and f"at most {service.MAX_DESCRIPTION:,}" in d[0]["msg"], d
    assert marker not in r.text and len(r.content) < 1000, r.text[:300]
    # the longest description the service takes is taken
    ok = client.post(path, json={**body, "situation": {"name": "x", "description": text[:-1]}})
    assert ok.status_code == 200, ok.text[:300]


@pytest.mark.parametrize("field, value", [("space", "Vx" * 250_000), ("situation", "Vx" * 250_000),
                                          ("Vx" * 250_000, 1)])
def test_long_strings_in_a_refused_body_are_echoed_bounded(client, field, value):
    """An unknown key and a bad value as long as the body: the 422 names them in a few hundred characters."""
    r = client.post("/plan", json={"situation": "l1", "target": 1.0, field: value})
    assert r.status_code == 422, r.text[:300]
    assert len(r.content) < 3000, len(r.content)
    json.loads(r.content.decode("utf-8"))


def test_a_body_of_many_unknown_keys_is_422_listing_a_bounded_number(client):
    """95,000 unknown keys (a 939 KB body) made a 9.4 MB answer in 11 s, /health waiting meanwhile:
    the answer lists the first MAX_ERRORS and says how many more."""
    body = {"situation": "l1", "target": 1.0, **{str(k): 1 for k in range(5000)}}
    r = client.post("/plan", json=body)
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert len(detail) == service.MAX_ERRORS + 1 and len(r.content) < 20_000
    assert detail[-1]["type"] == "too_many_errors" and f"{5000 - service.MAX_ERRORS:,} more" in detail[-1]["msg"]


#: Raw JSON bodies holding the escape of a lone surrogate (\ud800), in every string a 422 may echo.
SURROGATE = "\\ud800"
SURROGATE_BODIES = [
    ("/plan", '{"situation": {"name": "X"}, "target": 1.0}', "situation"),
    ("/plan", '{"situation": {"name": "x", "description": "X"}, "target": 1.0}', "situation"),
    ("/plan", '{"situation": "X", "target": 1.0}', "situation"),
    ("/plan", '{"situation": "l1", "target": 1.0, "checkpoint": "X"}', "checkpoint"),
    ("/plan", '{"situation": "l1", "target": 1.0, "space": "X"}', "space"),
    ("/plan", '{"situation": "l1", "target": 1.0, "X": 1}', None),
    ("/plan", '{"situation": {"name": "x", "X": 1}, "target": 1.0}', "situation"),
    ("/simulate", '{"theta_init": [0.5, 0.5, 0.5], "weights": "X"}', "weights"),
    ("/export/situation", '{"situation": {"name": "x", "description": "X"}}', "situation"),
    ("/import/situation", '{"toml": "name = \\"X\\"\\n"}', "toml"),
    ("/import/situation", '{"toml": "description = \\"X\\"\\n"}', "toml"),
    ("/import/situation", '{"toml": "X = 1\\n"}', "toml"),
]


@pytest.mark.parametrize("path, template, field", SURROGATE_BODIES,
                         ids=[f"{p}:{t[:40]}" for p, t, _ in SURROGATE_BODIES])
def test_a_lone_surrogate_anywhere_is_422_not_500(client, path, template, field):
    raw = template.replace("X", SURROGATE).encode("ascii")
    assert b"\\ud800" in raw
    r = client.post(path, content=raw, headers={"Content-Type": "application/json"})
    assert r.status_code == 422, r.text[:300]
    d = json.loads(r.content.decode("utf-8"))["detail"]  # the answer is valid UTF-8 and JSON
    assert d and (field is None or any(field in e["loc"] for e in d)), d
    assert client.get("/health").status_code == 200


HUGE_BODIES = [("/plan", '{"situation": "l1", "target": 1.0, "X": NUM}', field)
               for field in ("seed", "popsize", "max_updates", "budget", "restarts", "refine_steps", "verify",
                             "trajectories", "space", "no_such_key")] + [
    ("/plan", '{"situation": NUM, "target": 1.0}', "situation"),
    ("/simulate", '{"theta_init": [0.5, 0.5, 0.5], "weights": [[0.0]], "backend": NUM}', "backend")]


@pytest.mark.parametrize("num", ["1e400", "-1e400"])
@pytest.mark.parametrize("path, template, field", HUGE_BODIES, ids=[f"{p}:{f}" for p, _, f in HUGE_BODIES])
def test_a_number_too_big_for_a_float_is_422_not_500(client, path, template, field, num):
    """JSON's 1e400 reaches Python as infinity; echoed in a 422 it is written as text (JSON has no inf)."""
    raw = template.replace("X", field).replace("NUM", num)
    r = client.post(path, content=raw, headers={"Content-Type": "application/json"})
    assert r.status_code == 422, r.text[:300]
    d = r.json()["detail"]
    assert d and any(field in e["loc"] for e in d) or field == "no_such_key", d




def test_an_extreme_motion_is_simulated_quietly_not_500(client):
    r = client.post("/simulate", content=EXTREME_MOTION, headers={"Content-Type": "application/json"})
    assert r.status_code == 200, r.text[:300]
    assert r.json()["valid"] is False and r.json()["landing_x"] is None


# ---------------------------------------------------------------- a subnormal action_sigma
def test_a_subnormal_action_sigma_is_422_naming_it(client):
    body = {**SMALL_PLAN, "space": "action", "method": "cma", "budget": 24, "action_sigma": 5e-324}
    r = client.post("/plan", json=body)
    assert r.status_code == 422, r.text[:300]
    d = r.json()["detail"]
    assert d[0]["loc"] == ["body", "action_sigma"] and "1e-06" in d[0]["msg"], d
    # the bound itself is a step pycma takes; the schema states it
    r = client.post("/plan", json={**body, "action_sigma": service.MIN_ACTION_SIGMA})
    assert r.status_code == 200, r.text[:300]
    sigma = client.get("/openapi.json").json()["components"]["schemas"]["PlanRequest"]["properties"]["action_sigma"]
    assert sigma["anyOf"][0]["minimum"] == service.MIN_ACTION_SIGMA


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # pycma's, on its way to the AssertionError
def test_a_subnormal_action_sigma_is_refused_by_the_library():
    from search import engine

    with pytest.raises(UserError) as e:
        engine.search("l1", 1.0, space="action", method="cma", action_sigma0=5e-324, max_updates=2, popsize=8)
    assert "action_sigma" in str(e.value) and "\n" not in str(e.value)


def test_a_subnormal_action_sigma_is_one_line_on_the_cli():
    err = bad_cli(["search", "--situation", "l1", "--target", "1.0", "--space", "action", "--method", "cma",
                   "--action-sigma", "5e-324", "--max-updates", "2", "--popsize", "8", "--no-verify", "--quiet"])
    assert "--action-sigma" in err


@pytest.mark.parametrize("change, field", [
    ({"backend": "mujoco", "popsize": service.MAX_MUJOCO_POPSIZE + 1, "budget": None}, "popsize"),
    ({"robot": "servo"}, "robot"),                # the analytic backend has no robot: refused, not ignored
    ({"target": "1.0"}, "target"),                # a number string is no number
    ({"popsize": True}, "popsize"),               # nor is true
    ({"restarts": service.MAX_PLAN_RESTARTS + 1}, "restarts"),
    ({"budget": service.MAX_PLAN_EVALUATIONS + 1}, "budget"),
])
def test_the_services_own_bounds_are_422_naming_the_field(client, change, field):
    body = {k: v for k, v in {**SMALL_PLAN, **change}.items() if v is not None}
    r = client.post("/plan", json=body)
    assert r.status_code == 422, r.text[:300]
    assert any(field in e["loc"] for e in r.json()["detail"]), r.text[:300]


def test_head_is_answered_as_get_without_a_body(client):
    for path in ("/health", "/spec", "/"):
        get, head = client.get(path), client.head(path)
        assert head.status_code == get.status_code == 200, (path, head.status_code)
        assert head.content == b"" and head.headers["content-length"] == get.headers["content-length"]


# ---------------------------------------------------------------- the sixth re-check's service findings
def test_an_exported_situation_reads_back_whatever_its_description_holds(client):
    """DEL (U+007F) went into the TOML raw, which TOML refuses: the export answered 200 with a file
    that neither /import/situation nor `throwing search --situation` could read."""
    text = "a\x7fb\x00c\x9fd\u2028e"
    r = client.post("/export/situation", json={"situation": {"name": "x", "description": text}})
    assert r.status_code == 200, r.text[:300]
    back = client.post("/import/situation", json={"toml": r.content.decode()})
    assert back.status_code == 200, back.text[:300]
    assert back.json()["situation"]["description"] == text


def test_export_motion_refuses_what_simulate_refuses(client):
    """A situation without a target (and no basket): /simulate answered 422, /export/motion 200."""
    body = {**MOTION, "situation": {"box": [{"x": [0.5, 0.6], "z": [0, 0.3]}]}}
    for path in ("/simulate", "/export/motion"):
        r = client.post(path, json=body)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "target"], (path, r.text[:300])


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
def test_the_planner_answers_a_budget_below_one_population(client, backend):
    """The schema says the planner answers with less than a population: on MuJoCo (and on analytic
    without an archived solution) it answered 422 "less than one population"."""
    r = client.post("/plan", json={"situation": "l1", "target": 1.0, "backend": backend, "budget": 1,
                                   "trajectories": False})
    assert r.status_code == 200, r.text[:300]
    assert r.json()["evaluations"] <= 2 and r.json()["landing_x"] is not None
    room = {"name": "tall", "box": [{"x": [0.9, 0.95], "z": [0, 1.6]}]}  # no stored throw clears it
    r = client.post("/plan", json={"situation": room, "target": 1.2, "budget": 10, "trajectories": False})
    assert r.status_code == 200 and r.json()["solved"] is False, r.text[:300]


def test_a_situation_too_big_for_the_archive_is_422_before_the_search_on_every_endpoint(client):
    """20,000 targets: 422 from the archive after the search (with --archive), 200 without, and 200 on
    /simulate. The schema states the bound (maxItems) and every endpoint refuses it first."""
    from throwing.situation import MAX_TARGETS

    room = {"targets": [1.0] * (MAX_TARGETS + 1)}
    for path, body in (("/plan", {"situation": room, "target": 1.0, "budget": 64, "trajectories": False}),
                       ("/simulate", {**MOTION, "situation": room, "target": 1.0}),
                       ("/export/motion", {**MOTION, "situation": room, "target": 1.0})):
        r = client.post(path, json=body)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"][:2] == ["body", "situation"], (path, r.text[:300])
    assert client.get("/openapi.json").json()["components"]["schemas"]["Situation"]["properties"]["targets"][
        "maxItems"] == MAX_TARGETS


# ---------------------------------------------------------------- no 500 echoes internals
@pytest.mark.parametrize("path, method, body", [("/plan", "plan", SMALL_PLAN), ("/simulate", "simulate", MOTION)])
def test_an_internal_error_is_500_without_its_message_and_logged(client, planner, monkeypatch, caplog,
                                                                  path, method, body):
    secret = "secret-7f3a /etc/passwd"

    def broken(*args, **kwargs):
        raise RuntimeError(secret)

    monkeypatch.setattr(planner, method, broken)
    with caplog.at_level(logging.ERROR, logger="throwing.serve"):
        r = client.post(path, json=body)
    assert r.status_code == 500, r.text[:300]
    assert "secret" not in r.text and "RuntimeError" not in r.text and "passwd" not in r.text, r.text
    ref = re.search(r"reference ([0-9a-f]{8})", r.json()["detail"])
    assert ref, r.text
    logged = [rec for rec in caplog.records if rec.name == "throwing.serve" and ref.group(1) in rec.getMessage()]
    assert logged and isinstance(logged[0].exc_info[1], RuntimeError) and secret in str(logged[0].exc_info[1])
    monkeypatch.undo()  # the server stays up and answers the next request
    assert client.post(path, json=body).status_code == 200


# ---------------------------------------------------------------- abandoned work (the planner's slots)
def test_work_whose_client_has_gone_is_skipped_or_stopped(planner):
    """One worker: a waiting request whose client goes leaves the queue; a running search whose client
    goes stops at its next update, so the next plan does not wait for the abandoned one's time limit."""
    endless, small = _plan_request(ENDLESS_PLAN), _plan_request(SMALL_PLAN)
    before = planner.cancelled

    async def scenario():
        gone_a, gone_b = asyncio.Event(), asyncio.Event()
        a = asyncio.ensure_future(planner.submit("plan", endless, gone_a))
        await asyncio.sleep(0.5)  # a runs on the only worker
        b = asyncio.ensure_future(planner.submit("plan", small, gone_b))
        await asyncio.sleep(0.2)
        assert not a.done() and not b.done() and planner.pending == 2
        gone_b.set()
        with pytest.raises(service.Cancelled, match="skipped"):
            await asyncio.wait_for(b, 5)
        gone_a.set()
        with pytest.raises(service.Cancelled, match="stopped"):
            await asyncio.wait_for(a, 5)
        t0 = time.perf_counter()
        out = await asyncio.wait_for(planner.submit("plan", small), 25)
        return out, time.perf_counter() - t0

    out, seconds = asyncio.run(scenario())
    assert out["solved"] and planner.pending == 0
    assert seconds < 10, f"the next plan waited {seconds:.1f} s: the abandoned search kept the worker"
    assert planner.cancelled == before + 2


# ---------------------------------------------------------------- the Guard layer on its own
def _scope(method="POST", path="/plan"):
    return {"type": "http", "method": method, "path": path, "headers": [(b"host", b"127.0.0.1"),
                                                                        (b"content-type", b"application/json")]}


def _client_of(*messages):
    """An ASGI receive that gives `messages` and then waits for ever (a client that sends no more),
    and a send that records what is answered."""
    sent, todo = [], list(messages)

    async def receive():
        if todo:
            return todo.pop(0)
        await asyncio.Future()

    async def send(message):
        sent.append(message)

    return receive, send, sent


def _status(sent):
    start = next(m for m in sent if m["type"] == "http.response.start")
    return start["status"], dict(start["headers"])


def test_requests_beyond_max_in_flight_answer_503_with_retry_after():
    release, called = asyncio.Event(), []

    async def app(scope, receive, send):
        called.append(await receive())
        await release.wait()
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"{}"})

    guard = service.Guard(app, max_in_flight=2)
    body = {"type": "http.request", "body": b"{}", "more_body": False}

    async def one():
        receive, send, sent = _client_of(dict(body))
        await guard(_scope(), receive, send)
        return sent

    async def scenario():
        held = [asyncio.ensure_future(one()) for _ in range(2)]
        await asyncio.sleep(0.1)
        assert guard.in_flight == 2 and len(called) == 2
        third = await asyncio.wait_for(one(), 2)  # answered at once, never reaches the application
        release.set()
        done = await asyncio.gather(*held)
        after = await asyncio.wait_for(one(), 2)  # the places are given back
        return third, done, after

    third, done, after = asyncio.run(scenario())
    status, headers = _status(third)
    assert status == 503 and headers[b"retry-after"] == b"1" and len(called) == 3
    assert [_status(s)[0] for s in done] == [200, 200] and _status(after)[0] == 200 and guard.in_flight == 0


def test_clients_stalled_in_their_bodies_hold_no_place_of_the_requests_worked_on():
    """`throwing load`'s slow-clients phase found it: 300 connections that sent a head and a tenth of
    their body held all 128 places, and every plan and /health answered 503 for 10 s. A stalled body
    now holds only its bytes, bounded together by max_buffered (503 beyond)."""
    async def app(scope, receive, send):
        await receive()
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"{}"})

    guard = service.Guard(app, max_in_flight=2, client_timeout=5, max_buffered=20)
    stalled = {"type": "http.request", "body": b'{"situ', "more_body": True}  # 6 bytes, then nothing

    async def one(*messages):
        receive, send, sent = _client_of(*messages)
        await guard(_scope(), receive, send)
        return sent

    async def scenario():
        held = [asyncio.ensure_future(one(dict(stalled))) for _ in range(3)]  # 18 bytes buffered
        await asyncio.sleep(0.1)
        assert guard.buffered == 18 and guard.in_flight == 0
        whole = await asyncio.wait_for(one({"type": "http.request", "body": b"{}", "more_body": False}), 2)
        over = await asyncio.wait_for(one(dict(stalled)), 2)  # 18 + 6 > 20 bytes
        for h in held:
            h.cancel()
        await asyncio.gather(*held, return_exceptions=True)
        return whole, over

    whole, over = asyncio.run(scenario())
    assert _status(whole)[0] == 200
    status, headers = _status(over)
    assert status == 503 and headers[b"retry-after"] == b"1"
    assert guard.buffered == 0 and guard.in_flight == 0


def test_a_body_that_does_not_arrive_in_time_is_408_and_never_reaches_the_application():
    called = []

    async def app(scope, receive, send):
        called.append(scope)

    guard = service.Guard(app, client_timeout=0.3)
    receive, send, sent = _client_of({"type": "http.request", "body": b'{"situ', "more_body": True})
    t0 = time.perf_counter()
    asyncio.run(asyncio.wait_for(guard(_scope(), receive, send), 5))
    assert _status(sent)[0] == 408 and not called and guard.in_flight == 0
    assert 0.25 < time.perf_counter() - t0 < 3


def test_a_client_that_goes_away_sets_the_gone_event():
    seen = {}

    async def app(scope, receive, send):
        gone = scope["throwing.gone"]
        seen["body"] = (await receive())["body"]
        seen["set_before"] = gone.is_set()
        await asyncio.wait_for(gone.wait(), 2)
        seen["set_after"] = gone.is_set()

    async def scenario():
        todo = [{"type": "http.request", "body": b"{}", "more_body": False}]

        async def receive():
            if todo:
                return todo.pop(0)
            await asyncio.sleep(0.2)  # then the client closes its connection
            return {"type": "http.disconnect"}

        async def send(message):
            pass

        await service.Guard(app)(_scope(), receive, send)

    asyncio.run(scenario())
    assert seen == {"body": b"{}", "set_before": False, "set_after": True}


# ---------------------------------------------------------------- one real `throwing serve`
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _proc_stat(pid):
    """(state, ppid) of process `pid` from /proc; None where there is none."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return None
    return fields[0], int(fields[1])


def _alive(pid) -> bool:
    """Whether `pid` is a running process (a zombie is dead: it only waits to be reaped)."""
    st = _proc_stat(pid)
    return st is not None and st[0] not in ("Z", "X")


def _children(pid) -> set[int]:
    out = set()
    for name in os.listdir("/proc"):
        if name.isdigit():
            st = _proc_stat(int(name))
            if st is not None and st[1] == pid and st[0] not in ("Z", "X"):
                out.add(int(name))
    return out


class LiveServer:
    def __init__(self):
        self.port = _free_port()
        self.log = tempfile.TemporaryFile("w+")
        env = {**os.environ, "MUJOCO_GL": "osmesa", "THROWING_THREADS": "1"}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "throwing", "serve", "--port", str(self.port), "--workers", "1", "--queue", "4",
             "--archive", "none", "--client-timeout", str(CLIENT_TIMEOUT)],
            env=env, stdout=self.log, stderr=subprocess.STDOUT)
        self.seen = set()  # every worker (and other child) pid seen: killed at the end if still there

    def output(self) -> str:
        self.log.seek(0)
        return self.log.read()[-3000:]

    def request(self, method, path, body=None, timeout=60):
        """(status, headers (lower-case names), parsed JSON or text)."""
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=timeout)
        try:
            data = None if body is None else json.dumps(body)
            conn.request(method, path, body=data, headers={"Content-Type": "application/json"} if data else {})
            r = conn.getresponse()
            payload = r.read()
            headers = {k.lower(): v for k, v in r.getheaders()}
        finally:
            conn.close()
        try:
            payload = json.loads(payload)
        except ValueError:
            payload = payload.decode("utf-8", "replace")
        return r.status, headers, payload

    def health(self):
        status, headers, h = self.request("GET", "/health", timeout=10)
        self.seen.update(h.get("worker_pids") or [])
        return status, headers, h

    def wait_ready(self, seconds=180):
        deadline = time.time() + seconds
        while time.time() < deadline:
            if self.proc.poll() is not None:
                pytest.fail("throwing serve exited: " + self.output())
            try:
                if self.health()[0] == 200:
                    self.seen.update(_children(self.proc.pid))
                    return
            except OSError:
                pass
            time.sleep(0.2)
        pytest.fail(f"throwing serve did not answer /health within {seconds} s: " + self.output())

    def stop(self):
        if self.proc.poll() is None:
            self.seen.update(_children(self.proc.pid))
            self.proc.kill()
        self.proc.wait(timeout=30)
        for pid in self.seen:  # only this server's children (a pid reused meanwhile is left alone)
            st = _proc_stat(pid)
            if st is None or st[0] in ("Z", "X") or st[1] not in (self.proc.pid, 1):
                continue
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    if b"multiprocessing" not in f.read():
                        continue
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        self.log.close()


@pytest.fixture(scope="module")
def server():
    srv = LiveServer()
    try:
        srv.wait_ready()
        yield srv
    finally:
        srv.stop()


def test_live_server_cuts_off_slow_clients(server):
    """A connection that never finishes its request's head is closed; one that never finishes its body
    is answered 408; both within --client-timeout (not never, as uvicorn alone would)."""
    head = socket.create_connection(("127.0.0.1", server.port), timeout=CLIENT_TIMEOUT + 8)
    body = socket.create_connection(("127.0.0.1", server.port), timeout=CLIENT_TIMEOUT + 8)
    try:
        t0 = time.perf_counter()
        head.sendall(b"POST /plan HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: appl")
        body.sendall(b"POST /plan HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                     b"Content-Length: 100\r\n\r\n{\"situation\": ")
        assert head.recv(4096) == b""  # closed without an answer
        answer = b""
        while chunk := body.recv(4096):
            answer += chunk
        seconds = time.perf_counter() - t0
    finally:
        head.close()
        body.close()
    assert answer.startswith(b"HTTP/1.1 408"), answer[:200]
    assert CLIENT_TIMEOUT * 0.8 < seconds < CLIENT_TIMEOUT + 6, seconds
    assert server.health()[0] == 200


def test_live_server_answers_only_its_host_names(server):
    """A page whose DNS name was rebound to 127.0.0.1 sends its own Host: 400, before any work."""
    for host, status in (("evil.example", 400), ("evil.example:%d" % server.port, 400),
                         ("localhost:%d" % server.port, 200), ("127.0.0.1", 200)):
        conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
        try:
            conn.putrequest("GET", "/health", skip_host=True)
            conn.putheader("Host", host)
            conn.endheaders()
            r = conn.getresponse()
            text = r.read().decode()
        finally:
            conn.close()
        assert r.status == status, (host, r.status, text)
        if status == 400:
            assert "--allow-host" in json.loads(text)["detail"]


def test_live_server_stops_the_search_of_a_client_that_went_away(server):
    """The only worker runs a plan that would search for its whole 10 s time limit; its client closes
    the connection; the next plan is answered at once, and /health counts the cancelled one."""
    cancelled = server.health()[2]["cancelled"]
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    conn.request("POST", "/plan", body=json.dumps(ENDLESS_PLAN), headers={"Content-Type": "application/json"})
    time.sleep(1.0)  # it runs
    assert server.health()[2]["pending"] == 1
    conn.sock.shutdown(socket.SHUT_RDWR)
    conn.close()
    t0 = time.perf_counter()
    status, _, out = server.request("POST", "/plan", SMALL_PLAN, timeout=30)
    seconds = time.perf_counter() - t0
    assert status == 200 and out["solved"], out
    assert seconds < 6, f"the next plan waited {seconds:.1f} s behind an abandoned one"
    assert server.health()[2]["cancelled"] == cancelled + 1


def test_load_runs_the_hostile_phases_against_the_live_server(server):
    """`throwing load`'s hostile phases, small, against the module's server: big bodies (each 413),
    stalled clients (each closed by the server within its client timeout while plans are answered),
    a flood (200 or 503 with Retry-After only), then a plan and /health answered, the peak memory
    reported and within its bound."""
    from app import load

    sizes = {"big_bodies": {"clients": 2, "mb": 16}, "slow_clients": {"clients": 40}, "flood": {"clients": 24, "each": 2}}
    h = load.hostile(server.port, server.proc.pid, CLIENT_TIMEOUT, sizes)
    assert h["big_bodies"]["statuses"] == {"413": 2} and h["big_bodies"]["mb_sent_max"] < 16
    s = h["slow_clients"]
    assert s["closed_by_server"] == 40 and s["errors"] == 0 and s["plans_meanwhile"] >= 1, s
    assert set(h["flood"]["statuses"]) <= {"200", "503"} and h["flood"]["requests"] == 48, h["flood"]
    assert h["after"] == {"plan_status": 200, "plan_solved": True, "health": "ok"}
    assert h["ok"] and (h["memory"]["rss_mb_peak"] is None or h["memory"]["rss_mb_peak"] > 100)
    text = "\n".join(load.hostile_lines(h))
    assert "big bodies" in text and "slow clients" in text and "flood" in text and "within" in text


def test_live_server_replaces_a_worker_killed_with_sigkill(server):
    status, _, h = server.health()
    assert status == 200 and h["status"] == "ok" and h["processes"] and h["workers_alive"] == h["workers"] == 1
    old, restarts = set(h["worker_pids"]), h["restarts"]
    assert len(old) == 1 and old <= _children(server.proc.pid)
    for pid in old:
        os.kill(pid, signal.SIGKILL)
    status, headers, out = server.request("POST", "/plan", SMALL_PLAN)
    if status == 503:  # the usual case: new workers take seconds to start
        assert int(headers["retry-after"]) >= 1 and out["detail"].startswith("restarting"), (headers, out)
    else:
        assert status == 200, out
    assert "BrokenProcessPool" not in json.dumps(out)
    status, headers, h = server.health()
    assert h["status"] in ("restarting", "degraded") or h["restarts"] == restarts + 1, h
    if h["status"] != "ok":  # /health says what is true, with its status code
        assert status == 503 and int(headers["retry-after"]) >= 1, (status, headers)
    deadline = time.time() + 90
    while time.time() < deadline:
        status, _, out = server.request("POST", "/plan", SMALL_PLAN)
        if status == 200:
            break
        assert status == 503, out
        time.sleep(0.5)
    assert status == 200 and out["solved"], out
    status, _, h = server.health()
    assert status == 200 and h["status"] == "ok" and h["workers_alive"] == h["workers"] == 1, h
    assert h["restarts"] == restarts + 1 and h["problem"] is None
    assert not set(h["worker_pids"]) & old and not any(_alive(p) for p in old)
    assert server.request("POST", "/simulate", MOTION)[0] == 200
    assert "starting new workers" in server.output()


@pytest.mark.skipif(not LINUX, reason="reads /proc")
def test_live_server_workers_die_with_it(server):
    """Last: kill -9 of the server's own python process (Popen's pid, not a wrapper) leaves no worker
    (nor the multiprocessing resource tracker, nor any other child) alive."""
    assert server.health()[0] == 200
    with open(f"/proc/{server.proc.pid}/cmdline", "rb") as f:
        argv = f.read().split(b"\0")
    assert b"throwing" in argv and b"serve" in argv, argv
    workers = set(server.health()[2]["worker_pids"])
    children = _children(server.proc.pid)
    server.seen |= children
    assert workers and workers <= children and all(_alive(p) for p in workers)
    os.kill(server.proc.pid, signal.SIGKILL)
    server.proc.wait(timeout=10)
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(p) for p in children):
        time.sleep(0.1)
    left = {p: _proc_stat(p) for p in children if _alive(p)}
    assert not left, f"still alive after the server's kill -9: {left}"



def test_a_worker_that_does_not_answer_counts_as_hung():
    """A SIGSTOPped worker made /plan wait for ever while /health said ok: a stopped process is seen
    (/health: degraded), and work out longer than the time limit and HANG_GRACE makes the
    supervisor replace the pool (checked by hand: the waiting /plan answered 503 restarting after
    22 s with --time-limit 2, and the next one 200)."""
    import signal

    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        assert not service._stopped(p.pid)
        os.kill(p.pid, signal.SIGSTOP)
        for _ in range(50):
            if service._stopped(p.pid):
                break
            time.sleep(0.02)
        assert service._stopped(p.pid)
    finally:
        p.kill()
        p.wait()
    planner = service.Planner.__new__(service.Planner)
    planner.time_limit, planner._started = 2.0, {0: time.perf_counter(), 1: time.perf_counter() - 2.0 - service.HANG_GRACE - 1}
    assert planner._hung() == [1]
